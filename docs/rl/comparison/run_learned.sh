#!/bin/bash
# The learned policies of the RL comparison, with and without the shield (resumable: --results/--resume).
# Usage: run_learned.sh CONTROLLER TAG   (results in CONDITION.TAG.jsonl)
#   run_learned.sh ppo:docs/rl/model.zip rl
#   run_learned.sh maskable-ppo:docs/rl/maskable/model.zip mppo
cd "$(dirname "$0")/../../.."
C="$1"
T="$2"
E=".venv/bin/swarm-eval --no-progress --workers 1 --resume"
D=docs/rl/comparison
H="random:N=3,obstacles=2,seed=1000000000..1000000099"
M="--disturbance multiplicative --distribution bounded --magnitude 0.4"
for S in "" "--shield"; do
  $E --controller "$C" $S --scenario thesis --seeds 0..9 --results "$D/thesis.$T.jsonl"
  $E --controller "$C" $S --scenario thesis $M --seeds 0..99 --results "$D/thesis_mult.$T.jsonl"
  $E --controller "$C" $S --scenario "$H" --results "$D/heldout.$T.jsonl"
done
echo "LEARNED_SWEEPS_DONE $C"
