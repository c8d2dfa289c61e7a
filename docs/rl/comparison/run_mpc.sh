#!/bin/bash
# MPC + greedy + random+shield sweeps for the RL comparison (resumable).
cd /work/main
E=".venv/bin/swarm-eval --no-progress --workers 1 --resume"
D=docs/rl/comparison
H="random:N=3,obstacles=2,seed=1000000000..1000000099"
$E --controller nominal,robust,stochastic,tube,greedy --scenario thesis --seeds 0..9 --results $D/thesis.jsonl --json $D/thesis_mpc.json
$E --controller random --shield --scenario thesis --seeds 0..9 --results $D/thesis.jsonl --json $D/thesis_random_shield.json
$E --controller nominal,stochastic,greedy --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 --results $D/thesis_mult.jsonl --json $D/thesis_mult_mpc.json
$E --controller random --shield --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 --results $D/thesis_mult.jsonl --json $D/thesis_mult_random_shield.json
$E --controller robust --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 --results $D/thesis_mult.jsonl --json $D/thesis_mult_robust.json
$E --controller nominal,stochastic,greedy --scenario "$H" --results $D/heldout.jsonl --json $D/heldout_mpc.json
$E --controller random --shield --scenario "$H" --results $D/heldout.jsonl --json $D/heldout_random_shield.json
$E --controller robust,tube --scenario "$H" --results $D/heldout.jsonl --json $D/heldout_robust_tube.json
echo MPC_SWEEPS_DONE
