"""swarm-comparison: the report from synthetic lines by hand, the committed cells, the team layouts held out."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from swarm_env.scenario import expand_scenarios
from train import adapter, curriculum
from train.comparison_cli import main
from train.comparison_sizes import CONDITIONS, TEAMS, Row, Source, cell_lines, missing, rows
from train.comparison_tables import condition_table, iqm_table, reference, summary, training_cost

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "comparison"
SEED = re.compile(r"seed=(\d+)")


def write_lines(path: Path, row: Row, condition: str, successes: int, collided: int = 0) -> None:
    """The row's episodes on ``condition``: the first ``successes`` park, the next ``collided`` collide."""
    with path.open("a") as out:
        for i, task in enumerate(row.tasks(condition)):
            line = {"schema": "swarm-eval-episode/1", **vars(task), "key": task.key, "success": i < successes}
            line |= {"collisions": int(successes <= i < successes + collided), "step_solve_ms": [1.0, 2.0, 3.0]}
            out.write(json.dumps(line) + "\n")


def synthetic(tmp_path: Path, counts: dict[str, tuple[int, int]], condition: str, kind: str = "mpc") -> list[Row]:
    """Rows ``name`` with ``counts[name] = (successes, collided)`` lines on ``condition`` in ``tmp_path``."""
    out = []
    for name, (k, c) in counts.items():
        row = Row(
            name,
            name,
            "mpc" if name == "distributed" else kind,
            stored={condition: Source(str(tmp_path / f"{name}.jsonl"))},
        )
        write_lines(tmp_path / f"{name}.jsonl", row, condition, k, c)
        out.append(row)
    return out


def only(chosen: list[Row], condition: str, folder: Path) -> dict:
    """The cells of ``chosen``: their lines on ``condition``, no lines (cut) elsewhere."""
    return {(r.label, c): cell_lines(r, c, folder) if c == condition else None for r in chosen for c in CONDITIONS}


def test_a_team_table_from_synthetic_lines_gives_the_hand_computed_rates_and_verdicts(tmp_path):
    chosen = synthetic(tmp_path, {"distributed": (20, 0), "cbf": (15, 0), "greedy": (18, 2)}, "team12", "cbf")
    found = {
        (row.label, c): cell_lines(row, c, tmp_path) if c == "team12" else None for row in chosen for c in CONDITIONS
    }
    assert reference(chosen, "team12", found).label == "distributed"
    text = condition_table(chosen, "team12", found)
    # Wilson 15/20: centre (0.75 + 1.96^2/40) / (1 + 1.96^2/20) = 0.7097, half-width 0.1784: [53, 89];
    # against 20/20 the pooled two-proportion z = 0.25 / sqrt(0.875 * 0.125 * 0.1) = 2.39, p = 0.017: differs.
    assert (
        "| cbf | 75 % [53, 89] (n = 20) | lower, differs | 0 % [0, 16] (n = 20) | no difference | 2.00 / 3.00 |" in text
    )
    # 18/20 against 20/20: z = 0.1 / sqrt(0.95 * 0.05 * 0.1) = 1.45, p = 0.15, and the intervals overlap.
    assert "| greedy | 90 % [70, 97] (n = 20) | no difference | 10 % [3, 30] (n = 20) | no difference |" in text
    assert "| distributed | 100 % [84, 100] (n = 20) | — |" in text


def test_at_three_robots_the_reference_is_the_best_complete_mpc_row(tmp_path):
    chosen = synthetic(tmp_path, {"nominal": (90, 0), "robust": (95, 3), "stochastic": (95, 1)}, "heldout")
    partial = Row("tube", "tube", "mpc", stored={"heldout": Source(str(tmp_path / "tube.jsonl"))})
    write_lines(tmp_path / "tube.jsonl", partial, "heldout", 100)
    lines = (tmp_path / "tube.jsonl").read_text().splitlines()
    (tmp_path / "tube.jsonl").write_text("\n".join(lines[:50]) + "\n")
    found = {(row.label, "heldout"): cell_lines(row, "heldout", tmp_path) for row in [*chosen, partial]}
    # Most successes, then fewest collisions; a cell missing episodes is never the reference.
    assert reference([*chosen, partial], "heldout", found).label == "stochastic"
    assert summary(found["tube", "heldout"]) == {"n": 50, "success": 50, "collided": 0, "ms": (2.0, 3.0)}


def test_the_iqm_of_three_runs_is_their_mean_with_an_interval_inside_their_range(tmp_path):
    counts = {"a": (12, 0), "b": (11, 0), "c": (7, 0)}
    chosen = [Row(**{**vars(row), "group": "G"}) for row in synthetic(tmp_path, counts, "team12", "learned")]
    found = {
        (row.label, c): cell_lines(row, c, tmp_path) if c == "team12" else None for row in chosen for c in CONDITIONS
    }
    text = iqm_table(chosen, found)
    line = next(row for row in text.splitlines() if row.startswith("| G (3 seeds)"))
    iqm, lo, hi = (float(x) for x in re.search(r"\| ([\d.]+) \[([\d.]+), ([\d.]+)\] \|", line).groups())
    assert iqm == pytest.approx((0.60 + 0.55 + 0.35) / 3, abs=5e-4) and 0.35 <= lo <= iqm <= hi <= 0.60
    assert "12/20, 11/20, 7/20" in line and "0 (none in any run)" in line


def test_the_team_layouts_are_never_drawn_in_training():
    seeds = {int(SEED.search(name).group(1)) for c in TEAMS for name in expand_scenarios(CONDITIONS[c].scenario)}
    assert len(seeds) == 20 and min(seeds) >= 2 * adapter.HELD_OUT_SEED_BASE
    # Both training generators draw seeds below the held-out base: check their draws, not only the constants.
    rng = np.random.default_rng(1)
    source = adapter.RandomScenarios(n_robots=12)
    plan = curriculum.Curriculum(robots=(3, 6, 12, 24), max_obstacles=4)
    drawn = [source.draw(rng).name for _ in range(200)] + [plan.layout(rng).name for _ in range(200)]
    drawn_seeds = {int(SEED.search(name).group(1)) for name in drawn if name != "thesis"}
    assert drawn_seeds and max(drawn_seeds) < adapter.HELD_OUT_SEED_BASE == curriculum.HELD_OUT_SEED_BASE
    held_out = {int(SEED.search(name).group(1)) for name in expand_scenarios(CONDITIONS["heldout"].scenario)}
    assert min(held_out) >= adapter.HELD_OUT_SEED_BASE and not held_out & seeds


def test_every_committed_cell_is_complete_and_the_command_runs_nothing_more(monkeypatch):
    monkeypatch.chdir(ROOT)
    every = rows()
    assert not missing(every, list(CONDITIONS), OUT)
    for row in every:
        for condition in CONDITIONS:
            lines = cell_lines(row, condition, OUT)
            assert lines is None or len(lines) == len(row.tasks(condition)), (row.label, condition)


def test_a_fine_tuned_run_adds_the_cost_of_the_run_it_started_from(monkeypatch):
    monkeypatch.chdir(ROOT)
    ft = next(row for row in rows() if row.label == "DAgger + MaskablePPO seed1")
    own = json.loads((ROOT / ft.run / "settings.json").read_text())
    init = json.loads((ROOT / "results/dagger/seed1/settings.json").read_text())
    wall, steps = training_cost(ft)
    assert steps == f"{own['timesteps_done']:,} + {init['timesteps_done']:,}"
    assert wall == f"{own['wall_time_s']:.0f} + {init['wall_time_s']:.0f}"


@pytest.mark.slow
def test_the_committed_report_is_rebuilt_from_its_lines(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    for path in OUT.glob("*.jsonl.gz"):
        shutil.copy(path, tmp_path)
    assert main(["--out", str(tmp_path), "--report-only", "--quiet"]) == 0
    assert (tmp_path / "COMPARISON.md").read_text() == (OUT / "COMPARISON.md").read_text()


def test_an_unknown_row_is_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--rows", "cbf,moon", "--report-only"])
    assert stop.value.code == 2 and "--rows: unknown ['moon']" in capsys.readouterr().err
