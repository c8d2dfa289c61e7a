"""Draw a thumbnail of every built-in scenario into docs/scenarios/NAME.png (for the README).

Run: python docs/make_thumbnails.py
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarm_env import builtin_scenarios, load_scenario
from swarm_env.render import draw_scene, robot_colour

OUT = Path(__file__).parent / "scenarios"


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name in [*builtin_scenarios(), "random:N=6,obstacles=3,seed=4"]:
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
        fig.savefig(OUT / f"{name.split(':')[0]}.png")
        print(OUT / f"{name.split(':')[0]}.png")


if __name__ == "__main__":
    main()
