"""Drawing of a parking scene, shared by the env's render modes and the evaluator's figures.

:func:`draw_scene` draws one state on a matplotlib ``Axes`` in the seed's style: robots as red
circles of their true radius with a heading mark, trails as lines, obstacles as blue discs,
goals as hollow squares, starts as rings, each robot rimmed and labelled (one colour per robot
index for its rim, start, trail, goal and predicted horizon), tube
circles of radius ``R_M`` in black around the references, and the predicted horizon dashed.
:class:`FrameCanvas` turns it into ``(H, W, 3)`` uint8 frames off screen (Agg);
:class:`HumanWindow` shows it in a matplotlib window and degrades to off-screen drawing when
the backend cannot open one (headless machines, ``MPLBACKEND=Agg``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from swarm_env.scenario import Scenario

#: Per-robot colours for trails, goals and predictions (red and blue are taken by the
#: robots and the obstacles).
ROBOT_COLOURS = (
    "tab:green",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
    "gold",
    "darkgreen",
    "navy",
    "teal",
)
ROBOT_FACE = "tab:red"
OBSTACLE_FACE = "tab:blue"


def robot_colour(index: int) -> str:
    """Colour of robot ``index``'s trail, goal and predicted horizon."""
    return ROBOT_COLOURS[index % len(ROBOT_COLOURS)]


def _points(values: Any, name: str, n_robots: int) -> np.ndarray:
    """``values`` as a float array ``(..., n_robots, >= 2)``, checked."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim < 2 or array.shape[-2] != n_robots or array.shape[-1] < 2:
        raise ValueError(f"{name}: expected shape (..., {n_robots}, 2 or 3), got {array.shape}")
    return array


def draw_scene(
    ax: Axes,
    scenario: Scenario,
    poses: np.ndarray,
    trails: np.ndarray | Sequence[np.ndarray] | None = None,
    references: np.ndarray | None = None,
    tube_radius: float | None = None,
    predicted: np.ndarray | None = None,
    title: str | None = None,
) -> Axes:
    """Draw one state of ``scenario`` on ``ax`` (metres, equal aspect, limits = ``scenario.arena``).

    Args:
        ax: the matplotlib axes (not cleared here; call ``ax.clear()`` between frames).
        scenario: obstacles, goals, robot radius and arena.
        poses: ``(N, 3)`` robot poses.
        trails: past poses, ``(T, N, >= 2)`` (e.g. the list of ``env.poses`` per step; ``env.state()`` is
            the flat global state, not the poses).
        references: tube centres ``(..., N, >= 2)`` (the tube MPC's references).
        tube_radius: radius ``R_M`` of the black tube circles around ``references``.
        predicted: predicted horizon ``(N, N_p + 1, >= 2)``, drawn dashed.
        title: axes title.

    Returns:
        ``ax``.

    Raises:
        ValueError: an array of the wrong shape, naming it.
    """
    n = scenario.n_robots
    poses = _points(poses, "poses", n)
    if poses.ndim != 2 or poses.shape[-1] < 3:
        raise ValueError(f"poses: expected shape ({n}, 3), got {poses.shape}")
    colours = [robot_colour(i) for i in range(n)]
    handles = [
        Line2D([], [], ls="", marker="o", mfc=ROBOT_FACE, mec=colours[0], mew=2, ms=9, label="robot"),
        Line2D([], [], ls="", marker="o", mfc="none", mec=colours[0], mew=1.5, ms=6, label="start"),
        Line2D([], [], ls="", marker="s", mfc="none", mec=colours[0], mew=2, ms=8, label="goal"),
        Line2D([], [], ls="", marker="o", mfc=OBSTACLE_FACE, mec="navy", ms=11, label="obstacle"),
    ]
    if scenario.n_obstacles:
        discs = [Circle(tuple(c), r) for c, r in zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True)]
        ax.add_collection(PatchCollection(discs, facecolor=OBSTACLE_FACE, edgecolor="navy", alpha=0.8, zorder=1))
    # Layers in z-order: trails, tubes, the predicted horizon, then goals and robots on top.
    if trails is not None and len(trails):
        handles.append(_draw_trails(ax, trails, colours))
    if references is not None:
        handles.append(_draw_references(ax, references, tube_radius, n))
    if predicted is not None:
        drawn = _draw_predicted(ax, predicted, colours)
        if drawn is not None:
            handles.append(drawn)
    _draw_robots(ax, scenario, poses, colours)
    _finish_axes(ax, scenario, handles, title)
    return ax


def _draw_trails(ax: Axes, trails: np.ndarray | Sequence[np.ndarray], colours: list[str]) -> Line2D:
    """Past positions ``(T, N, >= 2)`` as one line per robot; the legend handle."""
    n = len(colours)
    paths = _points(trails, "trails", n)
    if paths.ndim != 3:
        raise ValueError(f"trails: expected shape (T, {n}, 2 or 3), got {paths.shape}")
    lines = [paths[:, i, :2] for i in range(n)]
    ax.add_collection(LineCollection(lines, colors=colours, linewidths=1.2, zorder=2))
    return Line2D([], [], color=colours[0], lw=1.2, label="trail")


def _draw_references(ax: Axes, references: np.ndarray, tube_radius: float | None, n: int) -> Line2D:
    """Tube centres as crosses, with the black ``R_M`` circles when ``tube_radius`` is given; the legend handle."""
    centres = _points(references, "references", n)
    refs = centres.reshape(-1, centres.shape[-1])
    ax.plot(refs[:, 0], refs[:, 1], ls="", marker="+", color="black", ms=6, zorder=4)
    if tube_radius is None:
        return Line2D([], [], ls="", marker="+", color="black", label="reference")
    if not np.isfinite(tube_radius) or tube_radius <= 0:
        raise ValueError(f"tube_radius: expected a positive number, got {tube_radius!r}")
    tubes = [Circle(tuple(p[:2]), tube_radius) for p in refs]
    ax.add_collection(PatchCollection(tubes, facecolor="none", edgecolor="black", linewidths=0.8, zorder=3))
    return Line2D([], [], ls="", marker="o", mfc="none", mec="black", ms=11, label="tube $R_M$")


def _draw_predicted(ax: Axes, predicted: np.ndarray, colours: list[str]) -> Line2D | None:
    """The predicted horizon ``(N, N_p + 1, >= 2)``, dashed; the legend handle (``None``: nothing to see).

    A horizon in which no robot moves (all spinning, or all parked) draws no line, so it gets
    no legend entry either.
    """
    n = len(colours)
    horizon = np.asarray(predicted, dtype=np.float64)
    if horizon.ndim != 3 or horizon.shape[0] != n or horizon.shape[-1] < 2:
        raise ValueError(f"predicted: expected shape ({n}, N_p + 1, 3), got {horizon.shape}")
    if not np.any(np.abs(np.diff(horizon[..., :2], axis=1)) > 0):
        return None
    ax.add_collection(
        LineCollection([h[:, :2] for h in horizon], colors=colours, linestyles="--", linewidths=1.0, zorder=4)
    )
    return Line2D([], [], color=colours[0], ls="--", label="predicted")


def _draw_robots(ax: Axes, scenario: Scenario, poses: np.ndarray, colours: list[str]) -> None:
    """Starts as rings, robots as red discs rimmed in their colour with a heading tick and their
    index, goals as hollow squares on top (a parked robot does not hide its goal)."""
    radius = scenario.robot.radius
    starts = scenario.starts
    ax.scatter(starts[:, 0], starts[:, 1], marker="o", s=30, facecolors="none", edgecolors=colours, zorder=5)
    bodies = [Circle(tuple(p[:2]), radius) for p in poses]
    ax.add_collection(
        PatchCollection(bodies, facecolor=ROBOT_FACE, edgecolor=colours, linewidths=2.0, alpha=0.85, zorder=6)
    )
    tips = poses[:, :2] + radius * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=-1)
    ax.add_collection(LineCollection(np.stack([poses[:, :2], tips], axis=1), colors="black", linewidths=1.5, zorder=7))
    ax.scatter(scenario.goals[:, 0], scenario.goals[:, 1], marker="s", s=60, facecolors="none", edgecolors=colours,
               linewidths=2.0, zorder=8)  # fmt: skip
    for i, p in enumerate(poses):
        ax.annotate(str(i), tuple(p[:2]), xytext=(radius * 120, radius * 120), textcoords="offset points",
                    fontsize="x-small", color=colours[i], zorder=9)  # fmt: skip


def _finish_axes(ax: Axes, scenario: Scenario, handles: list[Line2D], title: str | None) -> None:
    """Limits, labels, grid, legend and title."""
    xmin, xmax, ymin, ymax = scenario.arena
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    # Below the axes, so that it never hides a goal or a robot.
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=min(len(handles), 4),
        fontsize="small",
        frameon=False,
    )
    if title:
        ax.set_title(title)


class FrameCanvas:
    """An off-screen (Agg) figure that renders scenes to ``(H, W, 3)`` uint8 arrays.

    Args:
        size: frame size in pixels ``(width, height)``.
        dpi: resolution of the figure.
    """

    def __init__(self, size: tuple[int, int] = (600, 600), dpi: int = 100) -> None:
        self.figure = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        self.ax = self.figure.add_subplot()

    def frame(self, scenario: Scenario, poses: np.ndarray, **kwargs: Any) -> np.ndarray:
        """Draw with :func:`draw_scene` (same keyword arguments) and return the RGB frame."""
        self.ax.clear()
        draw_scene(self.ax, scenario, poses, **kwargs)
        self.figure.tight_layout()
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def interactive_backend() -> bool:
    """Whether matplotlib's current backend can open a window."""
    name = matplotlib.get_backend().lower()
    if name.startswith("module://"):
        return True
    from matplotlib.backends import BackendFilter, backend_registry

    return name in backend_registry.list_builtin(BackendFilter.INTERACTIVE)


class HumanWindow:
    """A matplotlib window showing the scene, updated on every :meth:`show`.

    With a non-interactive backend (Agg on a headless machine) it warns once and draws off
    screen instead, so ``render_mode="human"`` never fails for lack of a display.

    Args:
        fps: target frame rate (the window pauses ``1 / fps`` s per frame).
    """

    def __init__(self, fps: float = 10.0) -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        self.fps = fps
        self.interactive = interactive_backend()
        if self.interactive:
            self.figure, self.ax = plt.subplots(figsize=(6, 6))
        else:
            warnings.warn(
                f"render_mode='human': matplotlib backend {matplotlib.get_backend()!r} cannot open a window; "
                "drawing off screen (use render_mode='rgb_array' for frames)",
                stacklevel=3,
            )
            self.figure = Figure(figsize=(6, 6))
            FigureCanvasAgg(self.figure)
            self.ax = self.figure.add_subplot()

    def show(self, scenario: Scenario, poses: np.ndarray, **kwargs: Any) -> None:
        """Redraw the scene with :func:`draw_scene` (same keyword arguments)."""
        self.ax.clear()
        draw_scene(self.ax, scenario, poses, **kwargs)
        if self.interactive:
            self.figure.canvas.draw_idle()
            self._plt.pause(1.0 / self.fps)
        else:
            self.figure.canvas.draw()

    def close(self) -> None:
        """Close the window (if any)."""
        if self.interactive:
            self._plt.close(self.figure)
