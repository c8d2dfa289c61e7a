"""Shared scenario fixtures.

``make_scenario`` builds a small validated scenario on the thesis robot (one place for the
"thesis dict with other robots and obstacles" that many tests need); ``thesis`` is the built-in
scenario; ``distribution_checks`` runs a test with torch's checks of distribution arguments on and
off. Closed-loop outcome tests carry the ``slow`` marker: ``pytest -m "not slow"`` skips
them while iterating; the README's test command runs everything.
"""

from collections.abc import Callable, Sequence

import pytest

from swarm_env.scenario import Scenario, load_scenario, scenario_from_dict


@pytest.fixture(scope="session")
def thesis() -> Scenario:
    return load_scenario("thesis")


def build_scenario(
    starts: Sequence[Sequence[float]],
    goals: Sequence[Sequence[float]],
    obstacles: Sequence[tuple[Sequence[float], float]] = (),
    name: str = "case",
    **top: object,
) -> Scenario:
    """The thesis robot and settings with other robots (``start`` x, y, theta; ``goal`` x, y) and obstacles."""
    raw = load_scenario("thesis").to_dict()
    raw.update(
        name=name,
        robots=[
            {"start": [float(v) for v in s], "goal": [float(v) for v in g]} for s, g in zip(starts, goals, strict=True)
        ],
        obstacles=[{"center": [float(v) for v in c], "radius": float(r)} for c, r in obstacles],
        controllers={},
    )
    raw.pop("arena", None)
    raw.update(top)
    return scenario_from_dict(raw, name)


@pytest.fixture
def make_scenario() -> Callable[..., Scenario]:
    return build_scenario


@pytest.fixture(params=[True, False], ids=["validated", "unvalidated"])
def distribution_checks(request):
    """torch's checks of distribution arguments on, and off (as importing torchrl leaves them); the setting restored."""
    from torch.distributions import Distribution

    before = Distribution._validate_args
    Distribution.set_default_validate_args(request.param)
    yield request.param
    Distribution.set_default_validate_args(before)
