"""Where a sweep's episodes run: a local process pool or Ray, each surviving a lost worker.

Both backends take a function and its tasks and yield the results as they finish, in any order
(:func:`swarm_env.evaluation.sweep.run_sweep` puts them back in the tasks' order):

- :func:`process_pool`: worker processes that each run one task at a time. A worker that dies
  (killed, out of memory) is reported on stderr with its exit status and replaced, and the task
  it was running is run again; Ctrl-C stops every worker at once (they ignore SIGINT, so the
  parent alone handles it, and no worker prints a traceback).
- :func:`ray_tasks`: Ray tasks with Ray's own retries off, so that a lost worker or node is
  reported on stderr before its task runs again. Without an address the sweep starts a local
  Ray instance of its own (``address="local"``), beside any cluster running on the machine; an
  address is checked first, so a wrong one fails in seconds with one line.

A task whose run kills :data:`MAX_LOSSES` workers ends the sweep with a ``ValueError`` naming it:
running it again would only lose more.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

#: What :meth:`_Slot.outcome` says of a worker that died running its task.
LOST = "lost"
#: Workers a single task may lose before the sweep gives it up.
MAX_LOSSES = 3
#: Seconds a Ray cluster at ``--ray-address`` has to answer before the sweep gives up on it.
RAY_CONNECT_TIMEOUT_S = 30.0
#: Seconds a TCP connection to the cluster's address may take (a host that drops packets).
_TCP_TIMEOUT_S = 5.0
#: Run in a child process: connects to the cluster at ``argv[1]``, so that a hanging
#: connection can be cut off by a time-out without leaving this process stuck inside Ray.
_RAY_PROBE = """
import logging, sys
try:
    import ray
    ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    ray.shutdown()
except Exception as err:
    print(f"{type(err).__name__}: {' '.join(str(err).split())}", file=sys.stderr)
    raise SystemExit(1)
"""


def report(message: str) -> None:
    """One line on stderr about the sweep's workers."""
    print(f"sweep: {message}", file=sys.stderr, flush=True)


def _exit_status(code: int | None) -> str:
    """A worker's exit code in words (``-9``: killed by SIGKILL)."""
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _worker(conn: Connection, fn: Callable[[Any], Any]) -> None:
    """A pool worker: run each task received on ``conn`` and send back ``(ok, result or exception)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the workers
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        try:
            outcome: tuple[bool, Any] = (True, fn(task))
        except Exception as err:  # noqa: BLE001 - the parent re-raises it
            err.add_note(f"in worker {os.getpid()}:\n{traceback.format_exc()}")  # the traceback travels as a note
            outcome = (False, err)
        try:
            conn.send(outcome)
        except OSError:
            return  # the parent is gone
        except Exception as err:  # noqa: BLE001 - an exception that does not pickle still reaches the parent
            conn.send((False, RuntimeError(f"{type(outcome[1]).__name__}: {outcome[1]} ({err})")))


class _Slot:
    """One worker process of the pool and the task it runs (an index, or ``None`` while idle)."""

    def __init__(self, context: Any, fn: Callable[[Any], Any]) -> None:
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker, args=(child, fn))
        self.process.start()
        child.close()
        self.task: int | None = None

    def give(self, task: int, payload: Any) -> None:
        """Send the worker task number ``task``; a worker already gone is found by :meth:`outcome`."""
        self.task = task
        try:
            self.conn.send(payload)
        except OSError:
            pass

    def outcome(self, ready: set[Any]) -> tuple[bool, Any] | str | None:
        """``(ok, result or exception)`` when the task ended, :data:`LOST` when the worker died, else ``None``."""
        if self.conn in ready:
            try:
                return self.conn.recv()
            except (EOFError, OSError):
                pass  # the worker died before sending: its sentinel is set, or soon will be
        if self.process.sentinel in ready or not self.process.is_alive():
            self.process.join()
            return LOST
        return None

    def stop(self, kill: bool) -> None:
        """End the worker: at once (``kill``), or by asking it to return."""
        if kill:
            self.process.kill()
        else:
            try:
                self.conn.send(None)
            except OSError:
                pass
        self.process.join(timeout=None if kill else 10.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def process_pool(
    fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int, describe: Callable[[Any], str] = repr
) -> Iterator[Any]:
    """``fn(task)`` for every task in ``workers`` local processes, each result yielded as it arrives.

    Raises:
        ValueError: a task that lost :data:`MAX_LOSSES` workers; any exception ``fn`` raised
            is raised here as it was.
    """
    # fork where the platform has it: workers inherit the imported packages instead of paying
    # seconds of imports each (cvxpy, scipy); elsewhere spawn. Not once torch is loaded: a forked
    # child of a process whose torch has used its thread pool hangs in its first torch call (the
    # pool's threads do not survive a fork). Outcomes do not depend on the start method.
    methods = multiprocessing.get_all_start_methods()
    fork = "fork" in methods and "torch" not in sys.modules
    context = multiprocessing.get_context("fork" if fork else "spawn")
    queue, losses, left = deque(range(len(tasks))), Counter[int](), len(tasks)
    slots = [_Slot(context, fn) for _ in range(min(workers, len(tasks)))]
    finished = False
    try:
        while left:
            for slot in slots:
                if slot.task is None and queue:
                    task = queue.popleft()
                    slot.give(task, tasks[task])
            busy = [slot for slot in slots if slot.task is not None]
            ready = set(wait([s.conn for s in busy] + [s.process.sentinel for s in busy]))
            for k, slot in enumerate(slots):
                task = slot.task
                outcome = None if task is None else slot.outcome(ready)
                if outcome is None:
                    continue
                if outcome != LOST:
                    ok, value = outcome
                    slot.task, left = None, left - 1
                    if not ok:
                        raise value
                    yield value
                    continue
                losses[task] += 1
                if losses[task] >= MAX_LOSSES:
                    raise ValueError(f"workers: {losses[task]} workers lost running {describe(tasks[task])}")
                lost = f"worker {slot.process.pid} lost ({_exit_status(slot.process.exitcode)})"
                report(f"{lost} while running {describe(tasks[task])}; running it again")
                slot.stop(kill=True)
                queue.appendleft(task)
                slots[k] = _Slot(context, fn)
        finished = True
    finally:
        for slot in slots:
            slot.stop(kill=not finished)


def _tcp_target(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``host:port`` or ``ray://host:port``; ``None`` for other forms (``auto``)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Fail fast, in one line, unless a Ray cluster answers at ``address`` within ``timeout`` seconds.

    Ray itself retries a wrong address for minutes; here a TCP connection tells a closed port
    or a silent host in seconds, and a connection made in a child process (killed at the
    time-out) tells whether what listens there is a Ray cluster that lets this client in.

    Raises:
        ValueError: naming the address and what failed.
    """
    hint = "start one with `ray start --head`, or leave --ray-address out to run on a local instance"
    target = _tcp_target(address)
    if target is not None:
        try:
            socket.create_connection(target, timeout=min(_TCP_TIMEOUT_S, timeout)).close()
        except OSError as err:
            reason = err.strerror or type(err).__name__
            raise ValueError(f"ray_address: nothing answers at {address!r} ({reason}); {hint}") from None
    try:
        probe = subprocess.run(
            [sys.executable, "-c", _RAY_PROBE, address], capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        raise ValueError(f"ray_address: no Ray cluster answered at {address!r} within {timeout:g} s; {hint}") from None
    if probe.returncode != 0:
        lines = probe.stderr.strip().splitlines()
        raise ValueError(f"ray_address: cannot join the cluster at {address!r}: {lines[-1] if lines else 'no reason'}")


def _lost_errors(ray: Any) -> tuple[type[BaseException], ...]:
    """The Ray errors of a task whose worker or node was lost (not of the task's own failure)."""
    names = ("WorkerCrashedError", "NodeDiedError", "LocalRayletDiedError", "OutOfMemoryError", "ObjectLostError")
    return tuple(getattr(ray.exceptions, name) for name in names if hasattr(ray.exceptions, name))


def ray_tasks(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int,
    address: str | None = None,
    describe: Callable[[Any], str] = repr,
) -> Iterator[Any]:
    """``fn(task)`` for every task as Ray tasks, each result yielded as it arrives.

    Args:
        workers: CPUs of the local instance started when ``address`` is ``None``.
        address: a running cluster (``host:port``, ``auto``, ``ray://host:port``).

    Raises:
        ValueError: ray not installed, a cluster that does not answer, or a task that lost
            :data:`MAX_LOSSES` workers; any exception ``fn`` raised is raised here as it was.
    """
    try:
        import ray
    except ModuleNotFoundError:
        raise ValueError("ray: not installed; pip install -e '.[cluster]'") from None
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    if address:
        check_ray_address(address)
        ray.init(address=address, **options)
    else:
        # "local": a new instance of our own even where a cluster runs (which would refuse num_cpus)
        ray.init(address="local", num_cpus=workers, **options)
    lost_errors = _lost_errors(ray)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        pending = {remote.remote(task): k for k, task in enumerate(tasks)}
        losses = Counter[int]()
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(done[0])
            try:
                value = ray.get(done[0])
            except lost_errors as err:
                losses[k] += 1
                reason = " ".join(str(err).split())[:200]
                if losses[k] >= MAX_LOSSES:
                    raise ValueError(f"workers: {losses[k]} Ray workers lost running {describe(tasks[k])}") from None
                lost = f"Ray worker lost ({type(err).__name__}: {reason})"
                report(f"{lost} while running {describe(tasks[k])}; running it again")
                pending[remote.remote(tasks[k])] = k
                continue
            yield value
    finally:
        ray.shutdown()
