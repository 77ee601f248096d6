#!/usr/bin/env bash
# A local devnet of N swarm-node processes on 127.0.0.1, each bootstrapped to every other
# (or, with DEVNET_TOPOLOGY=star, to node 0 only: the rest they find through the DHT).
#
#   scripts/devnet.sh up [N]     build once (release), start N nodes (3..8, default 3)
#   scripts/devnet.sh status     height, tip, peers, mean return, success rate per node
#   scripts/devnet.sh intervals [S]  node 0's block intervals after the first S seconds
#                                (default 120) against the genesis target_block_ms
#   scripts/devnet.sh resources [M [S]]  every S seconds (default 60) for M minutes
#                                (default 30): node 0's height, then each node's disk (MB)
#                                and RSS (MB): the figures a long run must keep bounded
#   scripts/devnet.sh report [S] the long-run figures: block interval median and p90 after
#                                the first S seconds, each node's disk (MB, MB an hour),
#                                RSS, bytes on the wire per round, and the stale-update
#                                share of the blocks node 0 holds bodies of
#   scripts/devnet.sh logs I     follow node I's log
#   scripts/devnet.sh rpc I      print node I's RPC URL
#   scripts/devnet.sh down       stop the nodes this script started (by recorded pid)
#
# State lives in .devnet/ (ignored by git): genesis.json, node-I/ data dirs, node-I.log,
# node-I.pid. Every `up` writes a fresh devnet genesis (timestamp now, so the difficulty
# rule is on schedule from the first block and blocks come at target_block_ms, as with
# `geth --dev`); set DEVNET_GENESIS to run on a given one, e.g. the committed genesis.json.
# Inspect a node with swarm-cli: `swarm-cli --rpc "$(scripts/devnet.sh rpc 0)" blocks`, or
# after `down`, `swarm-cli --data-dir .devnet/node-0 --genesis .devnet/genesis.json verify`.
#
# Environment (for tests and for running a second devnet beside the first):
#   DEVNET_DIR        state directory (default: .devnet in the repository)
#   DEVNET_PORT_BASE  node I listens on p2p port BASE+I and RPC port BASE+100+I (default 47100)
#   DEVNET_GENESIS    genesis file to run on instead of a fresh one
#   DEVNET_TOPOLOGY   mesh (default: every node bootstraps from every other) or star
#                     (every node from node 0 only)
#   SWARM_BIN_DIR     directory holding prebuilt swarm-node, swarm-genesis and swarm-cli:
#                     skips the build
#   DEVNET_OBSERVE    1: every node keeps an observation log, node-I.observe.jsonl, for
#                     `swarm-cli linkage --observations "$DEVNET_DIR"/node-*.observe.jsonl`
#   DEVNET_NODE_ARGS  extra swarm-node flags for every node, e.g. "--no-stem"
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
dir="${DEVNET_DIR:-$root/.devnet}"
bin_dir="${SWARM_BIN_DIR:-${CARGO_TARGET_DIR:-$root/target}/release}"
bin="$bin_dir/swarm-node"
p2p_base="${DEVNET_PORT_BASE:-47100}"
[[ "$p2p_base" =~ ^[0-9]+$ ]] && [ "$p2p_base" -ge 1024 ] && [ "$p2p_base" -le 65400 ] ||
  { echo "devnet: DEVNET_PORT_BASE must be 1024 to 65400, got '$p2p_base'" >&2; exit 1; }
rpc_base=$((p2p_base + 100))
topology="${DEVNET_TOPOLOGY:-mesh}"
case "$topology" in mesh | star) ;; *) echo "devnet: DEVNET_TOPOLOGY must be mesh or star, not $topology" >&2; exit 2 ;; esac

die() { echo "devnet: $*" >&2; exit 1; }

running() {
  local f pid
  for f in "$dir"/node-*.pid; do
    [ -e "$f" ] || continue
    pid=$(cat "$f")
    kill -0 "$pid" 2>/dev/null && return 0
  done
  return 1
}

nodes() { ls "$dir"/node-*.pid 2>/dev/null | sed -E 's/.*node-([0-9]+)\.pid/\1/' | sort -n; }

rpc_url() { echo "http://127.0.0.1:$((rpc_base + $1))"; }

up() {
  local n="${1:-3}"
  [[ "$n" =~ ^[0-9]+$ ]] && [ "$n" -ge 3 ] && [ "$n" -le 8 ] || die "N must be 3 to 8, got '$n'"
  running && die "a devnet is already running in $dir (scripts/devnet.sh status; scripts/devnet.sh down)"
  if [ -z "${SWARM_BIN_DIR:-}" ]; then
    (cd "$root" && cargo build --release -p swarm-node --bins) || die "build failed"
  fi
  [ -x "$bin" ] || die "no swarm-node binary at $bin"
  mkdir -p "$dir" && rm -rf "$dir"/node-*
  local genesis="${DEVNET_GENESIS:-$dir/genesis.json}"
  if [ -n "${DEVNET_GENESIS:-}" ]; then
    [ -f "$genesis" ] || die "DEVNET_GENESIS: no file at $genesis"
    echo "genesis: $genesis"
  else
    "$bin_dir/swarm-genesis" "$genesis" || die "could not write $genesis"
  fi
  local i j peers extra
  for ((i = 0; i < n; i++)); do
    read -r -a extra <<<"${DEVNET_NODE_ARGS:-}"
    [ "${DEVNET_OBSERVE:-0}" = 1 ] && extra+=(--observe-log "$dir/node-$i.observe.jsonl")
    peers=()
    for ((j = 0; j < n; j++)); do
      [ "$j" -eq "$i" ] && continue
      [ "$topology" = star ] && [ "$j" -ne 0 ] && continue
      peers+=(--peer "/ip4/127.0.0.1/tcp/$((p2p_base + j))")
    done
    RUST_LOG="${RUST_LOG:-info}" "$bin" --genesis "$genesis" \
      --data-dir "$dir/node-$i" --listen "/ip4/127.0.0.1/tcp/$((p2p_base + i))" \
      --rpc "127.0.0.1:$((rpc_base + i))" --no-mdns --seed "$((i + 1))" "${peers[@]}" ${extra[@]+"${extra[@]}"} \
      >"$dir/node-$i.log" 2>&1 &
    echo $! >"$dir/node-$i.pid"
    echo "node $i: pid $!, p2p 127.0.0.1:$((p2p_base + i)), rpc $(rpc_url "$i"), log $dir/node-$i.log"
  done
  echo "inspect: $bin_dir/swarm-cli --rpc $(rpc_url 0) status"
}

status() {
  running || die "no devnet is running (scripts/devnet.sh up)"
  printf '%-5s %-7s %-18s %-6s %-12s %-8s\n' node height tip peers mean_return success
  local i s
  for i in $(nodes); do
    if s=$(curl -fsS --max-time 2 "$(rpc_url "$i")/status" 2>/dev/null); then
      python3 -c 'import json,sys
s=json.loads(sys.argv[2]); r=s["last_round"]
f=lambda v: "-" if v is None else "%.2f" % v
print("%-5s %-7s %-18s %-6s %-12s %-8s" % (sys.argv[1], s["height"], s["tip"][:16], s["peers"], f(r["mean_return"]), f(r["success_rate"])))' "$i" "$s"
    else
      printf '%-5s %s\n' "$i" "(no answer on $(rpc_url "$i"))"
    fi
  done
}

# Block intervals on node 0's best chain, from the blocks stamped at least `skip` seconds
# after genesis (the difficulty rule needs a few half-lives to find the swarm's hash rate).
intervals() {
  local skip="${1:-120}"
  [[ "$skip" =~ ^[0-9]+$ ]] || die "intervals: seconds must be a number, got '$skip'"
  running || die "no devnet is running (scripts/devnet.sh up)"
  local url; url="$(rpc_url 0)"
  local genesis height
  genesis=$(curl -fsS --max-time 5 "$url/genesis") || die "node 0 does not answer on $url"
  height=$(curl -fsS --max-time 5 "$url/status" | python3 -c 'import json,sys; print(json.load(sys.stdin)["height"])')
  local from=0 headers="" page
  while [ "$from" -le "$height" ]; do
    page=$(curl -fsS --max-time 10 "$url/headers?from=$from&count=2000") || die "reading headers from $url"
    headers="$headers$page"$'\n'
    from=$((from + 2000))
  done
  python3 -c 'import json,statistics,sys
g=json.loads(sys.argv[1]); skip=int(sys.argv[2])*1000
target=g["difficulty"]["asert"]["target_block_ms"]; t0=g["timestamp_ms"]
hs=[h for line in sys.stdin if line.strip() for h in json.loads(line)]
ts=[h["timestamp_ms"] for h in sorted(hs, key=lambda h: h["height"]) if h["height"]>0]
late=[b-a for a,b in zip(ts,ts[1:]) if a-t0>=skip]
if not late: sys.exit("devnet: no blocks yet %d s after genesis (height %d)" % (skip//1000, len(ts)))
med=statistics.median(late); mean=statistics.mean(late)
win=[statistics.mean(late[i:i+10]) for i in range(0, len(late)-9)]
w=statistics.median(win) if win else mean
pc=lambda x: 100.0*(x-target)/target
print("blocks %d, %d after the first %d s; target %d ms; mean interval %.0f ms (%+.0f %%); median of 10-block means %.0f ms (%+.0f %%); median interval %.0f ms (for memoryless proof of work ln 2 = 0.69 of the mean); targets %s .. %s" % (len(ts), len(late)+1, skip//1000, target, mean, pc(mean), w, pc(w), med, hs[1]["target"] if len(hs)>1 else "-", hs[-1]["target"]))' "$genesis" "$skip" <<<"$headers"
}

# One line every `every` seconds for `minutes` minutes: seconds since the first line,
# node 0's height, then per node its data dir's MB on disk and its RSS in MB.
resources() {
  local minutes="${1:-30}" every="${2:-60}"
  [[ "$minutes" =~ ^[0-9]+$ && "$every" =~ ^[0-9]+$ && "$every" -gt 0 ]] ||
    die "resources: minutes and seconds must be numbers, got '$minutes' '$every'"
  running || die "no devnet is running (scripts/devnet.sh up)"
  local url start now line f pid n rss
  url="$(rpc_url 0)"
  start=$(date +%s)
  printf 't_s height node:disk_mb/rss_mb...\n'
  while :; do
    now=$(date +%s)
    line="$((now - start)) $(curl -fsS --max-time 5 "$url/status" 2>/dev/null |
      python3 -c 'import json,sys; print(json.load(sys.stdin)["height"])' 2>/dev/null || echo -)"
    for f in "$dir"/node-*.pid; do
      [ -e "$f" ] || continue
      pid=$(cat "$f"); n=$(basename "$f" .pid)
      rss=$(ps -o rss= -p "$pid" 2>/dev/null | tr -d ' ')
      line="$line ${n#node-}:$(du -sm "$dir/$n" | cut -f1)/$(( ${rss:-0} / 1024 ))"
    done
    echo "$line"
    [ $((now - start)) -ge $((minutes * 60)) ] && break
    sleep "$every"
  done
}

# The figures of a long run, in one report: node 0's block intervals after the first
# `skip` seconds (median, p90, against target_block_ms), then per node its disk (MB, and MB
# per hour since genesis), RSS (MB), bytes on the wire per round trained (sent, received:
# libp2p's counters over the node's rounds) and the stale share of the updates in the
# blocks whose bodies node 0 still holds (base not the block's parent).
report() {
  local skip="${1:-120}"
  [[ "$skip" =~ ^[0-9]+$ ]] || die "report: seconds must be a number, got '$skip'"
  running || die "no devnet is running (scripts/devnet.sh up)"
  local i f pid pids=() rss=() disk=()
  for i in $(nodes); do
    pid=$(cat "$dir/node-$i.pid")
    pids+=("$i")
    rss+=("$(( $(ps -o rss= -p "$pid" 2>/dev/null | tr -d ' ' || echo 0) / 1024 ))")
    disk+=("$(du -sm "$dir/node-$i" | cut -f1)")
  done
  python3 - "$skip" "$rpc_base" "${pids[*]}" "${rss[*]}" "${disk[*]}" <<'EOF'
import json, re, statistics, sys, time, urllib.request
skip, base = int(sys.argv[1]) * 1000, int(sys.argv[2])
ids, rss, disk = (list(map(int, a.split())) for a in sys.argv[3:6])
def get(i, path, raw=False):
    with urllib.request.urlopen("http://127.0.0.1:%d%s" % (base + i, path), timeout=10) as r:
        b = r.read()
    return b.decode() if raw else json.loads(b)
g = get(ids[0], "/genesis")
t0, target = g["timestamp_ms"], g["difficulty"]["asert"]["target_block_ms"]
st = get(ids[0], "/status")
hs = []
while len(hs) <= st["height"]:
    page = get(ids[0], "/headers?from=%d&count=2000" % len(hs))
    if not page: break
    hs += page
ts = [h["timestamp_ms"] for h in hs if h["height"] > 0]
iv = sorted(b - a for a, b in zip(ts, ts[1:]) if a - t0 >= skip)
if iv:
    p90 = iv[min(len(iv) - 1, int(0.9 * len(iv)))]
    print("blocks %d; after the first %d s: %d intervals, median %.0f ms, p90 %.0f ms, mean %.0f ms (target %d ms)"
          % (st["height"], skip // 1000, len(iv), statistics.median(iv), p90, statistics.mean(iv), target))
else:
    print("blocks %d; none yet %d s after genesis" % (st["height"], skip // 1000))
hours = max(1e-9, (time.time() * 1000 - t0) / 3.6e6)
print("%-5s %-8s %-9s %-7s %-8s %-12s %-12s" % ("node", "disk_mb", "mb_per_h", "rss_mb", "rounds", "sent_kb/rd", "recv_kb/rd"))
for i, r, d in zip(ids, rss, disk):
    m = get(i, "/metrics", raw=True)
    wire = {"Outbound": 0.0, "Inbound": 0.0}
    for line in m.splitlines():
        if line.startswith("libp2p_bandwidth_bytes_total{"):
            k = re.search(r'direction="(\w+)"', line)
            if k and k.group(1) in wire:
                wire[k.group(1)] += float(line.rsplit(" ", 1)[1])
    rounds = next((float(l.split()[1]) for l in m.splitlines() if l.startswith("swarm_rounds_total ")), 0.0)
    per = lambda x: "-" if rounds == 0 else "%.1f" % (x / rounds / 1000)
    print("%-5d %-8d %-9.0f %-7d %-8d %-12s %-12s" % (i, d, d / hours, r, rounds, per(wire["Outbound"]), per(wire["Inbound"])))
stale = total = 0
h = st["height"]
while h > 0:
    try:
        b = get(ids[0], "/blocks/%d" % h)
    except Exception:
        break  # pruned below here
    total += len(b["msgs"])
    stale += sum(1 for m in b["msgs"] if m["base"] != b["header"]["parent"])
    h -= 1
first = h + 1
print("stale updates: %d of %d in blocks %d..%d (%.1f %%), base not the parent"
      % (stale, total, first, st["height"], 100.0 * stale / max(1, total)))
EOF
}

# Alive and not a zombie (an exited node whose parent has not reaped it yet holds no lock).
alive() {
  kill -0 "$1" 2>/dev/null || return 1
  [ "$(awk '{print $3}' "/proc/$1/stat" 2>/dev/null)" != Z ]
}

# Stops the recorded pids and waits (up to 20 s, then SIGKILL) until they have exited, so
# their data dirs are unlocked when `down` returns.
down() {
  local f pid waited pids=()
  for f in "$dir"/node-*.pid; do
    [ -e "$f" ] || continue
    pid=$(cat "$f")
    kill "$pid" 2>/dev/null && pids+=("$pid")
    rm -f "$f"
  done
  for pid in "${pids[@]}"; do
    waited=0
    while alive "$pid" && [ "$waited" -lt 200 ]; do
      sleep 0.1
      waited=$((waited + 1))
    done
    alive "$pid" && kill -9 "$pid" 2>/dev/null
    echo "stopped pid $pid"
  done
}

case "${1:-}" in
  up) up "${2:-3}" ;;
  status) status ;;
  intervals) intervals "${2:-120}" ;;
  resources) resources "${2:-30}" "${3:-60}" ;;
  report) report "${2:-120}" ;;
  logs) [ -n "${2:-}" ] || die "usage: devnet.sh logs I"; exec tail -F "$dir/node-$2.log" ;;
  rpc) [ -n "${2:-}" ] || die "usage: devnet.sh rpc I"; rpc_url "$2" ;;
  down) down ;;
  *) die "usage: devnet.sh up [N] | status | intervals [S] | resources [M [S]] | report [S] | logs I | rpc I | down" ;;
esac
