#!/usr/bin/env bash
# Every benchmark from a fresh checkout, in one command: bash benchmarks/run_all.sh
# The peers (MPE2, VMAS) go into their own venv .bench, never into the main one: mpe2 pulls
# pygame-ce, which overwrites pygame. torch's CPU wheel first (an unpinned torch is CUDA).
# The bench extra pins the peers (mpe2==1.1.1, vmas==1.5.2); a benchmark whose peer is
# missing exits non-zero, and so does this script (set -e).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .bench/bin/python ]; then
  python3 -m venv .bench
  .bench/bin/pip install -q --upgrade pip
  .bench/bin/pip install -q torch==2.13.0
fi
# Every run: a .bench made before the pins gets the pinned peers (a no-op when it has them).
.bench/bin/pip install -q -e '.[bench,rl,torchrl]'
for script in env_throughput batched_throughput torchrl_throughput memory mpc_solve_time tube_solve_time \
  train_throughput sweep_throughput shield_overhead; do
  echo "== python -m benchmarks.${script}"
  .bench/bin/python -m "benchmarks.${script}"
done
