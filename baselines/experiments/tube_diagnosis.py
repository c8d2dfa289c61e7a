"""``python -m baselines.experiments.tube_diagnosis``: where the tube fails, is there a path at all?

For every layout of the seed's tube experiment (``thesis`` and ``thesis_like:seed=0..19``,
no disturbance, seed 0, the scenario's 1500 steps) this decides with
:func:`baselines.experiments.reference_paths.reference_paths` whether the references can reach
their goals in the geometry inflated by ``R_M``, runs the tube once, and says per robot why it
ended where it did, measured on its references (:func:`robot_outcomes`): parked; its goal out
of the reference's reach; approaching, moving without progress, or stalled against a face over
the last :data:`STALL_WINDOW` steps. It writes ``results/tube/diagnosis.json`` and
``results/tube/diagnosis.md``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from baselines.experiments.reference_paths import ReferencePaths, reference_paths
from baselines.guide import GeodesicGuide
from baselines.tube import TubeMPC
from swarm_env.evaluation.runner import run_episode
from swarm_env.evaluation.stats import format_rate, wilson_interval
from swarm_env.geometry import face_normals
from swarm_env.scenario import Scenario, expand_scenarios, load_scenario

#: Steps over which a reference that moved less than ``D_p`` in total counts as stalled.
STALL_WINDOW = 200
#: Improvement of the least geodesic distance to the goal that counts as approaching (m):
#: 10 % of what ``D_p = 6.8`` mm a step covers in :data:`STALL_WINDOW` steps.
PROGRESS = 0.136


def robot_outcomes(
    scenario: Scenario,
    references: np.ndarray,
    final_distance: np.ndarray,
    progress: np.ndarray,
    paths: ReferencePaths,
    rate: float,
    faces: int = 8,
) -> list[str]:
    """Why each robot ended where it did: ``parked`` or the cause measured on its references.

    Args:
        scenario: the layout.
        references: ``(T, N, 2)`` the applied references of every step.
        final_distance: ``(N,)`` each robot's last distance to its goal.
        progress: ``(N,)`` how much each reference's best geodesic distance to its goal
            improved over the last :data:`STALL_WINDOW` steps (m): its least distance within the
            window below its least distance before.
        paths: the layout's :func:`reference_paths`.
        rate: ``D_p``, the reference's largest step (m).
        faces: the polytope faces of the QP's rows.

    Returns:
        Per robot one of ``parked``; ``goal inside an inflated obstacle`` (its target more than
        the goal tolerance from the goal); ``approaching when the steps ran out`` (its best
        geodesic distance improved by at least :data:`PROGRESS` over the window); ``moving without progress``
        (moved at least ``D_p`` but did not approach: yielding back and forth);
        ``stalled against robot j (parked / not parked)``, ``stalled against an obstacle`` or
        ``stalled`` (a path shorter than ``D_p`` over the window: pressed on a face of the QP's
        rows, or neither).
    """
    normals = face_normals(faces)
    last = references[-1]
    # Path length over the window: a reference yielding back and forth ends where it began.
    tail = references[max(len(references) - 1 - STALL_WINDOW, 0) :]
    moved = np.linalg.norm(np.diff(tail, axis=0), axis=-1).sum(axis=0)
    tolerance = scenario.goal_tolerance
    parked = np.asarray(final_distance) <= tolerance
    pair_rho = 2.0 * (scenario.robot.radius + paths.tube_radius)
    rho = scenario.obstacle_radii + scenario.robot.radius + paths.tube_radius
    out = []
    for i in range(scenario.n_robots):
        if parked[i]:
            out.append("parked")
        elif paths.target_offset[i] > tolerance:
            out.append("goal inside an inflated obstacle")
        elif progress[i] >= PROGRESS:
            out.append("approaching when the steps ran out")
        elif moved[i] >= rate:
            out.append("moving without progress")
        else:
            obstacle = np.max((last[i] - scenario.obstacle_centers) @ normals.T, axis=1) - rho if len(rho) else []
            gaps = np.max((last[i] - last) @ normals.T, axis=1) - pair_rho
            gaps[i] = np.inf
            j = int(np.argmin(gaps))
            if gaps[j] < 2 * rate:
                out.append(f"stalled against robot {j} ({'parked' if parked[j] else 'not parked'})")
            elif len(obstacle) and np.min(obstacle) < 2 * rate:
                out.append("stalled against an obstacle")
            else:
                out.append("stalled")
    return out


def diagnose(
    names: list[str], tube_settings: dict[str, Any] | None = None, spacing: float = 0.4
) -> list[dict[str, Any]]:
    """Decide the path question and run the tube once on each layout (no disturbance, seed 0).

    Returns:
        One row per layout: the :class:`ReferencePaths` fields, the episode's record (its
        per-step solve times left out) and :func:`robot_outcomes`.
    """
    rows = []
    for name in names:
        scenario = load_scenario(name).with_overrides(disturbance="none")
        controller = TubeMPC(scenario, **(tube_settings or {}))
        paths = reference_paths(scenario, controller.tube_radius, spacing=spacing)
        episode = run_episode(controller, scenario, seed=0)
        references = np.stack([o["references"] for o in episode.overlays])
        record = {k: v for k, v in episode.record.items() if k != "step_solve_ms"}
        guide = controller.guide or GeodesicGuide(scenario, inflation=scenario.robot.radius + controller.tube_radius)
        geodesic = guide.distance(np.swapaxes(references, 0, 1))  # (N, T)
        # A new best over the window is progress; a reference yielding back and forth has none.
        cut = max(geodesic.shape[1] - STALL_WINDOW, 1)
        progress = geodesic[:, :cut].min(axis=1) - geodesic[:, cut:].min(axis=1, initial=np.inf)
        outcomes = robot_outcomes(
            scenario,
            references,
            np.asarray(record["final_distance"]),
            progress,
            paths,
            controller.settings.reference_rate,
            controller.faces,
        )
        rows.append(
            {
                "scenario": name,
                **asdict(paths),
                "episode": record,
                "robots": outcomes,
                "remaining_geodesic": geodesic[:, -1].round(3).tolist(),
                "progress_last_window": progress.round(3).tolist(),
            }
        )
    return rows


def report(rows: list[dict[str, Any]]) -> str:
    """The Markdown report: the verdict and the outcome per layout, then the counts with intervals."""
    lines = [
        "# The tube's reference paths at R_M, layout by layout",
        "",
        "Rebuilt by `python -m baselines.experiments.tube_diagnosis` (see README.md). *path*: a witness,",
        "the references moving one at a time between rest spots in the inflated free space; *no path*: a",
        "necessary condition fails (the reason is given); *undecided*: neither. The episode: the tube,",
        "no disturbance, seed 0, the scenario's 1500 steps. Robots: why each one ended where it did,",
        f"measured on its references over the last {STALL_WINDOW} steps: approaching (a new least geodesic",
        f"distance to the goal, {PROGRESS} m or more below the least before), moving without progress (moved",
        "D_p or more in all, no such new least: yielding back and forth), stalled (moved less than D_p).",
        "A layout without a path may still park: a robot rests a few mm beside its reference, which",
        "stops at the obstacle's face near the goal.",
        "",
        "| layout | R_M paths | why not | success | parked step | robots |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        ep = row["episode"]
        lines.append(
            f"| `{row['scenario']}` | {row['verdict']} | {'; '.join(row['reasons']) or '—'} | "
            f"{'yes' if ep['success'] else 'no'} | {ep['parked_step'] if ep['parked_step'] is not None else '—'} | "
            f"{'; '.join(f'{i}: {o}' for i, o in enumerate(row['robots']))} |"
        )
    lines += ["", "| layouts | count | tube parks them | of which robots fail because |", "|---|---|---|---|"]
    for verdict in ("path", "no path", "undecided"):
        group = [r for r in rows if r["verdict"] == verdict]
        if not group:
            continue
        wins = sum(r["episode"]["success"] for r in group)
        causes: dict[str, int] = {}
        for r in group:
            for o in r["robots"]:
                if o != "parked" and not r["episode"]["success"]:
                    causes[o] = causes.get(o, 0) + 1
        cause_text = ", ".join(f"{c} ({k} robots)" for c, k in sorted(causes.items())) or "—"
        lines.append(f"| {verdict} | {len(group)} | {format_rate(wins, len(group))} | {cause_text} |")
    return "\n".join(lines) + "\n"


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts of the verdicts and the tube's success within each, with Wilson 95 % intervals."""
    out: dict[str, Any] = {"layouts": len(rows)}
    for verdict in ("path", "no path", "undecided"):
        group = [r for r in rows if r["verdict"] == verdict]
        wins = sum(bool(r["episode"]["success"]) for r in group)
        out[verdict] = {"layouts": len(group), "success": wins, "success_ci95": wilson_interval(wins, len(group))}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.experiments.tube_diagnosis",
        description="Whether the tube's references have a path at R_M, and whether the tube finds it.",
    )
    parser.add_argument("--layouts", default="thesis_like:seed=0..19", help="scenario group (default: %(default)s)")
    parser.add_argument("--thesis", action=argparse.BooleanOptionalAction, default=True, help="add `thesis`")
    parser.add_argument("--spacing", type=float, default=0.4, help="rest-spot grid spacing (m, default %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("results/tube"), help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    names = (["thesis"] if args.thesis else []) + expand_scenarios(args.layouts)
    rows = diagnose(names, spacing=args.spacing)
    args.out.mkdir(parents=True, exist_ok=True)
    document = {"schema": "tube-diagnosis/1", "summary": summary(rows), "layouts": rows}
    (args.out / "diagnosis.json").write_text(json.dumps(document, indent=1) + "\n")
    (args.out / "diagnosis.md").write_text(report(rows))
    print(report(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
