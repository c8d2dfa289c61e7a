"""The training curriculum (train.curriculum): what it draws, and that no evaluated layout is among it."""

import gzip
import json
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from swarm_env.scenario import default_arena_size, expand_scenarios, load_scenario
from train.curriculum import DISTURBANCES, HELD_OUT_SEED_BASE, TRAIN_SEED_LOW, Curriculum

ROOT = Path(__file__).parents[1]
SEED = re.compile(r"seed=(\d+)(?:\.\.(\d+))?")


def evaluated_seeds() -> set[int]:
    """Every generator seed of a generated layout evaluated in the repository.

    The episode lines under results/, the comparison's conditions, the held-out layouts of
    training-time evaluation, and every ``seed=A`` / ``seed=A..B`` of a generator name written in
    the sources, tests and documentation.
    """
    seeds: set[int] = set()
    for path in (ROOT / "results").rglob("*.jsonl*"):
        opener = gzip.open if path.suffix == ".gz" else open
        with opener(path, "rt") as lines:
            for line in lines:
                name = json.loads(line).get("scenario")
                if isinstance(name, str) and (found := SEED.search(name)):
                    seeds.add(int(found.group(1)))
    from train.comparison import CONDITIONS

    for condition in CONDITIONS.values():
        for name in expand_scenarios(condition.scenario):
            if found := SEED.search(name):
                seeds.add(int(found.group(1)))
    from train.adapter import held_out_scenarios

    seeds.update(int(SEED.search(s.name).group(1)) for s in held_out_scenarios(100))
    for folder in ("train", "swarm_env", "baselines", "benchmarks", "tests", "docs", "examples"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".md", ".toml", ".rst") and path.is_file():
                for match in re.finditer(r"random:[^\s\"'`]*?" + SEED.pattern, path.read_text(errors="ignore")):
                    low, high = int(match.group(1)), int(match.group(2) or match.group(1))
                    seeds.update(range(low, min(high, low + 10_000) + 1))
    return seeds


def test_the_held_out_seed_base_is_the_adapters():
    from train.adapter import HELD_OUT_SEED_BASE as ADAPTER_BASE

    assert HELD_OUT_SEED_BASE == ADAPTER_BASE


def test_no_evaluated_layout_is_in_the_curriculum():
    seeds = evaluated_seeds()
    # The sets the comparison and the thesis runs evaluate are among those found.
    assert {0, 99, HELD_OUT_SEED_BASE, HELD_OUT_SEED_BASE + 99} <= seeds
    assert not [s for s in seeds if TRAIN_SEED_LOW <= s < HELD_OUT_SEED_BASE]
    curriculum = Curriculum(robots=(3, 6, 12), max_obstacles=4, mix_in_probability=0.2)
    rng = np.random.default_rng(0)
    evaluated_starts = {
        np.round(load_scenario(name).starts, 6).tobytes()
        for name in expand_scenarios("random:N=3,obstacles=2,seed=1000000000..1000000099")
        + expand_scenarios("random:N=3,obstacles=2,seed=0..99")
    }
    for _ in range(300):
        scenario = curriculum.layout(rng)
        if scenario.name == "thesis":
            continue
        seed = int(SEED.search(scenario.name).group(1))
        assert TRAIN_SEED_LOW <= seed < HELD_OUT_SEED_BASE and seed not in seeds
        assert np.round(scenario.starts, 6).tobytes() not in evaluated_starts


def test_draws_cover_the_team_sizes_obstacles_arenas_thesis_and_disturbances():
    curriculum = Curriculum(robots=(3, 12), max_obstacles=3, disturbances=tuple(DISTURBANCES))
    rng = np.random.default_rng(1)
    sizes, obstacles, kinds, scales, thesis = Counter(), Counter(), Counter(), [], 0
    for _ in range(400):
        scenario, disturbance = curriculum.draw(rng)
        sizes[scenario.n_robots] += 1
        kinds[disturbance] += 1
        expected = DISTURBANCES[disturbance]
        assert scenario.disturbance.kind == expected["disturbance"]
        if disturbance != "none":
            assert scenario.disturbance.distribution == expected["distribution"]
            assert scenario.disturbance.magnitude == expected["magnitude"]
        if scenario.name.startswith("thesis"):
            thesis += 1
            continue
        obstacles[len(scenario.obstacle_radii)] += 1
        side = scenario.arena[1] - scenario.arena[0]
        scales.append(side / default_arena_size(scenario.n_robots))
    assert set(sizes) == {3, 12} and set(obstacles) == {0, 1, 2, 3} and set(kinds) == set(DISTURBANCES)
    # thesis is drawn for N = 3 only, with probability 0.2: about 0.2 * 200 of the 400 draws.
    assert 20 <= thesis <= 60
    assert 0.9 - 1e-9 <= min(scales) < 0.95 and 1.2 < max(scales) <= 1.25 + 0.01


def test_a_drawn_name_loads_the_same_layout():
    rng = np.random.default_rng(2)
    drawn = next(s for s in iter(lambda: Curriculum().layout(rng), None) if s.name.startswith("random"))
    again = load_scenario(drawn.name)
    np.testing.assert_array_equal(again.starts, drawn.starts)
    np.testing.assert_array_equal(again.goals, drawn.goals)
    assert again.arena == drawn.arena


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"robots": ()}, "robots"),
        ({"robots": (0,)}, "robots"),
        ({"max_obstacles": -1}, "max_obstacles"),
        ({"min_obstacles": 3, "max_obstacles": 2}, "max_obstacles"),
        ({"arena_scale": (1.2, 1.0)}, "arena_scale"),
        ({"mix_in_probability": 1.5}, "mix_in_probability"),
        ({"disturbances": ("wind",)}, "disturbances"),
        ({"mix_in": "nowhere"}, "nowhere"),
    ],
)
def test_bad_settings_raise_naming_the_field(settings, field):
    with pytest.raises(ValueError, match=field):
        Curriculum(**settings)
