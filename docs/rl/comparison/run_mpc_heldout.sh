#!/bin/bash
# The held-out layouts for the MPCs, greedy and random + shield (resumable), cheapest first.
cd "$(dirname "$0")/../../.."
E=".venv/bin/swarm-eval --no-progress --workers 1 --resume"
D=docs/rl/comparison
H="random:N=3,obstacles=2,seed=1000000000..1000000099"
$E --controller nominal,stochastic,greedy --scenario "$H" --results $D/heldout.jsonl
$E --controller random --shield --scenario "$H" --results $D/heldout.jsonl
$E --controller robust --scenario "$H" --results $D/heldout.jsonl
$E --controller tube --scenario "$H" --results $D/heldout.jsonl
echo MPC_HELDOUT_DONE
