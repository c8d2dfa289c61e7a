"""``swarm-comparison``: every learned policy beside the MPCs, ``cbf`` and ``distributed``, at N = 3, 12 and 24.

One report, ``results/comparison/COMPARISON.md``, over five conditions (:data:`CONDITIONS`): at
N = 3 the RL comparison's three (:data:`train.comparison.CONDITIONS`: the thesis layout, the
thesis under multiplicative bounded 0.4, the 100 held-out layouts), and 20 generated layouts of
12 and of 24 robots (``random:N=<N>,obstacles=<N/6>,seed=2000000000..2000000019``, the layouts
of ``results/teams``, capped at 1,500 steps). Every row (:func:`rows`) takes its lines of a cell
from where they lie: the episodes the repository already holds (``results/rl``, the multi-seed
folders, ``results/mappo``, ``results/teams``) are read, never rerun; the others are run by this
command, one ``swarm-eval`` line per episode appended to ``results/comparison/<condition>.<tag>.jsonl.gz``.
A rerun skips the episodes those files hold, so with every line there it runs nothing. A cell a
row does not run says why (:attr:`Row.cut`). The report (:mod:`train.comparison_tables`) is
computed from the lines alone::

    swarm-comparison                          # resumes the missing episodes, then writes COMPARISON.md
    swarm-comparison --report-only            # COMPARISON.md from the lines alone
    swarm-comparison --rows cbf,nominal --conditions team12 --workers 1
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_env.evaluation.sweep import EpisodeTask, grid, read_lines, run_sweep
from swarm_env.scenario import expand_scenarios
from train import comparison

#: Where the new lines and the report go (relative to the repository root, where the command runs).
DEFAULT_OUT = Path("results/comparison")
#: The step cap of the team conditions: the scenario's own, as ``results/teams`` ran them.
TEAM_MAX_STEPS = 1500
#: First generator seed of the team layouts: no curriculum draws it (they draw below 10^9).
TEAM_SEED_BASE = 2_000_000_000
TEAM_LAYOUTS = 20


@dataclass(frozen=True)
class Condition:
    """Where the rows are compared: a team size, a scenario group, its seeds, disturbance, step cap."""

    text: str
    short: str
    n_robots: int
    scenario: str
    seeds: tuple[int, ...]
    overrides: dict[str, Any] = field(default_factory=dict)
    max_steps: int | None = None


def _team(n: int) -> Condition:
    name = f"random:N={n},obstacles={n // 6},seed={TEAM_SEED_BASE}..{TEAM_SEED_BASE + TEAM_LAYOUTS - 1}"
    text = f"{TEAM_LAYOUTS} layouts of {n} robots, {n // 6} obstacles"
    return Condition(text, f"N = {n}, {TEAM_LAYOUTS} layouts", n, name, (0,), {}, TEAM_MAX_STEPS)


_SHORT = {"thesis": "N = 3, thesis", "thesis_mult": "N = 3, thesis, mult. 0.4", "heldout": "N = 3, 100 held-out"}
CONDITIONS = {
    **{
        key: Condition(c.text, _SHORT[key], 3, c.scenario, c.seeds, dict(c.overrides))
        for key, c in comparison.CONDITIONS.items()
    },
    "team12": _team(12),
    "team24": _team(24),
}


@dataclass(frozen=True)
class Source:
    """Where the lines of one cell lie.

    Attributes:
        path: a ``.jsonl.gz`` file (relative to the repository root).
        by_name: match a line to a task by the controller's name, not its model path (the folders
            of ``swarm-rl-comparison`` and ``train.multirun`` hold one policy per name, and their
            lines name the path a model was read from then); ``False``: by the full key.
    """

    path: str
    by_name: bool = False


@dataclass(frozen=True)
class Row:
    """One row of the report: a controller (behind a wrapper) and, per condition, where its lines lie.

    Attributes:
        label: the row's name in the report.
        controller: as ``swarm-eval`` takes it (``maskable-ppo:PATH``).
        kind: ``"mpc"`` (the switching MPCs and ``distributed``), ``"cbf"`` or ``"learned"``.
        wrapper: ``"shield"`` or ``None``.
        group: the multi-seed group the row is one run of (``None``: a single run).
        run: the training folder whose ``settings.json`` gives the cost (``None``: nothing trained).
        stored: condition -> the committed lines elsewhere in ``results/``.
        tag: the new lines of this row go to ``OUT/<condition>.<tag>.jsonl.gz``.
        cut: condition -> why the cell is not run.
    """

    label: str
    controller: str
    kind: str
    wrapper: str | None = None
    group: str | None = None
    run: str | None = None
    stored: dict[str, Source] = field(default_factory=dict)
    tag: str = ""
    cut: dict[str, str] = field(default_factory=dict)

    def tasks(self, condition: str) -> list[EpisodeTask]:
        """The row's episodes on ``condition``, keyed as ``swarm-eval`` keys them."""
        c = CONDITIONS[condition]
        groups = [(c.scenario, expand_scenarios(c.scenario))]
        return grid((self.controller,), groups, c.seeds, lambda _: {}, c.overrides, c.max_steps, self.wrapper)

    def source(self, condition: str, out: Path) -> Source | None:
        """Where the cell's lines lie: the stored file, this command's file, or ``None`` (cut).

        Raises:
            ValueError: a cell to run on a row without a ``tag``.
        """
        if condition in self.stored:
            return self.stored[condition]
        if condition in self.cut:
            return None
        if not self.tag:
            raise ValueError(f"tag: row {self.label!r} runs {condition} but names no file for it (empty tag)")
        return Source(str(out / f"{condition}.{self.tag}.jsonl.gz"))


N3 = tuple(comparison.CONDITIONS)
TEAMS = ("team12", "team24")
_RL = "results/rl/comparison"
#: The per-step cost, measured on one capped episode, of the MPC not run on the teams (the reason in the report).
_FIRST = "per team step over the first 100 steps of the first layout"
MEASURED = {
    ("tube", "team12"): f"64.5 ms (p95 114) {_FIRST}, about 1-2 min an episode of 800-1,500 steps",
    ("tube", "team24"): f"219 ms (p95 290) {_FIRST}, about 3-6 min an episode of 800-1,500 steps",
}


def _stored(files: dict[str, str], by_name: bool) -> dict[str, Source]:
    return {condition: Source(path, by_name) for condition, path in files.items()}


def _rl(suffix: str) -> dict[str, Source]:
    """The N = 3 cells of ``results/rl/comparison/<condition><suffix>.jsonl.gz``."""
    return _stored({c: f"{_RL}/{c}{suffix}.jsonl.gz" for c in N3}, by_name=True)


def _runs(folder: str) -> dict[str, Source]:
    """The N = 3 cells of a ``train.multirun`` run folder."""
    return _stored({c: f"{folder}/comparison/{c}.jsonl.gz" for c in N3}, by_name=True)


def _teams(stem: str) -> dict[str, Source]:
    """The team cells of ``results/teams/<stem>_N<N>.jsonl.gz`` (several models a file: by key)."""
    return _stored({f"team{n}": f"results/teams/{stem}_N{n}.jsonl.gz" for n in (12, 24)}, by_name=False)


def rows(measured: dict[tuple[str, str], str] | None = None) -> list[Row]:
    """Every row, in the report's order: the MPCs, ``cbf``, then the learned policies by family.

    Args:
        measured: (controller, condition) -> the measured cost that cuts the cell (default :data:`MEASURED`).
    """
    costs = MEASURED if measured is None else measured
    mpc_cut = {
        name: {c: f"not run: {costs[name, c]}" for c in TEAMS if (name, c) in costs}
        for name in ("robust", "stochastic", "tube")
    }
    out = [
        Row("nominal", "nominal", "mpc", stored=_rl(""), tag="mpc"),
        Row("robust", "robust", "mpc", stored=_rl(""), tag="mpc", cut=mpc_cut["robust"]),
        Row("stochastic", "stochastic", "mpc", stored=_rl(""), tag="mpc", cut=mpc_cut["stochastic"]),
        Row("tube", "tube", "mpc", tag="tube", cut={**mpc_cut["tube"], "thesis_mult": comparison.NOT_APPLICABLE[
            "thesis_mult", "tube"]}),
        Row("distributed", "distributed", "mpc", stored=_teams("distributed"), tag="mpc"),
        Row("cbf", "cbf", "cbf", tag="mpc"),
        Row("PPO (one seed)", "ppo:results/rl/model.zip", "learned", run="results/rl", stored=_rl(".rl"),
            cut={c: "not run: unmasked, collides in 43 % of the N = 3 held-out layouts" for c in TEAMS}),
        Row("PPO + shield (one seed)", "ppo:results/rl/model.zip", "learned", "shield", run="results/rl",
            stored=_rl(".rl"), tag="ppo_shield"),
        Row("MaskablePPO + shield (seed1)", "maskable-ppo:results/rl/maskable/model.zip", "learned", "shield",
            run="results/rl/maskable", stored=_rl(".mppo"),
            cut={c: "not run: the masks leave the shield idle (0.00 % overrides at N = 3)" for c in TEAMS}),
    ]  # fmt: skip
    for seed in range(3):
        folder = f"results/maskable_seeds/seed{seed}"
        out.append(Row(f"MaskablePPO seed{seed}", f"maskable-ppo:{folder}/model.zip", "learned",
                       group="MaskablePPO", run=folder, stored=_runs(folder), tag="maskable_seeds"))  # fmt: skip
    for seed in range(3):
        folder = f"results/dagger/seed{seed}"
        stored = {**_runs(folder), **_teams("dagger")}
        out.append(Row(f"DAgger seed{seed}", f"maskable-ppo:{folder}/model.zip", "learned",
                       group="DAgger", run=folder, stored=stored))  # fmt: skip
    for seed in range(3):
        folder = f"results/dagger_ft/seed{seed}"
        out.append(Row(f"DAgger + MaskablePPO seed{seed}", f"maskable-ppo:{folder}/model.zip", "learned",
                       group="DAgger + MaskablePPO", run=folder, stored=_runs(folder), tag="dagger_ft"))  # fmt: skip
    for seed in range(3):
        folder = f"results/dagger_ft_long/seed{seed}"
        teams = _stored({f"team{n}": f"results/dagger_ft_long/teams/seed{seed}_N{n}.jsonl.gz" for n in (12, 24)}, False)
        out.append(Row(f"DAgger + MaskablePPO 1.8 M seed{seed}", f"maskable-ppo:{folder}/model.zip", "learned",
                       group="DAgger + MaskablePPO 1.8 M", run=folder, stored={**_runs(folder), **teams}))  # fmt: skip
    curriculum = "results/teams/curriculum/seed0"
    out += [
        Row("DAgger team-size curriculum (one seed)", f"maskable-ppo:{curriculum}/model.zip", "learned",
            run=curriculum, stored=_teams("curriculum"), tag="curriculum"),
        Row("MAPPO BenchMARL (one seed)", "benchmarl:results/mappo/policy.pt", "learned", run="results/mappo",
            stored=_stored({"thesis": "results/mappo/episodes.jsonl.gz",
                            "thesis_mult": "results/mappo/episodes_mult.jsonl.gz",
                            "heldout": "results/mappo/episodes_heldout.jsonl.gz"}, by_name=True), tag="mappo"),
    ]  # fmt: skip
    for seed in range(3):
        folder = f"results/mappo_masked/seed{seed}"
        out.append(Row(f"MAPPO BenchMARL, masks, seed{seed}", f"benchmarl:{folder}/policy.pt", "learned",
                       group="MAPPO BenchMARL, masks", run=folder, stored=_runs(folder),
                       cut={c: "not run: trained on the thesis layout alone (40-54 % of the N = 3 held-out layouts)"
                            for c in TEAMS}))  # fmt: skip
    return out


def _key(line_or_task: dict[str, Any], by_name: bool) -> str:
    return comparison.identity(line_or_task) if by_name else line_or_task["key"]


@functools.lru_cache(maxsize=64)
def _file_lines(path: str, mtime_ns: int) -> tuple[dict[str, Any], ...]:
    """A results file's lines, read once per version (several rows read the same file)."""
    return tuple(read_lines(Path(path)))


def cell_lines(row: Row, condition: str, out: Path) -> list[dict[str, Any]] | None:
    """The lines of the row's episodes on ``condition``, in task order (``None``: cut; missing ones left out).

    Of lines of the same episode the last counts (as ``--resume`` reads them).
    """
    source = row.source(condition, out)
    if source is None:
        return None
    path = Path(source.path)
    lines = _file_lines(str(path), path.stat().st_mtime_ns) if path.exists() else ()
    found = {_key(line, source.by_name): line for line in lines}
    keys = [_key({**vars(task), "key": task.key}, source.by_name) for task in row.tasks(condition)]
    return [found[key] for key in keys if key in found]


def missing(chosen: list[Row], conditions: list[str], out: Path) -> list[tuple[Path, list[EpisodeTask]]]:
    """The episodes of this command's cells that ``out`` lacks: ``(file, tasks)`` per cell, in row order."""
    todo = []
    for row in chosen:
        for condition in conditions:
            source = row.source(condition, out)
            if source is None or condition in row.stored:
                continue
            path = Path(source.path)
            have = {line["key"] for line in read_lines(path)} if path.exists() else set()
            tasks = [task for task in row.tasks(condition) if task.key not in have]
            if tasks:
                todo.append((path, tasks))
    return todo


def run_missing(
    chosen: list[Row], conditions: list[str], out: Path, workers: int | None, show_progress: bool | None
) -> int:
    """Run, cell by cell, the episodes of this command's cells that ``out`` lacks; returns how many ran."""
    ran = 0
    for path, tasks in missing(chosen, conditions, out):
        path.parent.mkdir(parents=True, exist_ok=True)
        run_sweep(tasks, workers=workers, results=path, resume=True, show_progress=show_progress)
        ran += len(tasks)
    return ran
