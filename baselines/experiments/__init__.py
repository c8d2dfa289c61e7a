"""The experiments on the controllers, each a command that rewrites its own ``results/<experiment>/``.

- :mod:`~baselines.experiments.thesis` (``swarm-thesis``): the seed's four experiments, figs. 3-6,
  and the rows beyond the seed (as data in :mod:`~baselines.experiments.seed_experiments`), into
  ``results/thesis/``.
- :mod:`~baselines.experiments.ablation` (``swarm-ablation``): the robust MPC's cost and
  tightening, each alone, into ``results/ablation/``.
- :mod:`~baselines.experiments.calibrate` (``swarm-calibrate``): the stochastic MPC's chance
  constraints measured by Monte Carlo (table and figure in
  :mod:`~baselines.experiments.calibrate_report`), into ``results/calibration/``.
- :mod:`~baselines.experiments.thumbnails` (``swarm-thumbnails``): a figure of every built-in
  scenario, into ``results/scenarios/``.

Each is also ``python -m baselines.experiments.<name>``; the learned policies' experiments are in
:mod:`train.comparison` and :mod:`train.benchmarl_run`, the scaling study in ``benchmarks/``.
"""
