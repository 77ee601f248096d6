#!/usr/bin/env bash
# The whole test run (what .ci/run calls): every test, the learning tests again on the
# other gemm path, then formatting and lints.
#
# Training arithmetic differs between CPUs with AVX-512F (rl's own FMA kernel) and those
# without (matrixmultiply), so a learning check must hold on both. The second pass runs
# on the path the first did not take: SWARM_RL_KERNEL=portable where the CPU has
# AVX-512F, otherwise SWARM_RL_KERNEL=avx512-model (a bit-exact portable model of the
# AVX-512 kernel, see rl/src/gemm/kernel.rs).
set -euo pipefail
cd "$(dirname "$0")/.."
log="$(mktemp)"
trap 'rm -f "$log"' EXIT

# The dashboard test drives a real browser: Debian's chromium and chromedriver. Installed
# here when missing and this is root with apt (CI's machines); once they are in, the test
# must run rather than skip. Elsewhere it says it skipped.
if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null; then
    echo "installing chromium and chromium-driver for the dashboard test"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q chromium chromium-driver > /dev/null 2>&1 ||
      { apt-get update -q > /dev/null 2>&1 && apt-get install -y -q chromium chromium-driver > /dev/null 2>&1; } ||
      echo "could not install chromium: the dashboard test will skip"
  fi
fi
if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then
  export SWARM_REQUIRE_BROWSER=1
fi
# The separate-hosts test puts nodes in network namespaces with lossy links: root and
# nftables. Installed the same way; required once root has it.
if [ "$(id -u)" = 0 ]; then
  if ! command -v nft > /dev/null && command -v apt-get > /dev/null; then
    echo "installing nftables for the separate-hosts test"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q nftables > /dev/null 2>&1 ||
      { apt-get update -q > /dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q nftables > /dev/null 2>&1; } ||
      echo "could not install nftables: the separate-hosts test will skip"
  fi
  if command -v nft > /dev/null && ip netns add swt-ci-probe 2> /dev/null; then
    ip netns del swt-ci-probe
    export SWARM_REQUIRE_NETNS=1
  fi
fi

cargo test --workspace --release 2>&1 | tee -a "$log"

if grep -qw avx512f /proc/cpuinfo 2>/dev/null; then other=portable; else other=avx512-model; fi
echo "learning tests again with SWARM_RL_KERNEL=$other"
# --workspace keeps the first run's feature set, so nothing is compiled again.
SWARM_RL_KERNEL="$other" cargo test --workspace --release \
  --test arm_learning --test cartpole --test byzantine --test devnet3 --test byzantine_miner --test trust --test leakage --test linkage 2>&1 | tee -a "$log"

cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings

# One closing line for the whole run (every `test result:` line above, both passes).
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i) ~ /^passed;?$/) p += $(i-1); if ($(i) ~ /^failed;?$/) f += $(i-1) } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$log"
