"""Time per team step of a learned shared policy at N = 24 and 96, against ``distributed`` on the same states.

The learned controller (``maskable-ppo:MODEL``, :class:`train.policy.MaskablePPOController`)
drives the layout ``random:N=<N>,obstacles=<N/6>,seed=2000000000`` (the first layout of
``results/teams``) for ``--steps`` steps from its start. At each state, in this order:

- the learned team step, ``plan(poses)``: every robot's observation, the action masks, one
  forward pass of the network on the ``(N, obs_dim)`` batch, the motions (numpy's copy of the
  actor where it proves them torch's, :mod:`train.numpy_actor`); and, timed apart on the same
  state right after it, its observation and its masks alone (the rest is the network and the
  motions, the team step's cold caches included: the parts run on caches the step warmed);
- ``distributed``'s team step, ``plan(poses)``, on the same poses (its warm start is its own
  plan of the state before, as in an episode);
- the env step with the learned motions (``parallel_env(...).step``), not part of either.

Each call is timed in wall time (``time.perf_counter``) and in the process's CPU time
(``time.process_time``: the controller's own work, whatever else the machine runs); the table
gives the median and p95 of both, and distributed's over the learned (the ratio of medians and
of p95s, wall). torch runs on one thread. The machine's load average is printed before and after.
Targets (this machine): the learned team step <= 1 ms at N = 24, <= 5 ms at N = 96. Run from the
repository root::

    python -m benchmarks.policy_team_step [--sizes 24 96] [--steps 200] [--json results/teams/policy_team_step.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarm_env import parking_v0
from swarm_env.evaluation.registry import make_controller
from swarm_env.scenario import load_scenario

MODEL = "results/dagger/seed0/model.zip"
LAYOUT_SEED = 2_000_000_000
TARGETS_MS = {24: 1.0, 96: 5.0}
PARTS = ("learned", "observation", "masks", "distributed", "env")


def layout(n: int) -> str:
    """The benchmark's layout of a team of ``n``: one obstacle per six robots, the default arena."""
    return f"random:N={n},obstacles={n // 6},seed={LAYOUT_SEED}"


def timed(call: Callable[[], Any], wall: list[float], cpu: list[float]) -> Any:
    """``call()``, its wall and CPU milliseconds appended to ``wall`` and ``cpu``."""
    start_wall, start_cpu = time.perf_counter(), time.process_time()
    out = call()
    cpu.append(1e3 * (time.process_time() - start_cpu))
    wall.append(1e3 * (time.perf_counter() - start_wall))
    return out


def measure(n: int, steps: int, model: str) -> dict[str, dict[str, list[float]]]:
    """Wall and CPU milliseconds of every part (:data:`PARTS`) at each of ``steps`` states of a team of ``n``."""
    scenario = load_scenario(layout(n))
    learned = make_controller(f"maskable-ppo:{model}", scenario)
    peer = make_controller("distributed", scenario)
    env = parking_v0.parallel_env(scenario, collision="continue", max_steps=steps)
    env.reset(seed=0)
    learned.plan(env.poses)  # first calls build caches (buffers, compiled kernels): not a team step's cost
    times: dict[str, dict[str, list[float]]] = {part: {"wall": [], "cpu": []} for part in PARTS}
    while env.agents:
        poses = env.poses.copy()
        plan = timed(partial(learned.plan, poses), **times["learned"])
        timed(partial(learned.observations, poses), **times["observation"])
        timed(partial(learned.action_masks, poses), **times["masks"])
        timed(partial(peer.plan, poses), **times["distributed"])
        actions = {agent: int(plan.motions[i, 0]) for i, agent in enumerate(learned.agents)}
        timed(partial(env.step, actions), **times["env"])
    return times


def summary(times: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """Median and p95 (ms) of each part's wall and CPU time, the step count, and distributed / learned."""
    out: dict[str, Any] = {"steps": len(times["learned"]["wall"])}
    for part, clocks in times.items():
        for clock, values in clocks.items():
            out[f"{part}_{clock}_median"] = float(np.median(values))
            out[f"{part}_{clock}_p95"] = float(np.percentile(values, 95))
    for stat in ("median", "p95"):
        out[f"ratio_{stat}"] = out[f"distributed_wall_{stat}"] / out[f"learned_wall_{stat}"]
    return out


def table(results: dict[int, dict[str, Any]]) -> str:
    """The Markdown table: per size and part, median and p95 (wall, then CPU), the ratio and the target."""
    rows = [
        "| N | steps | part | median wall (ms) | p95 wall (ms) | median CPU (ms) | p95 CPU (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, s in results.items():
        for part in PARTS:
            rows.append(
                f"| {n} | {s['steps']} | {part} | {s[f'{part}_wall_median']:.3f} | {s[f'{part}_wall_p95']:.3f} "
                f"| {s[f'{part}_cpu_median']:.3f} | {s[f'{part}_cpu_p95']:.3f} |"
            )
    lines = [
        f"N = {n}: distributed / learned {s['ratio_median']:.1f}x (medians), {s['ratio_p95']:.1f}x (p95s); "
        f"learned median {s['learned_wall_median']:.2f} ms, p95 {s['learned_wall_p95']:.2f} ms wall "
        f"({s['learned_cpu_p95']:.2f} ms CPU), of which the network and the motions about "
        f"{s['learned_wall_median'] - s['observation_wall_median'] - s['masks_wall_median']:.2f} ms (median, "
        "learned less observation and masks)"
        + (f" against the target <= {TARGETS_MS[n]:g} ms" if n in TARGETS_MS else "")
        for n, s in results.items()
    ]
    return "\n".join(rows) + "\n\n" + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Measure each size, print the table, and write the JSON (``--json``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.policy_team_step", description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[24, 96], help="team sizes (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=200, help="states per size (default: %(default)s)")
    parser.add_argument("--model", default=MODEL, help="the MaskablePPO model.zip (default: %(default)s)")
    parser.add_argument("--json", type=Path, help="write the medians, p95s and the load here")
    args = parser.parse_args(argv)
    for name, value in (("steps", args.steps), *(("sizes", n) for n in args.sizes)):
        if value < 1:
            parser.error(f"--{name}: must be >= 1, got {value}")
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    results = {n: summary(measure(n, args.steps, args.model)) for n in args.sizes}
    load_after = os.getloadavg()
    header = (
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, torch "
        f"{torch.__version__} on 1 thread; load average (1, 5, 15 min) before "
        f"{', '.join(f'{x:.2f}' for x in load_before)}, after {', '.join(f'{x:.2f}' for x in load_after)}"
    )
    text = f"{header}\n\n{table(results)}"
    print(text)
    if args.json:
        record = {"machine": header, "model": args.model, "layouts": {n: layout(n) for n in args.sizes}}
        args.json.write_text(json.dumps(record | {"sizes": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
