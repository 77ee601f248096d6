#!/usr/bin/env bash
# Nodes on separate hosts, on one machine: N swarm-node processes, each in its own Linux
# network namespace with its own address on a virtual bridge, and a long, lossy link
# between every two of them. Needs root (ip netns, nft).
#
#   scripts/netns.sh up [N [DELAY_MS [LOSS_PCT]]]
#       namespaces NAME-0..N-1 at SUBNET.1..N on bridge NAME-br (SUBNET.254 on the host),
#       each link DELAY_MS one way (default 300) and LOSS_PCT % of the p2p packets leaving
#       each namespace dropped (default 1); one node per namespace, bootstrapped from
#       every earlier one: p2p SUBNET.(I+1):47100, RPC http://SUBNET.(I+1):47200
#   scripts/netns.sh status       height, tip, peers per node (the host reaches each RPC)
#   scripts/netns.sh report [S]   block propagation and stale updates, as devnet.sh report
#   scripts/netns.sh down         stop the nodes and relays, remove namespaces and bridge
#
# The delay: this project's CI kernels have no sch_netem, so each node listens on its
# namespace's loopback behind a relay (node/examples/delay_relay.rs) on its address that
# holds every chunk DELAY_MS in each direction; every connection crosses exactly one relay
# (the listener's), so every message between two nodes waits DELAY_MS, as over netem's
# `delay`. TCP's own handshake does not wait. The loss: an nftables rule in each namespace
# drops LOSS_PCT % of the p2p packets its veth sends (TCP then retransmits, as over a
# lossy link). DELAY_MS 0 keeps the relays, for a like-for-like baseline.
#
# Environment:
#   NETNS_NAME     prefix of namespaces and interfaces (default swrl)
#   NETNS_SUBNET   first three octets of the /24 (default 10.77.0)
#   NETNS_DIR      state directory (default .netns in the repository)
#   NETNS_GENESIS  genesis file (default: a fresh devnet genesis written at `up`)
#   SWARM_BIN_DIR  directory holding swarm-node, swarm-genesis, swarm-cli and
#                  examples/delay_relay (default target/release, built if absent)
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
name="${NETNS_NAME:-swrl}"
net="${NETNS_SUBNET:-10.77.0}"
dir="${NETNS_DIR:-$root/.netns}"
bin_dir="${SWARM_BIN_DIR:-${CARGO_TARGET_DIR:-$root/target}/release}"
P2P=47100
INNER=47101
RPC=47200

die() { echo "netns: $*" >&2; exit 1; }
need_root() { [ "$(id -u)" = 0 ] || die "needs root (ip netns, nft)"; }
count() { cat "$dir/count" 2>/dev/null || echo 0; }
addr() { echo "$net.$(($1 + 1))"; }

up() {
  local n="${1:-3}" delay="${2:-300}" loss="${3:-1}"
  [[ "$n" =~ ^[0-9]+$ ]] && [ "$n" -ge 2 ] && [ "$n" -le 16 ] || die "N must be 2 to 16, got '$n'"
  [[ "$delay" =~ ^[0-9]+$ ]] || die "DELAY_MS must be a whole number, got '$delay'"
  [[ "$loss" =~ ^[0-9]+([.][0-9]+)?$ ]] || die "LOSS_PCT must be a number, got '$loss'"
  need_root
  command -v nft > /dev/null || die "nft not found (Debian package nftables)"
  [ -e "$dir/count" ] && die "already up in $dir (scripts/netns.sh down)"
  if [ -z "${SWARM_BIN_DIR:-}" ]; then
    (cd "$root" && cargo build --release -p swarm-node --bins --example delay_relay) || die "build failed"
  fi
  local relay="$bin_dir/examples/delay_relay"
  [ -x "$bin_dir/swarm-node" ] && [ -x "$relay" ] || die "no swarm-node or delay_relay in $bin_dir"
  mkdir -p "$dir" && rm -rf "$dir"/node-*
  echo "$n" > "$dir/count"
  local genesis="${NETNS_GENESIS:-$dir/genesis.json}"
  if [ -z "${NETNS_GENESIS:-}" ]; then
    "$bin_dir/swarm-genesis" "$genesis" > /dev/null || die "could not write $genesis"
  fi
  # Loss as a fraction of 1000 (nft's numgen is an integer).
  local permille
  permille=$(python3 -c "import sys; print(round(float(sys.argv[1]) * 10))" "$loss")
  ip link add "$name-br" type bridge
  ip addr add "$net.254/24" dev "$name-br"
  ip link set "$name-br" up
  local i j ns a peers
  for ((i = 0; i < n; i++)); do
    ns="$name-$i"; a="$(addr "$i")"
    ip netns add "$ns"
    ip link add "$name-h$i" type veth peer name "$name-n$i"
    ip link set "$name-n$i" netns "$ns"
    ip link set "$name-h$i" master "$name-br" up
    ip -n "$ns" addr add "$a/24" dev "$name-n$i"
    ip -n "$ns" link set "$name-n$i" up
    ip -n "$ns" link set lo up
    if [ "$permille" -gt 0 ]; then
      ip netns exec "$ns" nft add table inet "$name-loss"
      ip netns exec "$ns" nft "add chain inet $name-loss out { type filter hook output priority 0 ; }"
      ip netns exec "$ns" nft add rule inet "$name-loss" out oifname "$name-n$i" \
        tcp sport "$P2P" numgen random mod 1000 '<' "$permille" drop
      ip netns exec "$ns" nft add rule inet "$name-loss" out oifname "$name-n$i" \
        tcp dport "$P2P" numgen random mod 1000 '<' "$permille" drop
    fi
    ip netns exec "$ns" "$relay" "$a:$P2P" "127.0.0.1:$INNER" "$delay" \
      > "$dir/relay-$i.log" 2>&1 &
    echo $! > "$dir/relay-$i.pid"
    peers=()
    for ((j = 0; j < i; j++)); do peers+=(--peer "/ip4/$(addr "$j")/tcp/$P2P"); done
    RUST_LOG="${RUST_LOG:-info}" ip netns exec "$ns" "$bin_dir/swarm-node" --genesis "$genesis" \
      --data-dir "$dir/node-$i" --listen "/ip4/127.0.0.1/tcp/$INNER" \
      --announce "/ip4/$a/tcp/$P2P" --rpc "$a:$RPC" --no-mdns --seed "$((i + 1))" \
      "${peers[@]}" > "$dir/node-$i.log" 2>&1 &
    echo $! > "$dir/node-$i.pid"
    echo "node $i: namespace $ns, p2p $a:$P2P (${delay} ms, ${loss} % loss), rpc http://$a:$RPC"
  done
}

status() {
  local n i s
  n=$(count)
  [ "$n" -gt 0 ] || die "not up (scripts/netns.sh up)"
  for ((i = 0; i < n; i++)); do
    if s=$(curl -fsS --max-time 3 "http://$(addr "$i"):$RPC/status" 2>/dev/null); then
      python3 -c 'import json,sys; s=json.loads(sys.argv[2]); print("%-4s height %-6s tip %s peers %s" % (sys.argv[1], s["height"], s["tip"][:16], s["peers"]))' "$i" "$s"
    else
      echo "$i (no answer on http://$(addr "$i"):$RPC)"
    fi
  done
}

# Block propagation: each node's /status polled every 20 ms for `secs` seconds, recording
# when each node first showed each tip. A tip on node 0's final best chain at height h
# means the node then held that chain up to h, so a final-chain block's arrival at a node
# is the first time it showed a final-chain tip at or above it; its propagation is the
# span from the first node's arrival to the last's. Then node 0's stale updates (base not
# the block's parent) over the same blocks, and each node's reorgs.
report() {
  local secs="${1:-60}" n
  n=$(count)
  [ "$n" -gt 0 ] || die "not up (scripts/netns.sh up)"
  python3 - "$secs" "$RPC" "$(for ((i = 0; i < n; i++)); do printf '%s ' "$(addr "$i")"; done)" <<'EOF'
import json, sys, time, urllib.request
secs, port, hosts = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3].split()
def get(h, p, raw=False):
    b = urllib.request.urlopen("http://%s:%d%s" % (h, port, p), timeout=5).read()
    return b.decode() if raw else json.loads(b)
def reorgs(h):
    m = get(h, "/metrics", raw=True)
    return next((float(l.split()[1]) for l in m.splitlines() if l.startswith("swarm_reorgs_total ")), 0.0)
r0 = [reorgs(h) for h in hosts]
first = [{} for _ in hosts]
start = get(hosts[0], "/status")["height"]
end = time.time() + secs
while time.time() < end:
    for i, h in enumerate(hosts):
        try:
            tip = get(h, "/status")["tip"]
        except Exception:
            continue
        first[i].setdefault(tip, time.time())
    time.sleep(0.02)
st = get(hosts[0], "/status")
height = {}
frm = start
while frm <= st["height"]:
    page = get(hosts[0], "/headers?from=%d&count=2000" % frm)
    if not page: break
    for x in page: height[x["hash"]] = x["height"]
    frm = page[-1]["height"] + 1
spans = []
for hgt in range(start + 1, st["height"] + 1):
    arr = []
    for seen in first:
        ts = [t for tip, t in seen.items() if height.get(tip, -1) >= hgt]
        if ts: arr.append(min(ts))
    if len(arr) == len(hosts):
        spans.append((max(arr) - min(arr)) * 1000)
spans.sort()
if spans:
    p = lambda q: spans[min(len(spans) - 1, int(q * len(spans)))]
    print("block propagation (first node holding a block -> last), %d blocks: p50 %.0f ms, p90 %.0f ms" % (len(spans), p(0.5), p(0.9)))
else:
    print("block propagation: no block reached every node in %.0f s" % secs)
stale = total = 0
for hgt in range(start + 1, st["height"] + 1):
    try:
        b = get(hosts[0], "/blocks/%d" % hgt)
    except Exception:
        continue
    total += len(b["msgs"])
    stale += sum(1 for m in b["msgs"] if m["base"] != b["header"]["parent"])
print("stale updates: %d of %d in blocks %d..%d (%.1f %%)" % (stale, total, start + 1, st["height"], 100.0 * stale / max(1, total)))
print("reorgs in %.0f s per node: %s" % (secs, " ".join("%d" % (reorgs(h) - r) for h, r in zip(hosts, r0))))
EOF
}

down() {
  local f pid
  for f in "$dir"/node-*.pid "$dir"/relay-*.pid; do
    [ -e "$f" ] || continue
    pid=$(cat "$f")
    kill "$pid" 2>/dev/null || true
    rm -f "$f"
  done
  sleep 1
  # Every namespace of this prefix, also those of a run that died without its state dir.
  local ns i
  for ns in $(ip netns list 2>/dev/null | awk '{print $1}' | grep -E "^$name-[0-9]+$" || true); do
    i="${ns#"$name"-}"
    ip netns pids "$ns" 2>/dev/null | xargs -r kill -9 2>/dev/null || true
    ip netns del "$ns" 2>/dev/null || true
    ip link del "$name-h$i" 2>/dev/null || true
  done
  ip link del "$name-br" 2>/dev/null || true
  rm -f "$dir/count"
  echo "down"
}

case "${1:-}" in
  up) up "${2:-3}" "${3:-300}" "${4:-1}" ;;
  status) status ;;
  report) report "${2:-60}" ;;
  down) need_root; down ;;
  *) die "usage: netns.sh up [N [DELAY_MS [LOSS_PCT]]] | status | report [S] | down" ;;
esac
