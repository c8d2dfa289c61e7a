"""Tutorial: add a scenario generator, a family of seeded layouts named ``NAME:key=value,...``.

A generator is a :class:`swarm_env.scenario.ScenarioGenerator`: the function that builds a
:class:`~swarm_env.scenario.Scenario` from keyword arguments, and the keys its names take
(:class:`~swarm_env.scenario.NameField`: an integer or a real, with its keyword). Put it in a
module of your package and name it in one line of the package's ``pyproject.toml`` (here the
module is this file, ``add_generator``; in a package of yours, ``your_package.module:RING``)::

    [project.entry-points."swarm_env.generators"]
    ring = "add_generator:RING"

Once the package is installed, ``load_scenario("ring:N=6,seed=3")``, the env
(``parallel_env("ring:N=6")``) and ``swarm-eval --scenario 'ring:N=6,seed=0..99'`` (one integer
key may carry a range: 100 layouts) all use it. Run this file to build one layout without
installing anything.
"""

import numpy as np

from swarm_env.scenario import NameField, Scenario, ScenarioGenerator, load_scenario, scenario_from_dict
from swarm_env.validation import check_int, check_number, errors_from


def ring_scenario(n_robots: int = 4, radius: float = 1.0, seed: int = 0) -> Scenario:
    """``n_robots`` evenly spaced on a circle, each parking at the opposite point: every path crosses the centre.

    The seed turns the ring by a uniform angle. Robot model, ``dt``, tolerance and disturbance
    are those of ``thesis``.

    Raises:
        ValueError: a bad argument, or robots that overlap on the ring (naming them).
    """
    with errors_from("ring_scenario"):
        check_int("n_robots", n_robots, 1)
        check_number("radius", radius, positive=True)
        check_int("seed", seed, 0)
    template = load_scenario("thesis").to_dict()
    angles = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi) + 2.0 * np.pi * np.arange(n_robots) / n_robots
    points = radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (N, 2)
    edge = radius + 0.5
    template.update(
        name=f"ring:N={n_robots},radius={radius:g},seed={seed}",
        description=f"{n_robots} robots on a ring of radius {radius:g} m swapping across it (seed {seed}).",
        arena=[-edge, edge, -edge, edge],
        robots=[
            {"start": [float(x), float(y), float(np.arctan2(-y, -x))], "goal": [float(-x), float(-y)]}
            for x, y in points
        ],
        obstacles=[],
        controllers={},
    )
    return scenario_from_dict(template, source=template["name"])


#: The generator ``ring``: the keys of its names and the keywords of :func:`ring_scenario`.
RING = ScenarioGenerator(
    ring_scenario,
    {
        "N": NameField.integer("n_robots", 1),
        "radius": NameField.real("radius", positive=True),
        "seed": NameField.integer("seed", 0),
    },
)


if __name__ == "__main__":
    scenario = RING(n_robots=6, seed=3)
    print(scenario.name, "-", scenario.description)
    print("starts:", np.round(scenario.starts, 3).tolist())
