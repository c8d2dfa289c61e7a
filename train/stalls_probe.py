"""Does the observation tell the expert's arc at a stall from its spin? ``python -m train.stalls_probe``.

At a stall the expert arcs at a few of the headings a spinning robot passes and spins at the
others (:mod:`train.stalls`). Two sets of stalled team states are harvested from disjoint draws of
generated training layouts (:func:`train.stall_dagger.harvest`); from each, the warm-start policy
keeps driving (as in a late DAgger round) while the expert labels the stalled robots' states
(:func:`stalled_labels`). Then, on the second set's labels where the mask allows the arc:

- the **policy** itself: how often its argmax arcs where the expert does (recall) and how often
  the expert arcs where it does (precision);
- a **fresh network** of the same shape fitted to the first set only, the expert's arcs weighted
  up to balance the two motions, on the second set;
- **nearest neighbour**: the label of the first set's closest observation (Euclidean), on the
  second set: if the expert's arcs and spins lie in the same regions of observation space, no
  fit separates them.

Writes ``OUT`` (JSON): the counts and rates of each.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from train.dagger import Labels
from train.stall_dagger import harvest
from train.stalls import ARC


def stalled_labels(stalls: Sequence[Any], learner: Any, expert: str, steps: int) -> Labels:
    """The expert's labels of the robots unparked at each stall, the learner driving the team for ``steps``.

    Only the stalled robots' rows are kept (the parked ones spin, the others are not stalled):
    these are the states the stall tables of :mod:`train.stalls` are about.
    """
    from swarm_env.batched import BatchedParking
    from swarm_env.evaluation.registry import make_controller

    parts = []
    for scenario in stalls:
        sim = BatchedParking(scenario, 1, autoreset=False, action_mask=True, max_steps=steps)
        obs, infos = sim.reset(seed=0)
        controller = make_controller(expert, sim.scenario)
        controller.reset()
        controller.seed(0)
        stalled = ~np.asarray(infos["parked"][0], dtype=bool)
        for _ in range(steps):
            masks = infos["action_mask"][0].astype(bool)
            plan = controller.act(sim.poses[0])
            labels = np.array([plan[a] for a in controller.agents], dtype=np.int64)
            parts.append(Labels(obs[0][stalled], masks[stalled], labels[stalled]))
            obs, _, terminated, truncated, infos = sim.step(learner.act(obs[0], masks)[None])
            if terminated[0] or truncated[0]:
                break
    return Labels.concatenate(parts)


def allowed_arc_rows(labels: Labels) -> Labels:
    """The rows where the mask allows the arc: the only states where the motion is a choice."""
    keep = labels.masks[:, ARC]
    return Labels(labels.observations[keep], labels.masks[keep], labels.motions[keep])


def scores(predicted: np.ndarray, expert: np.ndarray) -> dict[str, Any]:
    """Recall and precision of ``predicted`` arcs against the ``expert``'s, with the counts."""
    hit = int(((predicted == ARC) & (expert == ARC)).sum())
    arcs, called = int((expert == ARC).sum()), int((predicted == ARC).sum())
    return {
        "states": len(expert),
        "expert_arcs": arcs,
        "predicted_arcs": called,
        "both": hit,
        "recall": round(hit / arcs, 4) if arcs else None,
        "precision": round(hit / called, 4) if called else None,
    }


def nearest_labels(train: Labels, test: Labels, chunk: int = 512) -> np.ndarray:
    """Each test row's label: that of the closest training observation (Euclidean)."""
    a = train.observations.astype(np.float64)
    out = np.empty(len(test.motions), dtype=np.int64)
    for start in range(0, len(out), chunk):
        b = test.observations[start : start + chunk].astype(np.float64)
        d = (b**2).sum(1)[:, None] - 2 * b @ a.T + (a**2).sum(1)[None]
        out[start : start + chunk] = train.motions[np.argmin(d, axis=1)]
    return out


def fresh_fit(train: Labels, epochs: int, seed: int) -> Any:
    """A 64-64 tanh network fitted by Adam to ``train`` (two motions), the arc's rows weighted to balance."""
    import torch

    torch.manual_seed(seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(train.observations.shape[1], 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
        torch.nn.Linear(64, 2),
    )  # fmt: skip
    obs, motions = torch.as_tensor(train.observations), torch.as_tensor(train.motions)
    share = float((train.motions == ARC).mean())
    weight = torch.tensor([1.0, (1 - share) / max(share, 1e-9)], dtype=torch.float32)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        for batch in np.array_split(rng.permutation(len(motions)), max(len(motions) // 256, 1)):
            loss = torch.nn.functional.cross_entropy(net(obs[batch]), motions[batch], weight=weight)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    return net


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The probe; writes and returns its record."""
    import torch
    from sb3_contrib import MaskablePPO

    from train.dagger import PolicyLearner
    from train.policy import load_model

    parser = argparse.ArgumentParser(prog="python -m train.stalls_probe", description=__doc__.split("\n")[0])
    parser.add_argument("--init", required=True, help="the MaskablePPO model.zip whose stalls are probed")
    parser.add_argument("--expert", default="distributed")
    parser.add_argument("--layouts", type=int, default=12, help="harvested layouts per set")
    parser.add_argument("--steps", type=int, default=300, help="steps the learner drives from each stall")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.init, MaskablePPO)
    learner = PolicyLearner(model, 1e-3, 256, 1, args.seed)  # acts only; never fitted here
    begin = time.perf_counter()
    sets, record = [], {"settings": vars(args)}
    for k, name in enumerate(("fit", "test")):
        rng = np.random.default_rng([args.seed, k])  # disjoint draws of training layouts
        stalls, layouts = harvest(model, 24, 4, args.layouts, 1000, rng)
        sets.append(allowed_arc_rows(stalled_labels(stalls, learner, args.expert, args.steps)))
        record[name] = {"stalls": len(stalls), "layouts": [h["scenario"] for h in layouts]}
    fit, test = sets
    record["policy"] = scores(learner.act(test.observations, test.masks), test.motions)
    net = fresh_fit(fit, args.epochs, args.seed)
    with torch.no_grad():
        record["fresh_on_fit"] = scores(net(torch.as_tensor(fit.observations)).argmax(1).numpy(), fit.motions)
        record["fresh"] = scores(net(torch.as_tensor(test.observations)).argmax(1).numpy(), test.motions)
    record["nearest"] = scores(nearest_labels(fit, test), test.motions)
    record["wall_s"] = round(time.perf_counter() - begin, 1)
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({k: v for k, v in record.items() if k not in ("fit", "test", "settings")}), flush=True)
    return record


if __name__ == "__main__":
    main()
