#!/bin/bash
# The learned policies of the RL comparison, with and without the shield (resumable: --results/--resume).
# Usage: run_rl.sh CONTROLLER  (e.g. ppo:docs/rl/model.zip or maskable-ppo:docs/rl/maskable/model.zip)
cd "$(dirname "$0")/../../.."
C="$1"
E=".venv/bin/swarm-eval --no-progress --workers 1 --resume"
D=docs/rl/comparison
H="random:N=3,obstacles=2,seed=1000000000..1000000099"
M="--disturbance multiplicative --distribution bounded --magnitude 0.4"
for S in "" "--shield"; do
  $E --controller "$C" $S --scenario thesis --seeds 0..9 --results $D/thesis.rl.jsonl
  $E --controller "$C" $S --scenario thesis $M --seeds 0..99 --results $D/thesis_mult.rl.jsonl
  $E --controller "$C" $S --scenario "$H" --results $D/heldout.rl.jsonl
done
echo "RL_SWEEPS_DONE $C"
