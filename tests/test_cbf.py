"""Barrier certificates (SPEC section 12): no collision on layouts no other test uses."""

from __future__ import annotations

import pytest

from baselines.cbf import CBFController
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import load_scenario


@pytest.mark.parametrize("seed", [101, 102])
def test_cbf_never_collides_on_fresh_layouts(seed):
    sc = load_scenario(f"random:N=12,obstacles=8,arena=5.66,seed={seed}")
    episode = run_episode(CBFController(sc), sc, 0, max_steps=400)
    assert episode.record["collisions"] == 0


@pytest.mark.parametrize("value,field", [(0.0, "gamma"), (1.5, "gamma"), (2, "horizon")])
def test_bad_settings_name_the_field(value, field):
    with pytest.raises(ValueError, match=field):
        CBFController("thesis", **{field: value})
