"""swarm-thumbnails: one figure per built-in scenario and one of the generator."""

from PIL import Image

from baselines.experiments.thumbnails import main
from swarm_env import builtin_scenarios


def test_every_builtin_scenario_gets_a_thumbnail(tmp_path, capsys):
    assert main(["--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([*(f"{name}.png" for name in builtin_scenarios()), "random.png"])
    for name in names:
        with Image.open(tmp_path / name) as image:
            assert image.size == (256, 256)
    assert capsys.readouterr().out.splitlines()[0].endswith(".png")
