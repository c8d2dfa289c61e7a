"""The scaling benchmark, run as its folder's README says: the report from the committed lines."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results" / "scaling"


def test_the_committed_report_is_rebuilt_from_its_lines(tmp_path):
    for path in [*RESULTS.glob("*.jsonl.gz"), RESULTS / "cpu.json"]:
        shutil.copy(path, tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.scaling", "--report-only", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, check=False, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "scaling.md").read_text() == (RESULTS / "scaling.md").read_text()
    assert "| distributed | 96 | 20 | 600 |" in proc.stdout
