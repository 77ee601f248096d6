#!/usr/bin/env bash
# The experiment ("the more workers, the faster each one learns"), on the
# simulated swarm (sim/, the chain's own block template and the devnet genesis):
#
#   scripts/experiment.sh                  N in 1,2,3,4,8 x seeds 1..16 -> results/experiment.{csv,svg,md} (~18 min)
#   scripts/experiment.sh --seeds 1,2      any `swarm-sim experiment` flag passes through
#   scripts/experiment.sh byzantine        the Byzantine-worker runs -> results/byzantine.{csv,md}
#   scripts/experiment.sh trust            the Byzantine-miner grid -> results/trust.{csv,md,svg}
#   scripts/experiment.sh sybil            the Sybil grid (compute x pseudonyms x timing) -> results/sybil.{csv,md,svg}
#   scripts/experiment.sh nodes --workers 3 --seed 1   the same measure on real swarm-node processes
#
# Builds in release once. Long: run it in the background, e.g.
#   scripts/experiment.sh > experiment.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
cmd=experiment
case "${1:-}" in
  byzantine|trust|sybil|nodes|run) cmd="$1"; shift ;;
esac
if [ "$cmd" = nodes ]; then
  cargo build --release -p swarm-node -p swarm-sim
  exec "$target/release/swarm-sim" nodes --node-bin "$target/release/swarm-node" "$@"
fi
cargo build --release -p swarm-sim
exec "$target/release/swarm-sim" "$cmd" "$@"
