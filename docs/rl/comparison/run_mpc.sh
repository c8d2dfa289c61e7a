#!/bin/bash
# MPC + greedy + random+shield sweeps for the RL comparison on the thesis layout (resumable);
# the held-out layouts: run_mpc_heldout.sh.
cd "$(dirname "$0")/../../.."
E=".venv/bin/swarm-eval --no-progress --workers 1 --resume"
D=docs/rl/comparison
$E --controller nominal,robust,stochastic,tube,greedy --scenario thesis --seeds 0..9 --results $D/thesis.jsonl
$E --controller random --shield --scenario thesis --seeds 0..9 --results $D/thesis.jsonl
$E --controller nominal,stochastic,greedy --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 --results $D/thesis_mult.jsonl
$E --controller random --shield --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 --results $D/thesis_mult.jsonl
$E --controller robust --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 --results $D/thesis_mult.jsonl
echo MPC_SWEEPS_DONE
