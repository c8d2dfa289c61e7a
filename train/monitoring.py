"""What a ``swarm-train`` run shows and records: SB3 callbacks and the learning-curve figure.

- :class:`ProgressBar`: a tqdm bar over robot-steps.
- :class:`EpisodeCharts`: parked fraction and collision rate of the ended training episodes.
- :class:`SharedEvaluation`: the current policy through the shared evaluator, periodically.
- :func:`plot_learning_curve`: the TensorBoard scalars of a run as ``learning_curve.png``.

Apart from :mod:`train.ppo` so that the ``swarm-train`` command (settings, flags, errors)
imports without the ``rl`` extra and can say how to install it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

from baselines.shield import ShieldedController
from swarm_env.evaluation.controller import Controller
from swarm_env.evaluation.report import summarize
from swarm_env.evaluation.runner import evaluate
from swarm_env.scenario import Scenario
from train.policy import PPOController


class ProgressBar(BaseCallback):
    """A tqdm bar over robot-steps (SB3's own bar needs ``rich``, not a dependency here).

    ``total`` should be what SB3 will run: ``total_timesteps`` rounded up to whole rollouts,
    so that the bar ends at its total instead of overshooting it.
    """

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, unit="robot-step", unit_scale=True, desc="swarm-train", smoothing=0.05)

    def _on_step(self) -> bool:
        # SB3 calls _on_training_start before the first step, so the bar exists here.
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class EpisodeCharts(BaseCallback):
    """``charts/train_parked_fraction`` and ``charts/train_collision_rate`` over ended training episodes."""

    def __init__(self) -> None:
        super().__init__()
        self.parked: list[float] = []
        self.collided: list[float] = []

    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        for k in np.flatnonzero(dones):
            self.parked.append(float(infos[k]["parked"]))
            self.collided.append(float(infos[k]["collided"]))
        return True

    def _on_rollout_end(self) -> None:
        if self.parked:
            self.logger.record("charts/train_parked_fraction", float(np.mean(self.parked)))
            self.logger.record("charts/train_collision_rate", float(np.mean(self.collided)))
            self.parked, self.collided = [], []


class SharedEvaluation(BaseCallback):
    """Every ``every`` robot-steps: the current policy through :func:`swarm_env.evaluation.runner.evaluate`.

    Logs ``charts/eval_success_rate``, ``charts/eval_collision_rate``,
    ``charts/eval_parked_fraction`` (robots within tolerance at the end) and
    ``charts/eval_final_distance`` (mean, m); with held-out random scenarios, the same under
    ``charts/eval_random_...`` (one episode each).
    """

    def __init__(
        self,
        scenario: Scenario,
        every: int,
        episodes: int,
        max_steps: int | None,
        held_out: list[Scenario],
        controller: type[PPOController] = PPOController,
        shield: bool = False,
    ) -> None:
        """Args: the training scenario, robot-steps between runs (0: only on demand), episodes on it, their
        cap, the held-out layouts, the controller class of the model, and whether to run behind the shield.
        """
        super().__init__()
        self.controller = controller
        self.shield = shield
        self.scenario = scenario
        self.held_out = held_out
        self.every = every
        self.episodes = episodes
        self.max_steps = max_steps
        self.next_at = every if every else None
        self.history: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        if self.next_at is not None and self.num_timesteps >= self.next_at:
            self.next_at += self.every
            self.run()
        return True

    def _measure(self, scenarios: list[Scenario], episodes: int) -> dict[str, float]:
        records = []
        for scenario in scenarios:
            controller: Controller = self.controller(scenario, model=self.model)
            if self.shield:
                controller = ShieldedController(controller)
            result, _ = evaluate(
                controller, scenario, episodes=episodes, seed=0, max_steps=self.max_steps, show_progress=False
            )
            records += result["episodes"]
        distances = np.concatenate([e["final_distance"] for e in records])
        summary = summarize(records)
        return {
            "success_rate": float(summary["success_rate"]),
            "collision_rate": float(summary["collision_rate"]),
            "parked_fraction": float(np.mean(distances <= self.scenario.goal_tolerance)),
            "final_distance": float(distances.mean()),
        }

    def run(self) -> dict[str, Any]:
        """Evaluate now, log the numbers to TensorBoard and append them to :attr:`history`."""
        entry: dict[str, Any] = {"timesteps": int(self.num_timesteps)}
        entry.update(self._measure([self.scenario], self.episodes))
        if self.held_out:
            entry.update({f"random_{k}": v for k, v in self._measure(self.held_out, 1).items()})
        self.history.append(entry)
        for key, value in entry.items():
            if key != "timesteps":
                self.logger.record(f"charts/eval_{key}", value)
        self.logger.dump(self.num_timesteps)
        return entry


# --------------------------------------------------------------------------- learning curve

#: (panel title, what an empty panel means, [(TensorBoard tag, label)]) of the learning-curve figure.
#: Labels are formatted with ``scenario`` (its name) and ``held_out`` (number of held-out layouts).
CURVE_PANELS = (
    (
        "episode return per robot (training)",
        "no training episode ended yet",
        [("rollout/ep_rew_mean", "mean return")],
    ),
    (
        "training episodes",
        "no training episode ended yet",
        [("charts/train_parked_fraction", "robots parked at the end"), ("charts/train_collision_rate", "collided")],
    ),
    (
        "shared evaluator (deterministic policy)",
        "no evaluation yet",
        [
            ("charts/eval_success_rate", "success, {scenario}"),
            ("charts/eval_collision_rate", "collision, {scenario}"),
            ("charts/eval_random_success_rate", "success, {held_out} held-out random layouts"),
            ("charts/eval_random_collision_rate", "collision, {held_out} held-out random layouts"),
        ],
    ),
)

Scalars = dict[str, tuple[list[int], list[float]]]


def read_scalars(tb_dir: str | Path) -> Scalars:
    """The scalars of the last TensorBoard run under ``tb_dir``: tag -> (steps, values).

    Raises:
        ValueError: no event file under ``tb_dir``.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runs = sorted({p.parent for p in Path(tb_dir).rglob("events.out.tfevents.*")})
    if not runs:
        raise ValueError(f"tb_dir: no TensorBoard event files under {str(tb_dir)!r}")
    accumulator = EventAccumulator(str(runs[-1]), size_guidance={"scalars": 0})
    accumulator.Reload()
    scalars: Scalars = {}
    for tag in accumulator.Tags()["scalars"]:
        events = accumulator.Scalars(tag)
        scalars[tag] = ([e.step for e in events], [e.value for e in events])
    return scalars


def _draw_panel(ax: Axes, title: str, empty: str, series: list[tuple[str, list[int], list[float]]]) -> None:
    """One panel: each series as a line with markers (a single point stays visible), or a note when none."""
    for label, steps, values in series:
        # Collision lines dashed: at equal rates they would hide the success line beneath them.
        style = "--" if "collision" in label or label == "collided" else "-"
        ax.plot(steps, values, style, marker="o", markersize=3, label=label)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("robot-steps")
    ax.grid(alpha=0.3)
    if "return" not in title:
        ax.set_ylim(-0.05, 1.05)
    if series:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, empty, transform=ax.transAxes, ha="center", va="center", color="0.4")
        ax.set_yticks([])


def draw_learning_curve(scalars: Scalars, title: str = "", scenario: str = "", held_out: int = 0) -> Figure:
    """The figure of :data:`CURVE_PANELS` from ``scalars`` (:func:`read_scalars`), all panels on one x range.

    Args:
        scalars: tag -> (steps, values).
        title: figure title.
        scenario: name of the training scenario, in the evaluation legend.
        held_out: number of held-out random layouts, in the evaluation legend.
    """
    fig = Figure(figsize=(5 * len(CURVE_PANELS), 3.6))
    axes = fig.subplots(1, len(CURVE_PANELS))
    last = max((max(steps) for steps, _ in scalars.values() if steps), default=0)
    names = {"scenario": scenario or "training scenario", "held_out": held_out}
    for ax, (panel, empty, tags) in zip(axes, CURVE_PANELS, strict=True):
        series = [(label.format(**names), *scalars[tag]) for tag, label in tags if scalars.get(tag, ([], []))[0]]
        _draw_panel(ax, panel, empty, series)
        if last:
            ax.set_xlim(0, 1.03 * last)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def plot_learning_curve(
    tb_dir: str | Path, path: str | Path, title: str = "", scenario: str = "", held_out: int = 0
) -> Path:
    """Draw the TensorBoard scalars of a run (:data:`CURVE_PANELS`) against robot-steps as a PNG.

    Raises:
        ValueError: no event file under ``tb_dir``.
    """
    fig = draw_learning_curve(read_scalars(tb_dir), title=title, scenario=scenario, held_out=held_out)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
