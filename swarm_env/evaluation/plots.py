"""Figures of closed-loop episodes in the seed's style, and animations.

Drawing of the scene itself (robots, obstacles, goals, trails, horizon) lives once in
:func:`swarm_env.render.draw_scene`; this module lays out episodes on top of it. What a
controller adds to a figure is its plans' ``"overlays"`` (:attr:`Episode.overlays`), passed to
:func:`~swarm_env.render.draw_scene` by name.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarm_env.evaluation.runner import Episode
from swarm_env.render import draw_scene
from swarm_env.scenario import Scenario


def _figure(size: tuple[float, float], dpi: int) -> tuple[Figure, Axes]:
    """A figure on its own Agg canvas: no pyplot state, no global backend switch."""
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


#: Arguments of :func:`~swarm_env.render.draw_scene` this module sets itself.
_SET_HERE = ("ax", "scenario", "poses", "trails", "predicted", "title")
#: What a controller's overlays may name: the other arguments of :func:`~swarm_env.render.draw_scene`.
OVERLAY_NAMES = tuple(name for name in inspect.signature(draw_scene).parameters if name not in _SET_HERE)


def _overlays(episode: Episode, step: int) -> dict[str, Any]:
    """The overlays of ``step`` (clamped to the last step with a plan), checked against :data:`OVERLAY_NAMES`."""
    if not episode.overlays:
        return {}
    overlays = episode.overlays[min(step, len(episode.overlays) - 1)]
    for name in overlays:
        if name not in OVERLAY_NAMES:
            raise ValueError(f"overlays: {name!r} is not something draw_scene draws; expected one of {OVERLAY_NAMES}")
    return overlays


def _episode_title(title: str | None, episode: Episode) -> str:
    record = episode.record
    outcome = f"parked at step {record['parked_step']}" if record["parked_step"] is not None else "not parked"
    extra = f", {record['collisions']} collision steps" if record["collisions"] else ", no collision"
    return f"{title + ': ' if title else ''}{outcome}{extra}"


def _fit_limits(ax: Axes, scenario: Scenario, episode: Episode, margin: float = 0.1) -> None:
    """Grow the arena's limits so that every trail stays in view (equal aspect is kept)."""
    xy = episode.trajectory[..., :2].reshape(-1, 2)
    xmin, xmax, ymin, ymax = scenario.arena
    ax.set_xlim(min(xmin, xy[:, 0].min() - margin), max(xmax, xy[:, 0].max() + margin))
    ax.set_ylim(min(ymin, xy[:, 1].min() - margin), max(ymax, xy[:, 1].max() + margin))


def plot_episode(episode: Episode, scenario: Scenario, path: str | Path, title: str | None = None) -> Path:
    """Draw the final state of ``episode``, its trails and its last plan, and save it (PNG/PDF/SVG)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = _figure((6.4, 6.4), 120)
    plan = episode.last_plan
    draw_scene(
        ax,
        scenario,
        episode.trajectory[-1],
        trails=episode.trajectory,
        predicted=plan.predicted if plan is not None else None,
        title=_episode_title(title, episode),
        **_overlays(episode, len(episode.overlays) - 1),
    )
    _fit_limits(ax, scenario, episode)
    fig.tight_layout()
    fig.savefig(path)
    return path


def animate_episode(
    episode: Episode,
    scenario: Scenario,
    path: str | Path,
    title: str | None = None,
    frames: int = 120,
    fps: int = 20,
) -> Path:
    """Write an animated GIF of ``episode`` (``frames`` evenly spaced snapshots)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = _figure((5, 5), 80)
    n_steps = len(episode.trajectory)
    indices = sorted({round(i * (n_steps - 1) / max(frames - 1, 1)) for i in range(frames)})

    def frame(k: int) -> None:
        ax.clear()
        t = indices[k]
        draw_scene(
            ax,
            scenario,
            episode.trajectory[t],
            trails=episode.trajectory[: t + 1],
            title=f"{title + ': ' if title else ''}step {t}",
            **_overlays(episode, t),
        )

    fig.subplots_adjust(bottom=0.22)  # room for the legend below the axes
    animation = FuncAnimation(fig, frame, frames=len(indices))
    animation.save(path, writer=PillowWriter(fps=fps))
    return path
