"""Sweeps survive their faults: killed workers, Ctrl-C, a running Ray cluster, a wrong Ray address,
and results files that cannot be written (failing controller steps: ``test_step_faults.py``)."""

import contextlib
import errno
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from swarm_env.evaluation import backends, sweep
from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.sweep import LineWriter, ResultsFileError, grid, read_lines, run_sweep

DISTURBED = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}
TIMING_KEYS = {"solve_time_ms", "step_solve_ms"}
#: A sweep of six robust episodes (about a second each on an idle core), in two workers.
SWEEP = [
    "--controller", "robust", "--scenario", "thesis", "--seeds", "0..5", "--max-steps", "300",
    "--disturbance", "multiplicative", "--distribution", "bounded", "--magnitude", "0.4",
    "--workers", "2", "--no-progress",
]  # fmt: skip


def _outcomes(lines):
    return sorted(json.dumps({k: v for k, v in line.items() if k not in TIMING_KEYS}, sort_keys=True) for line in lines)


def _expected(seeds=range(6), max_steps=300):
    tasks = grid(["robust"], [("thesis", ["thesis"])], seeds, lambda _: {}, DISTURBED, max_steps)
    return _outcomes(run_sweep(tasks, workers=1, show_progress=False))


def _descendants(pid):
    """Pids of every process below ``pid`` (from /proc), nearest first, with their command lines."""
    children: dict[int, list[tuple[int, str]]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rpartition(")")[2].split()[1])
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(parent, []).append((int(entry.name), command))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(0), []):
            found.append(child)
            todo.append(child[0])
    return found


def _start(args, env=None):
    # SIGINT at its default: a shell's background job would inherit it ignored
    return subprocess.Popen(
        [sys.executable, "-m", "swarm_env.evaluation.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg", **(env or {})},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for_lines(results, count, proc, timeout=240):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and len(read_lines(results)) >= count:
            return
        time.sleep(0.05)
    raise AssertionError(f"{count} lines not written in {timeout} s (exit {proc.poll()})")


# -- the process pool ------------------------------------------------------------------------


def _dies_once(marker: str) -> str:
    """A task that kills its own worker the first time it runs (``marker`` does not exist yet)."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return path.name


def _always_dies(_: str) -> str:
    os.kill(os.getpid(), signal.SIGKILL)
    return "never"


def _raises(value: int) -> int:
    if value == 3:
        raise ValueError("task 3: bad")
    return value


def test_a_worker_that_dies_is_reported_and_its_task_runs_again(tmp_path, capsys):
    tasks = [str(tmp_path / f"task{k}") for k in range(6)]
    out = list(backends.process_pool(_dies_once, tasks, 2, describe=lambda t: Path(t).name))
    assert sorted(out) == [f"task{k}" for k in range(6)]  # every task exactly once
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 6 and all("lost (killed by SIGKILL) while running task" in line for line in err)
    assert all(line.endswith("; running it again") for line in err)


def test_a_task_that_keeps_killing_workers_ends_the_sweep_naming_it(capsys):
    with pytest.raises(ValueError, match=r"^workers: 3 workers lost running the bad one$"):
        list(backends.process_pool(_always_dies, ["x"], 2, describe=lambda _: "the bad one"))
    assert capsys.readouterr().err.count("running it again") == 2


def test_a_task_error_reaches_the_caller_and_stops_the_workers():
    before = {pid for pid, _ in _descendants(os.getpid())}  # other tests may leave children of their own
    with pytest.raises(ValueError) as raised:
        list(backends.process_pool(_raises, list(range(8)), 2))
    assert str(raised.value) == "task 3: bad"  # what the command line prints, one line
    assert "in _raises" in raised.value.__notes__[0]  # the worker's traceback, for a library caller
    assert not {pid for pid, _ in _descendants(os.getpid())} - before


@pytest.mark.slow
def test_a_sweep_with_a_worker_killed_midway_has_every_episode_exactly_once(tmp_path):
    results = tmp_path / "killed.jsonl"
    proc = _start([*SWEEP, "--results", str(results)])
    _wait_for_lines(results, 1, proc)
    workers = [pid for pid, _ in _descendants(proc.pid)]
    assert len(workers) == 2
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"sweep: worker {workers[0]} lost (killed by SIGKILL) while running episode robust on thesis" in err
    assert _outcomes(read_lines(results)) == _expected()


def test_ctrl_c_leaves_one_line_and_a_file_to_resume(tmp_path):
    results = tmp_path / "stopped.jsonl"
    proc = _start([*SWEEP, "--seeds", "0..40", "--results", str(results)])
    _wait_for_lines(results, 1, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err == "swarm-eval: interrupted, continue with --resume\n" and out == ""
    assert not _descendants(proc.pid)
    kept = read_lines(results)
    assert 1 <= len(kept) < 41
    assert _outcomes(kept) == _expected(sorted(line["seed"] for line in kept))


# -- results files the OS refuses -----------------------------------------------------------

GREEDY = ["--controller", "greedy", "--max-steps", "3", "--workers", "1", "--no-progress"]


def _greedy_tasks(seeds):
    return grid(["greedy"], [("thesis", ["thesis"])], seeds, lambda _: {}, {}, 3)


def _refuse_writes_under(monkeypatch, folder):
    """``chmod`` ``folder`` read-only; for root, whom modes do not stop, ``os.open`` refuses it as the kernel would."""
    folder.chmod(0o555)
    for path in folder.iterdir():
        path.chmod(0o444)
    if os.access(folder, os.W_OK):
        real = os.open

        def refusing(path, flags, *args, **kwargs):
            if Path(path).parent == folder and flags & (os.O_WRONLY | os.O_RDWR):
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
            return real(path, flags, *args, **kwargs)

        monkeypatch.setattr(sweep.os, "open", refusing)


def test_a_results_file_in_a_read_only_folder_fails_in_one_line_before_any_episode(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    _refuse_writes_under(monkeypatch, folder)
    try:
        assert swarm_eval([*GREEDY, "--results", str(folder / "out.jsonl.gz")]) == 1
    finally:
        folder.chmod(0o755)
    out, err = capsys.readouterr()
    assert err == (
        f"swarm-eval: error: results: cannot open {str(folder / 'out.jsonl.gz')!r}: Permission denied; "
        "every earlier line is intact, continue with --resume\n"
    )
    assert out == "" and not (folder / "out.jsonl.gz").exists()


def test_a_read_only_results_file_is_left_as_it_was(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    results = folder / "kept.jsonl.gz"
    assert swarm_eval([*GREEDY, "--seeds", "0..1", "--results", str(results)]) == 0
    before = results.read_bytes()
    _refuse_writes_under(monkeypatch, folder)
    try:
        assert swarm_eval([*GREEDY, "--seeds", "0..3", "--results", str(results), "--resume"]) == 1
    finally:
        folder.chmod(0o755)
        results.chmod(0o644)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "results: cannot open" in err and "Permission denied" in err
    assert results.read_bytes() == before and [line["seed"] for line in read_lines(results)] == [0, 1]


@pytest.mark.parametrize("suffix", [".jsonl", ".jsonl.gz"])
def test_a_full_disk_leaves_no_torn_line_and_the_sweep_resumes_to_every_episode_once(tmp_path, monkeypatch, suffix):
    results = tmp_path / f"full{suffix}"
    tasks = _greedy_tasks(range(4))
    real, calls = os.write, []

    def filling(fd, data):
        """The disk fills during the third line: half of it goes down, then ENOSPC."""
        calls.append(len(data))
        if len(calls) == 3:
            return real(fd, bytes(data[: len(data) // 2]))
        if len(calls) == 4:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(sweep.os, "write", filling)
    with pytest.raises(ResultsFileError) as raised:
        run_sweep(tasks, workers=1, results=results, show_progress=False)
    assert raised.value.errno == errno.ENOSPC
    assert str(raised.value) == (
        f"results: cannot write to {str(results)!r}: No space left on device; "
        "every earlier line is intact, continue with --resume"
    )
    monkeypatch.undo()
    kept = results.read_bytes()
    stored = read_lines(results)
    assert [line["seed"] for line in stored] == [0, 1]
    rewritten = tmp_path / f"rewritten{suffix}"
    with LineWriter(rewritten) as writer:  # the two complete lines, and not a byte more
        for line in stored:
            writer.write(line)
    assert kept == rewritten.read_bytes()
    lines = run_sweep(tasks, workers=1, results=results, resume=True, show_progress=False)
    assert results.read_bytes().startswith(kept)  # nothing already written is rewritten
    assert [line["seed"] for line in read_lines(results)] == [0, 1, 2, 3]
    assert _outcomes(lines) == _outcomes(run_sweep(tasks, workers=1, show_progress=False))


def test_dev_full_refuses_every_line_with_the_os_error(tmp_path):
    with LineWriter(Path("/dev/full")) as writer, pytest.raises(ResultsFileError) as raised:
        writer.write({"schema": sweep.LINE_SCHEMA, "key": "x"})
    assert raised.value.errno == errno.ENOSPC and "'/dev/full': No space left on device" in str(raised.value)
    with pytest.raises(ValueError, match=r"^results: '/dev/full' is not a regular file"):
        run_sweep(_greedy_tasks([0]), workers=1, results=Path("/dev/full"), show_progress=False)


# -- Ray -------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def ray_cluster():
    """A ``ray start --head`` cluster of one CPU, its address in ``RAY_ADDRESS`` of the sweeps' env.

    Its own token file (Ray asks for one) and temp dir (short: Ray's socket paths must fit in
    108 bytes); stopped at the end by its process group, the cluster's processes alone.
    """
    pytest.importorskip("ray")
    root = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    token = root / "token"
    token.write_text(secrets.token_hex(32))
    port = _free_port()
    env = {"RAY_AUTH_TOKEN_PATH": str(token), "RAY_ADDRESS": f"127.0.0.1:{port}"}
    log = root / "head.log"
    command = [
        str(Path(sys.executable).with_name("ray")), "start", "--head", f"--port={port}", "--num-cpus=1",
        "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={root / 't'}", "--block",
    ]  # fmt: skip
    with log.open("w") as handle:
        head = subprocess.Popen(
            command, stdout=handle, stderr=subprocess.STDOUT, env={**os.environ, **env}, start_new_session=True
        )
    try:
        deadline = time.monotonic() + 180
        while "--block" not in log.read_text() and head.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert head.poll() is None and "--block" in log.read_text(), log.read_text()[-2000:]
        yield env
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=10)  # it drains for 30 s when its GCS went first: not worth waiting for
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.slow
def test_ray_runs_a_local_instance_beside_a_running_cluster_and_joins_one_by_address(ray_cluster, tmp_path):
    expected = _expected(range(2), 40)
    small = [*SWEEP, "--seeds", "0..1", "--max-steps", "40"]
    for how in (["--ray"], ["--ray-address", ray_cluster["RAY_ADDRESS"]]):
        results = tmp_path / f"{how[0][2:]}.jsonl"
        proc = _start([*small, *how, "--results", str(results)], env=ray_cluster)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        assert _outcomes(read_lines(results)) == expected


@pytest.mark.slow
def test_a_killed_ray_worker_is_reported_and_its_episode_runs_again(tmp_path):
    pytest.importorskip("ray")
    results = tmp_path / "ray.jsonl"
    proc = _start([*SWEEP, "--ray", "--results", str(results)])
    _wait_for_lines(results, 1, proc)
    running = [pid for pid, command in _descendants(proc.pid) if command.startswith("ray::run_task")]
    assert running, _descendants(proc.pid)
    os.kill(running[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "sweep: Ray worker lost (WorkerCrashedError" in err and "; running it again" in err
    assert _outcomes(read_lines(results)) == _expected()


def test_a_closed_ray_address_fails_at_once_in_one_line(tmp_path):
    pytest.importorskip("ray")
    port = _free_port()  # nothing listens there once the probe socket is closed
    started = time.monotonic()
    proc = _start(["--controller", "greedy", "--max-steps", "2", "--ray-address", f"127.0.0.1:{port}"])
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and out == ""
    assert err == (
        f"swarm-eval: error: ray_address: nothing answers at '127.0.0.1:{port}' (Connection refused); "
        "start one with `ray start --head`, or leave --ray-address out to run on a local instance\n"
    )
    assert time.monotonic() - started < 60


def test_an_address_where_no_ray_cluster_answers_fails_within_the_time_out():
    pytest.importorskip("ray")
    with socket.socket() as server:  # something listens, but it is not Ray: Ray alone would retry for minutes
        server.bind(("127.0.0.1", 0))
        server.listen()
        accepted = []
        threading.Thread(target=lambda: accepted.append(server.accept()), daemon=True).start()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        with pytest.raises(ValueError, match=rf"^ray_address: no Ray cluster answered at '{address}' within 4 s; "):
            backends.check_ray_address(address, timeout=4.0)
