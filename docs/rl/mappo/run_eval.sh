#!/bin/bash
# The BenchMARL MAPPO reference policy through the shared evaluator, as the RL comparison's other rows (resumable).
cd "$(dirname "$0")/../../.." || exit 1
E=".venv/bin/swarm-eval --no-progress --workers 1 --resume --controller benchmarl:docs/rl/mappo/policy.pt"
D=docs/rl/mappo
H="random:N=3,obstacles=2,seed=1000000000..1000000099"
$E --scenario thesis --seeds 0..9 --results $D/episodes.jsonl --json $D/thesis.json
$E --scenario thesis --disturbance multiplicative --distribution bounded --magnitude 0.4 --seeds 0..99 \
  --results $D/episodes_mult.jsonl --json $D/thesis_mult.json
$E --scenario "$H" --results $D/episodes_heldout.jsonl --json $D/heldout.json
# The policy as trained (motions sampled, seeded per episode): the thesis start is fixed, so only sampling varies it.
$E --no-deterministic --scenario thesis --seeds 0..29 --results $D/episodes_sampled.jsonl --json $D/thesis_sampled.json
