"""Scene drawing: what draw_scene puts on the axes, rgb frames, and headless human mode."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import LineCollection, PatchCollection  # noqa: E402

from swarm_env import parking_v0  # noqa: E402
from swarm_env.render import FrameCanvas, HumanWindow, draw_scene, interactive_backend, robot_colour  # noqa: E402
from swarm_env.scenario import load_scenario  # noqa: E402


@pytest.fixture
def ax():
    fig, axes = plt.subplots()
    yield axes
    plt.close(fig)


def _legend_labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_draw_scene_full(ax) -> None:
    scenario = load_scenario("thesis")
    poses = scenario.starts.copy()
    trails = np.stack([poses + [0.01 * k, 0.0, 0.0] for k in range(5)])
    predicted = np.repeat(poses[:, None, :], 4, axis=1) + np.arange(4)[None, :, None] * [0.01, 0.0, 0.0]
    draw_scene(
        ax,
        scenario,
        poses,
        trails=trails,
        references=scenario.starts[:, :2],
        tube_radius=0.4,
        predicted=predicted,
        title="t",
    )
    assert ax.get_xlim() == pytest.approx(scenario.arena[:2])
    assert ax.get_ylim() == pytest.approx(scenario.arena[2:])
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert ax.get_title() == "t"
    assert _legend_labels(ax) == ["robot", "start", "goal", "obstacle", "trail", "tube $R_M$", "predicted"]
    patches = [c for c in ax.collections if isinstance(c, PatchCollection)]
    sizes = sorted(len(c.get_paths()) for c in patches)
    assert sizes == [2, 3, 3]  # obstacles, tubes, robots
    robots = patches[-1]
    np.testing.assert_allclose(robots.get_facecolor()[0][:3], matplotlib.colors.to_rgb("tab:red"))
    np.testing.assert_allclose(patches[0].get_facecolor()[0][:3], matplotlib.colors.to_rgb("tab:blue"))
    lines = [c for c in ax.collections if isinstance(c, LineCollection)]
    trail_lines = lines[0]
    assert len(trail_lines.get_segments()) == 3
    np.testing.assert_allclose(trail_lines.get_segments()[1], trails[:, 1, :2])
    colours = trail_lines.get_colors()
    np.testing.assert_allclose(colours[2][:3], matplotlib.colors.to_rgb(robot_colour(2)))
    # each body is red, rimmed in its robot's colour, and labelled with its index
    for i in range(3):
        np.testing.assert_allclose(robots.get_edgecolor()[i][:3], matplotlib.colors.to_rgb(robot_colour(i)))
    assert sorted(t.get_text() for t in ax.texts) == ["0", "1", "2"]


def test_starts_are_marked_and_goals_stay_visible_over_parked_robots(ax) -> None:
    scenario = load_scenario("thesis")
    parked = np.concatenate([scenario.goals, np.zeros((3, 1))], axis=1)
    draw_scene(ax, scenario, parked)
    bodies = [c for c in ax.collections if isinstance(c, PatchCollection)][-1]
    marks = [c for c in ax.collections if type(c).__name__ == "PathCollection"]
    starts, goals = marks  # scatter layers, in drawing order
    np.testing.assert_allclose(starts.get_offsets(), scenario.starts[:, :2])
    np.testing.assert_allclose(goals.get_offsets(), scenario.goals)
    assert goals.get_zorder() > bodies.get_zorder()  # drawn over the robot that sits on it
    assert len(goals.get_facecolor()) == 0 or goals.get_facecolor()[0][3] == 0  # hollow: the robot shows through


def test_a_horizon_that_does_not_move_gets_no_legend_entry(ax) -> None:
    scenario = load_scenario("thesis")
    still = np.repeat(scenario.starts[:, None, :], 4, axis=1)
    draw_scene(ax, scenario, scenario.starts, predicted=still)
    assert "predicted" not in _legend_labels(ax)


def test_robot_bodies_have_the_true_radius(ax) -> None:
    scenario = load_scenario("thesis")
    draw_scene(ax, scenario, scenario.starts)
    bodies = [c for c in ax.collections if isinstance(c, PatchCollection)][-1]
    for path, pose in zip(bodies.get_paths(), scenario.starts, strict=True):
        box = path.get_extents()
        np.testing.assert_allclose([box.x0 + box.width / 2, box.y0 + box.height / 2], pose[:2], atol=1e-9)
        np.testing.assert_allclose([box.width, box.height], [0.11, 0.11], rtol=1e-6)
    # Heading marks: from the centre to the rim along the heading.
    marks = [c for c in ax.collections if isinstance(c, LineCollection)][-1].get_segments()
    np.testing.assert_allclose(marks[0][1] - marks[0][0], [0.055, 0.0], atol=1e-12)


def test_draw_scene_minimal_legend_and_references_without_tube(ax) -> None:
    scenario = load_scenario("thesis")
    draw_scene(ax, scenario, scenario.starts, references=scenario.goals)
    assert _legend_labels(ax) == ["robot", "start", "goal", "obstacle", "reference"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"poses": np.zeros((2, 3))}, "poses"),
        ({"trails": np.zeros((4, 2, 3))}, "trails"),
        ({"references": np.zeros((3, 1))}, "references"),
        ({"predicted": np.zeros((3, 4))}, "predicted"),
        ({"references": np.zeros((3, 2)), "tube_radius": -1.0}, "tube_radius"),
    ],
)
def test_draw_scene_bad_shapes_raise(ax, kwargs: dict, match: str) -> None:
    scenario = load_scenario("thesis")
    kwargs = {"poses": scenario.starts, **kwargs}
    with pytest.raises(ValueError, match=match):
        draw_scene(ax, scenario, **kwargs)


def test_frame_canvas_is_not_blank() -> None:
    scenario = load_scenario("thesis")
    frame = FrameCanvas(size=(400, 300)).frame(scenario, scenario.starts)
    assert frame.shape == (300, 400, 3) and frame.dtype == np.uint8
    pixels = frame.reshape(-1, 3).astype(int)
    red = (pixels[:, 0] > 180) & (pixels[:, 1] < 90) & (pixels[:, 2] < 90)
    blue = (pixels[:, 2] > 150) & (pixels[:, 0] < 80)
    assert red.sum() > 20 and blue.sum() > 50


def test_env_frames_change_as_robots_move() -> None:
    env = parking_v0.parallel_env("thesis", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(30):
        env.step(dict.fromkeys(env.agents, 1))
    later = env.render()
    assert first.shape == later.shape == (600, 600, 3)
    assert (first != later).any(axis=-1).sum() > 100
    env.close()


def test_human_mode_headless_falls_back() -> None:
    assert not interactive_backend()
    with pytest.warns(UserWarning, match="cannot open a window"):
        env = parking_v0.parallel_env("thesis", render_mode="human")
        env.reset(seed=0)
    assert env.render() is None
    env.step(dict.fromkeys(env.agents, 0))
    env.close()
    with pytest.warns(UserWarning, match="cannot open a window"):
        window = HumanWindow()
    scenario = load_scenario("thesis")
    window.show(scenario, scenario.starts)
    window.close()
