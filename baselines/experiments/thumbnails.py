"""``swarm-thumbnails``: a thumbnail of every built-in scenario, starts joined to goals by arrows.

Writes ``DIR/<name>.png`` for each built-in scenario and ``DIR/random.png`` for one draw of the
seeded generator, into ``DIR = results/scenarios`` unless ``--out`` says otherwise::

    swarm-thumbnails                  # the committed results/scenarios
    python -m baselines.experiments.thumbnails --out /tmp/scenarios
"""

from __future__ import annotations

import argparse
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarm_env import builtin_scenarios, load_scenario
from swarm_env.render import draw_scene, robot_colour

#: Where the committed results lie (relative to the repository root, where the command runs).
DEFAULT_OUT = Path("results/scenarios")
#: The generator's thumbnail: one draw, named by the generator.
GENERATED = "random:N=6,obstacles=3,seed=4"


def draw_thumbnail(name: str, path: Path) -> Path:
    """Scenario ``name`` at its start, an arrow from each robot to its goal, as a 256 x 256 PNG at ``path``."""
    scenario = load_scenario(name)
    # An off-screen figure of its own: no global matplotlib backend is switched.
    fig = Figure(figsize=(3.2, 3.2), dpi=80)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_scene(ax, scenario, scenario.starts, title=name)
    for i, (start, goal) in enumerate(zip(scenario.starts, scenario.goals, strict=True)):
        ax.annotate("", goal, start[:2], arrowprops={"arrowstyle": "->", "color": robot_colour(i), "lw": 0.8})
    legend = ax.get_legend()
    if legend is not None:
        legend.remove()
    fig.tight_layout()
    fig.savefig(path)
    return path


def main(argv: list[str] | None = None) -> int:
    """Draw every thumbnail into ``--out``; print each file's path."""
    parser = argparse.ArgumentParser(prog="swarm-thumbnails", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in [*builtin_scenarios(), GENERATED]:
        print(draw_thumbnail(name, args.out / f"{name.split(':')[0]}.png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
