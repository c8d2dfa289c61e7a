"""The training curriculum: generated layouts, the thesis layout and the disturbance kinds, drawn per episode.

Each episode draws its team size ``N`` from :attr:`Curriculum.robots`, its obstacle count
uniformly in ``[min_obstacles, max_obstacles]``, the side of its square arena as a factor of
:func:`swarm_env.scenario.default_arena_size` (``N`` robots get the room the evaluated layouts
of that size get), and a generator seed; the layout is the generator ``random``'s (the name it
goes by, ``random:N=..,obstacles=..,arena=..,seed=..``, loads the same layout again). With
probability :attr:`Curriculum.mix_in_probability` a team of the mix-in scenario's size gets that
scenario instead (``thesis``). The episode's disturbance is one of
:attr:`Curriculum.disturbances`, names of :data:`DISTURBANCES`.

Held-out layouts are never drawn: the generator seeds come from
``[TRAIN_SEED_LOW, HELD_OUT_SEED_BASE)``. Every generated set evaluated in this repository
(the layouts of ``results/``, the comparison's held-out ``seed=1000000000..``, the tests')
uses seeds below :data:`TRAIN_SEED_LOW` or at or above
:data:`train.adapter.HELD_OUT_SEED_BASE`; ``tests/test_curriculum.py`` reads them and checks.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.scenario import Scenario, default_arena_size, load_scenario, random_scenario
from swarm_env.validation import check_choice, check_int, check_number

#: Lowest generator seed of a curriculum layout; evaluated sets use seeds below it (or >= HELD_OUT_SEED_BASE).
TRAIN_SEED_LOW = 1_000_000
#: The random-layout seeds at or above this value are held out (train.adapter.HELD_OUT_SEED_BASE, same value).
HELD_OUT_SEED_BASE = 1_000_000_000

#: The disturbance kinds an episode can draw: name -> scenario overrides. The bounded and Gaussian
#: multiplicative 0.4 of the seed's experiments and the safety table; additive 0.05 m/s, the
#: table's counterexample magnitude (a quarter of v_max).
DISTURBANCES: dict[str, dict[str, Any]] = {
    "none": {"disturbance": "none"},
    "multiplicative": {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4},
    "gaussian": {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4},
    "additive": {"disturbance": "additive", "distribution": "bounded", "magnitude": 0.05},
}
DisturbanceName = typing.Literal["none", "multiplicative", "gaussian", "additive"]


@dataclass(frozen=True)
class Curriculum:
    """A seeded source of training episodes: a layout and a disturbance per draw.

    Attributes:
        robots: the team sizes ``N`` an episode draws from (uniformly).
        min_obstacles: fewest obstacles of a generated layout.
        max_obstacles: most obstacles of a generated layout.
        arena_scale: ``(low, high)``: the arena's side is ``default_arena_size(N)`` times a
            factor drawn uniformly in between (rounded to cm, so the name reloads the layout).
        mix_in: the fixed scenario mixed in (a built-in name or path).
        mix_in_probability: probability that a team of ``mix_in``'s size gets ``mix_in``.
        disturbances: names of :data:`DISTURBANCES` an episode draws from (uniformly).
    """

    robots: tuple[int, ...] = (3,)
    min_obstacles: int = 0
    max_obstacles: int = 3
    arena_scale: tuple[float, float] = (0.9, 1.25)
    mix_in: str = "thesis"
    mix_in_probability: float = 0.2
    disturbances: tuple[str, ...] = ("none",)

    def __post_init__(self) -> None:
        if not self.robots:
            raise ValueError("robots: expected one or more team sizes, got ()")
        for n in self.robots:
            check_int("robots", n, 1)
        check_int("min_obstacles", self.min_obstacles, 0)
        check_int("max_obstacles", self.max_obstacles, 0)
        if self.max_obstacles < self.min_obstacles:
            raise ValueError(
                f"max_obstacles: must be >= min_obstacles ({self.min_obstacles}), got {self.max_obstacles}"
            )
        if len(self.arena_scale) != 2 or not 0 < self.arena_scale[0] <= self.arena_scale[1]:
            raise ValueError(f"arena_scale: expected (low, high) with 0 < low <= high, got {self.arena_scale!r}")
        for scale in self.arena_scale:
            check_number("arena_scale", scale, positive=True)
        if not 0.0 <= check_number("mix_in_probability", self.mix_in_probability) <= 1.0:
            raise ValueError(f"mix_in_probability: expected a number in [0, 1], got {self.mix_in_probability!r}")
        if not self.disturbances:
            raise ValueError("disturbances: expected one or more names, got ()")
        for name in self.disturbances:
            check_choice("disturbances", name, tuple(DISTURBANCES), "disturbance")
        load_scenario(self.mix_in)  # a bad name fails here, not at the first draw

    def layout(self, rng: np.random.Generator) -> Scenario:
        """One layout, without disturbance overrides: ``mix_in`` or a generated one."""
        n_robots = int(rng.choice(self.robots))
        mix_in = load_scenario(self.mix_in)
        if self.mix_in_probability > 0 and mix_in.n_robots == n_robots and rng.random() < self.mix_in_probability:
            return mix_in
        n_obstacles = int(rng.integers(self.min_obstacles, self.max_obstacles + 1))
        arena = round(default_arena_size(n_robots) * float(rng.uniform(*self.arena_scale)), 2)
        seed = int(rng.integers(TRAIN_SEED_LOW, HELD_OUT_SEED_BASE))
        scenario = random_scenario(n_robots=n_robots, n_obstacles=n_obstacles, seed=seed, arena_size=arena)
        # The generator's own name leaves the arena out; this one loads the same layout.
        return scenario.with_overrides(name=f"random:N={n_robots},obstacles={n_obstacles},arena={arena:g},seed={seed}")

    def draw(self, rng: np.random.Generator) -> tuple[Scenario, str]:
        """One episode's scenario, its disturbance applied; and the disturbance's name."""
        scenario = self.layout(rng)
        disturbance = str(rng.choice(self.disturbances))
        return scenario.with_overrides(**DISTURBANCES[disturbance]), disturbance
