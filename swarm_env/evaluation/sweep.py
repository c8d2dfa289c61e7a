"""Sweeps: the grid controllers x scenarios x seeds, run serially, in a process pool or on Ray (SPEC 9).

Each episode is one :class:`EpisodeTask`, a small picklable description that any worker turns
into the same record: the scenario is loaded from its name, the controller built from its name
and settings, and the env seeded with the task's seed, so an episode's outcome does not depend
on the backend or on how many workers there are. Finished episodes are appended, one JSON line
each, to the results file as they end; ``resume`` skips the tasks the file already holds. The
report is computed from those lines (:mod:`swarm_env.evaluation.report`).

A results file is plain text (``.jsonl``) or gzip (``.jsonl.gz``), told apart by its name. A
``.gz`` file grows by one gzip member per line: the concatenation of members is itself a valid
gzip file, so an append never touches the bytes already written, and a writer killed mid-member
leaves every earlier line readable (:func:`read_lines` cuts the torn member off, as it cuts a
torn plain line). A write the OS refuses (a full disk, a read-only file) is undone to the end of
the last complete line and raises :class:`ResultsFileError`, naming the file and the OS error.
"""

from __future__ import annotations

import contextlib
import gzip
import json
import os
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from swarm_env.evaluation.backends import process_pool, ray_tasks
from swarm_env.evaluation.controller import Controller
from swarm_env.evaluation.registry import make_controller, wrap
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_int

LINE_SCHEMA = "swarm-eval-episode/1"
#: Bytes of a ``.gz`` results file fed to the decompressor at a time.
_CHUNK = 1 << 16


@dataclass(frozen=True)
class EpisodeTask:
    """One episode of a sweep: what to run, fully determined by plain data.

    Attributes:
        controller: controller name as given (``"nominal"``, ``"ppo:PATH"``).
        scenario: scenario name as loaded (built-in, path, or one ``random:...`` name).
        group: the scenario argument this task came from (a range such as ``seed=0..99``
            expands to many scenarios of one group; the report has a row per group).
        seed: seed of the env's disturbance generator.
        settings: controller settings given on top of the scenario's ``[controllers.*]``; the
            wrapper's own ones, when given, in a table under its name (``{"shield": {"horizon": 3}}``).
        overrides: disturbance overrides (``disturbance``, ``magnitude``, ...).
        max_steps: episode cap (``None``: the scenario's).
        wrapper: a wrapper around the controller (``"shield"``), or ``None``.
    """

    controller: str
    scenario: str
    group: str
    seed: int
    settings: dict[str, Any] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)
    max_steps: int | None = None
    wrapper: str | None = None

    def load_scenario(self) -> Scenario:
        """The task's scenario with its disturbance overrides applied."""
        scenario = load_scenario(self.scenario)
        return scenario.with_overrides(**self.overrides) if self.overrides else scenario

    @property
    def key(self) -> str:
        """Identity of the episode in a results file (the group is a label, not part of it)."""
        return json.dumps(
            [self.controller, self.scenario, self.seed, self.settings, self.overrides, self.max_steps, self.wrapper],
            sort_keys=True,
            default=_jsonable,
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON data: {value!r}")


def grid(
    controllers: Iterable[str],
    scenarios: Iterable[tuple[str, list[str]]],
    seeds: Iterable[int],
    settings_for: Callable[[str], dict[str, Any]],
    overrides: dict[str, Any],
    max_steps: int | None,
    wrapper: str | None = None,
) -> list[EpisodeTask]:
    """Every (controller, scenario, seed) task, controller-major, in a stable order.

    Args:
        controllers: controller names.
        scenarios: ``(group, scenario names)`` pairs (a group is what the user wrote).
        seeds: env seeds.
        settings_for: the settings each controller receives.
        overrides: disturbance overrides for every scenario.
        max_steps: episode cap.
        wrapper: a wrapper for every controller (``"shield"``), or ``None``.
    """
    scenarios, seeds = list(scenarios), list(seeds)
    return [
        EpisodeTask(name, scenario, group, seed, settings_for(name), dict(overrides), max_steps, wrapper)
        for name in controllers
        for group, names in scenarios
        for scenario in names
        for seed in seeds
    ]


_WORKER_CACHE: dict[str, Any] = {}


def run_task(task: EpisodeTask) -> dict[str, Any]:
    """Run one task and return its results line (the episode record plus the task's identity).

    The controller is built once per worker for consecutive tasks of the same controller,
    scenario and settings; :func:`~swarm_env.evaluation.runner.run_episode` resets it, so an
    episode never sees the previous one.
    """
    build_key = json.dumps(
        [task.controller, task.scenario, task.settings, task.overrides, task.wrapper], default=_jsonable
    )
    if _WORKER_CACHE.get("key") != build_key:
        scenario = task.load_scenario()
        controller = build(task.controller, scenario, task.settings, task.wrapper)
        _WORKER_CACHE.update(key=build_key, scenario=scenario, controller=controller)
    episode = run_episode(_WORKER_CACHE["controller"], _WORKER_CACHE["scenario"], task.seed, max_steps=task.max_steps)
    return {"schema": LINE_SCHEMA, "key": task.key, **asdict(task), **episode.record}


def build(name: str, scenario: Scenario, settings: dict[str, Any], wrapper: str | None) -> Controller:
    """Controller ``name`` with ``settings`` for ``scenario``, behind ``wrapper`` when given.

    ``settings[wrapper]`` (a table, as ``[controllers.<wrapper>]`` is in a scenario) holds the
    wrapper's own settings; the other entries are the controller's.
    """
    own = {k: v for k, v in settings.items() if k != wrapper}
    controller = make_controller(name, scenario, **own)
    return wrap(controller, wrapper, **settings.get(wrapper, {})) if wrapper else controller


class ResultsFileError(OSError):
    """A results file the OS does not let the sweep read or write; the message names the file and the OS error.

    Every line written before the failure is intact: a sweep continues with ``resume``.
    """


def _os_error(path: Path, doing: str, err: OSError) -> ResultsFileError:
    reason = err.strerror or str(err)
    error = ResultsFileError(
        f"results: cannot {doing} {str(path)!r}: {reason}; every earlier line is intact, continue with --resume"
    )
    error.errno = err.errno
    return error


def is_gzip(path: Path) -> bool:
    """Whether the results file ``path`` is gzip (by its name: ``.gz``)."""
    return path.suffix == ".gz"


def read_lines(path: Path) -> list[dict[str, Any]]:
    """The complete lines of a results file (``.jsonl`` or ``.jsonl.gz``); a torn end (a killed writer) is cut off.

    Raises:
        ValueError: a directory or another file that is not a regular file, a complete line that is
            not a swarm-eval-episode/1 JSON object, or a ``.gz`` file whose complete members do
            not end at a line end.
        ResultsFileError: a file the OS does not let us read, or whose torn end cannot be cut.
    """
    if not path.exists():
        return []
    if path.is_dir():
        raise ValueError(f"results: {str(path)!r} is a directory, expected a .jsonl or .jsonl.gz file")
    if not path.is_file():  # a device such as /dev/full reads forever
        raise ValueError(f"results: {str(path)!r} is not a regular file, expected a .jsonl or .jsonl.gz file")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise _os_error(path, "read", err) from None
    data, cut = _gunzip(raw, path) if is_gzip(path) else _plain(raw)
    if cut < len(raw):
        try:
            with path.open("r+b") as handle:  # drop the torn end so appends start on a fresh line or member
                handle.truncate(cut)
        except OSError as err:
            raise _os_error(path, "cut the torn last line of", err) from None
    lines = []
    for number, text in enumerate(data.decode().splitlines(), start=1):
        try:
            line = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"results: {path}:{number}: not a JSON line ({err.msg})") from None
        if not isinstance(line, dict) or line.get("schema") != LINE_SCHEMA:
            raise ValueError(f"results: {path}:{number}: expected a {LINE_SCHEMA} line")
        lines.append(line)
    return lines


def _plain(raw: bytes) -> tuple[bytes, int]:
    """The complete lines of plain text and where they end."""
    cut = len(raw) if not raw or raw.endswith(b"\n") else raw.rfind(b"\n") + 1
    return raw[:cut], cut


def _gunzip(raw: bytes, path: Path) -> tuple[bytes, int]:
    """The text of the complete gzip members of ``raw`` and where the last of them ends.

    A member cut short (a killed writer) ends the readable part; a member that is not gzip data is an error.

    Raises:
        ValueError: bytes that are not gzip, or complete members whose text does not end with a newline.
    """
    view, parts, start = memoryview(raw), [], 0
    while start < len(raw):
        member, fed, text = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS), start, []
        try:
            while not member.eof and fed < len(raw):  # chunks, so a file of many members reads in linear time
                text.append(member.decompress(view[fed : fed + _CHUNK]))
                fed = min(fed + _CHUNK, len(raw))
        except zlib.error as err:
            raise ValueError(f"results: {path}: not gzip data at byte {start} ({err})") from None
        if not member.eof:
            break
        parts += text
        start = fed - len(member.unused_data)
    data = b"".join(parts)
    if data and not data.endswith(b"\n"):
        raise ValueError(f"results: {path}: its gzip members end inside a line")
    return data, start


class LineWriter:
    """Appends results lines to a ``.jsonl`` file, or one gzip member per line to a ``.jsonl.gz`` file.

    Each line goes to the OS as it is written (no buffer of ours), so a killed process loses at
    most the line it was writing. A write the OS refuses part-way (a full disk) is cut back to
    where the line began, so the file never holds a torn line that a later append would follow.

    Raises:
        ResultsFileError: the file cannot be created, opened or written (naming it and the OS error).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._gzip = is_gzip(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fd: int | None = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        except OSError as err:
            raise _os_error(path, "open", err) from None

    def write(self, line: dict[str, Any]) -> None:
        """Append one line (one gzip member for ``.gz``), all of it or none of it."""
        if self._fd is None:
            raise ValueError(f"results: {str(self.path)!r} is closed")
        data = (json.dumps(line) + "\n").encode()
        view = memoryview(gzip.compress(data, mtime=0) if self._gzip else data)
        start = os.lseek(self._fd, 0, os.SEEK_END)
        written = 0
        try:
            while written < len(view):  # os.write may take part of the bytes
                written += os.write(self._fd, view[written:])
        except OSError as err:
            with contextlib.suppress(OSError):  # a device cannot be truncated; it keeps nothing either
                os.ftruncate(self._fd, start)
            raise _os_error(self.path, "write to", err) from None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> LineWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def describe_task(task: EpisodeTask) -> str:
    """The episode in words, for the messages about lost workers."""
    wrapped = f" behind {task.wrapper}" if task.wrapper else ""
    return f"episode {task.controller}{wrapped} on {task.scenario}, seed {task.seed}"


def default_workers() -> int:
    """The number of cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_sweep(
    tasks: list[EpisodeTask],
    workers: int | None = None,
    backend: str = "process",
    results: Path | None = None,
    resume: bool = False,
    ray_address: str | None = None,
    show_progress: bool | None = None,
    runner: Callable[[EpisodeTask], dict[str, Any]] | None = None,
    key: Callable[[EpisodeTask], str] | None = None,
) -> list[dict[str, Any]]:
    """Run ``tasks`` and return one line per task, in the order of ``tasks``.

    Args:
        tasks: the episodes (see :func:`grid`).
        workers: processes (default: every core); 1 runs in this process.
        backend: ``"process"`` (a local process pool) or ``"ray"`` (a local Ray instance of
            the sweep's own, or the cluster at ``ray_address``); either runs again, and reports
            on stderr, an episode whose worker was lost (:mod:`swarm_env.evaluation.backends`).
        results: a ``.jsonl`` or ``.jsonl.gz`` file; each finished episode is appended as it ends.
        resume: skip the tasks ``results`` already holds (and use its lines for them).
        ray_address: address of a running Ray cluster.
        show_progress: ``None``: a bar with ETA on a terminal only.
        runner: what turns a task into its line (default :func:`run_task`, the evaluator's episode;
            :func:`swarm_env.evaluation.actuation.run_continuous` runs the continuous reference); a
            module-level function, so that worker processes and Ray can run it.
        key: a task's identity in ``results``, the ``key`` of the line ``runner`` returns
            (default :attr:`EpisodeTask.key`).

    Raises:
        ValueError: a results file that exists without ``resume`` and holds lines of these
            tasks, a bad worker count or backend, a worker that could not build its task, a
            Ray cluster that does not answer, or an episode that keeps killing its workers.
        ResultsFileError: ``results`` cannot be read or written (a full disk, a read-only file);
            the lines written before are intact.
    """
    workers = default_workers() if workers is None else workers
    check_int("workers", workers, 1)
    if backend not in ("process", "ray"):
        raise ValueError(f"backend: expected 'process' or 'ray', got {backend!r}")
    runner = run_task if runner is None else runner
    key = _task_key if key is None else key
    done = {line["key"]: line for line in (read_lines(results) if results is not None else [])}
    wanted = {key(task) for task in tasks}
    if done.keys() & wanted and not resume:
        raise ValueError(f"results: {results} already holds episodes of this sweep; pass --resume to continue it")
    todo = [task for task in tasks if key(task) not in done]
    if backend == "ray":
        stream = ray_tasks(runner, todo, workers, ray_address, describe_task)
    elif workers == 1 or len(todo) <= 1:
        stream = (runner(task) for task in todo)
    else:
        stream = process_pool(runner, todo, workers, describe_task)
    _drain(stream, todo, done, results, show_progress)
    return [done[key(task)] for task in tasks]


def _task_key(task: EpisodeTask) -> str:
    return task.key


def _drain(
    stream: Iterator[dict[str, Any]],
    todo: list[EpisodeTask],
    done: dict[str, dict[str, Any]],
    results: Path | None,
    show_progress: bool | None,
) -> None:
    """Collect finished lines, appending each to ``results`` as it arrives."""
    writer = LineWriter(results) if results is not None else None
    bar = tqdm(total=len(todo), unit="episode", disable=None if show_progress is None else not show_progress)
    try:
        for line in stream:
            done[line["key"]] = line
            if writer is not None:
                writer.write(line)
            bar.update(1)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
