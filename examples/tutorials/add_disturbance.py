"""Tutorial: add a disturbance model, a kind that scenarios, the env and ``swarm-eval`` know by name.

A disturbance kind is one subclass of :class:`swarm_env.disturbances.DisturbanceModel` with
two methods: ``displace`` (how a step is displaced, for the simulator) and
``displacement_bound`` (how far, per motion: the controllers' ``D_M``). Put it in a module of
your package and name it in one line of the package's ``pyproject.toml`` (here the module is
this file, ``add_disturbance``; in a package of yours, ``your_package.module:SideSlip``)::

    [project.entry-points."swarm_env.disturbances"]
    side_slip = "add_disturbance:SideSlip"

Once the package is installed, ``[disturbance] kind = "side_slip"`` in a scenario file,
``parallel_env("thesis", disturbance="side_slip")`` and ``swarm-eval --disturbance side_slip``
all use it, with any noise distribution (``bounded``, ``gaussian``, or one of the group
``swarm_env.distributions``) and the scenario's ``magnitude``. Run this file to see one
disturbed step without installing anything.
"""

import numpy as np

from swarm_env.disturbances import DisturbanceModel


class SideSlip(DisturbanceModel):
    """Wheels slipping sideways: ``p+ = p + Delta + T d2 n``, ``n`` the robot's left normal.

    ``d2`` is the second unit-noise component scaled by ``magnitude`` (m/s), so the slip is at
    most ``magnitude T`` per step across the heading, in every motion (spinning included).
    """

    def displace(self, poses: np.ndarray, nominal: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
        """The nominal positions pushed along the normal of the heading before the step."""
        theta = poses[..., 2:3]
        normal = np.concatenate([-np.sin(theta), np.cos(theta)], axis=-1)  # (..., 2)
        return nominal[..., :2] + dt * d[..., 1:2] * normal

    def displacement_bound(self, magnitude: float, v: np.ndarray, dt: float) -> np.ndarray:
        """``magnitude T`` in every motion."""
        return np.full_like(np.asarray(v, dtype=np.float64), magnitude * dt)


if __name__ == "__main__":
    from swarm_env import load_scenario
    from swarm_env.dynamics import draw_noise, step

    scenario = load_scenario("thesis")
    v, omega = scenario.robot.v[1], scenario.robot.omega[1]  # every robot drives its motion 1
    nominal = step(scenario.starts, v, omega, scenario.dt)
    d = 0.05 * draw_noise(np.random.default_rng(0), (scenario.n_robots,), "bounded")[:, :2]
    slip = SideSlip().displace(scenario.starts, nominal, d, scenario.dt) - nominal[:, :2]
    print("slip of each robot (m):", np.round(slip, 5).tolist())
    print("D_M per motion (m):", SideSlip().displacement_bound(0.05, scenario.robot.v, scenario.dt).tolist())
