"""Running many independent closed-loop runs: one runner, three executors, two stop modes.

:func:`run_tasks` calls one picklable function on every item and hands each result to the
caller as it arrives (completion order), so the caller can write it out at once (nothing
finished is lost when the batch is stopped). `hil campaign` and `hil report` both run their
cases through it. The executor is chosen by :class:`PoolConfig`:

* ``workers == 1`` and no Dask: in this process, one after the other;
* otherwise the standard library's :class:`~concurrent.futures.ProcessPoolExecutor` (spawn
  start method: the workers import what they need and inherit no state), ``workers`` from the
  usable cores by default;
* ``dask="local"``: a :class:`dask.distributed.LocalCluster` with ``workers`` single-threaded
  worker processes; ``dask="tcp://HOST:PORT"``: the scheduler at that address (its workers
  need mhev-hil installed and, for files, the same file system). Dask is the optional extra
  ``mhev-hil[dask]``.

BLAS/OpenMP thread pools are pinned to one thread in every worker (:data:`PINNED_THREADS`):
the runs are parallel across processes, and a pool of N BLAS threads in each of N workers
only oversubscribes the cores. The process pool's workers inherit the variables (set while the
pool lives); Dask's nanny sets the same ones (``distributed.nanny.pre-spawn-environ``).

How a batch stops (:attr:`PoolConfig.stop`; the caller's ``cancel`` event counts as a first
signal):

* ``"drain"`` (`hil campaign`, where a run is worth finishing): the first Ctrl-C (SIGINT)
  starts no new task and lets the running ones finish and be delivered; a second one
  abandons them too. SIGTERM is left to the caller's handler.
* ``"terminate"`` (`hil report`, whose report needs every case anyway): the first SIGINT or
  SIGTERM starts no new task and ends the running ones at once: the process pool's worker
  processes are terminated, the in-process task is cut short by an exception raised out of it
  (its outputs end as if its process had been killed), Dask's futures are cancelled and the
  client closed. The results finished by then have been delivered.

Either way :func:`run_tasks` then raises :class:`BatchInterrupted` with the signal's number,
so the caller can exit ``128 + signum``. Worker processes ignore SIGINT from their first
instant (a terminal's Ctrl-C reaches the whole process group): only the parent decides.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, Literal, TypeVar, get_args

from hil.errors import ConfigError, RunError

__all__ = [
    "PINNED_THREADS",
    "BatchInterrupted",
    "PoolConfig",
    "StopMode",
    "default_workers",
    "executor_name",
    "run_tasks",
]

T = TypeVar("T")
R = TypeVar("R")

#: what the first stop request does to the running tasks (see the module docstring)
StopMode = Literal["drain", "terminate"]

#: environment variables that size the BLAS / OpenMP thread pools, pinned to 1 in workers
PINNED_THREADS: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


class BatchInterrupted(KeyboardInterrupt):
    """A stop request ended the batch; ``done`` tasks were delivered, ``abandoned`` were not.

    ``signum`` is the signal that asked first (None: the caller's ``cancel`` event or a
    KeyboardInterrupt raised by a task or by ``on_result``).
    """

    def __init__(self, done: int, abandoned: int, signum: int | None = None) -> None:
        super().__init__(f"interrupted: {done} finished, {abandoned} not run")
        self.done = done
        self.abandoned = abandoned
        self.signum = signum


@dataclass(frozen=True)
class PoolConfig:
    """Which executor runs a batch.

    Attributes
    ----------
    workers:
        Parallel workers (None: the usable cores, :func:`default_workers`); 1 without Dask
        runs in this process.
    dask:
        None (the process pool), ``"local"`` (a LocalCluster) or a scheduler address
        (``tcp://HOST:PORT``).
    progress:
        A tqdm progress bar with ETA on stderr (only when stderr is a terminal).
    desc:
        The progress bar's label.
    stop:
        What the first stop request does: ``"drain"`` lets the running tasks finish,
        ``"terminate"`` ends them at once (see the module docstring).
    connect_timeout_s:
        How long to try reaching a scheduler address before the run stops with a
        :class:`ConfigError`.
    """

    workers: int | None = None
    dask: str | None = None
    progress: bool = True
    desc: str = "runs"
    stop: StopMode = "drain"
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers {self.workers}: must be >= 1")
        if self.dask is not None and self.dask != "local" and "://" not in self.dask:
            raise ConfigError(
                f"--dask {self.dask!r}: use 'local' or a scheduler address tcp://HOST:PORT"
            )
        if not 0.0 < self.connect_timeout_s <= 600.0:
            raise ConfigError(f"connect timeout {self.connect_timeout_s} s: outside (0, 600]")
        if self.stop not in get_args(StopMode):
            raise ConfigError(f"stop mode {self.stop!r}: use one of {get_args(StopMode)}")


def default_workers() -> int:
    """The cores this process may use (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def executor_name(cfg: PoolConfig) -> str:
    """How the batch runs, for logs and reports (e.g. ``process pool, 2 workers``)."""
    n = cfg.workers or default_workers()
    if cfg.dask == "local":
        return f"dask LocalCluster, {n} workers"
    if cfg.dask:
        return f"dask scheduler {cfg.dask}"
    return "in process" if n == 1 else f"process pool, {n} workers"


@contextmanager
def pinned_threads() -> Iterator[None]:
    """Set :data:`PINNED_THREADS` in this process's environment for the duration (the
    workers started meanwhile inherit it), then restore what was there."""
    old = {k: os.environ.get(k) for k in PINNED_THREADS}
    os.environ.update(PINNED_THREADS)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _worker_init() -> None:
    """Process-pool worker start: ignore SIGINT (the parent stops the batch), SIGTERM ends the
    worker (the parent's terminate), pin threads. SIGINT came blocked from the parent (see
    :func:`_sigint_blocked`): ignored first, then unblocked, a Ctrl-C pending is dropped."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    os.environ.update(PINNED_THREADS)


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread while it may start a worker process (the process pool
    spawns them in ``submit``): the worker inherits the blocked signal, so a Ctrl-C to the
    process group while it starts up cannot raise KeyboardInterrupt in it (the same trick as
    multiprocessing's resource tracker). The parent gets its own Ctrl-C once unblocked."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class _TaskAborted(BaseException):
    """Raised out of the in-process task by a stop in terminate mode; never escapes
    :func:`run_tasks` (a BaseException but no KeyboardInterrupt: the run's outputs are
    treated as cut short, not as a clean Ctrl-C end)."""


class _Stops:
    """The batch's stop requests: signals (main thread only) counted, the ``cancel`` event.
    The handler touches plain attributes only (no locks a signal could deadlock on)."""

    def __init__(self, mode: StopMode, cancel: threading.Event | None) -> None:
        self.terminate = mode == "terminate"
        self.cancel = cancel
        self.count = 0
        self.signum: int | None = None
        self.in_task = False  # terminate, in process: a signal raises out of the task
        self._old: dict[int, Any] = {}

    @property
    def requested(self) -> int:
        """Stop requests so far (the cancel event counts as one)."""
        return max(self.count, int(self.cancel is not None and self.cancel.is_set()))

    def interrupted(self, done: int, total: int) -> BatchInterrupted:
        return BatchInterrupted(done, total - done, self.signum)

    def __enter__(self) -> _Stops:
        if threading.current_thread() is threading.main_thread():
            sigs = (signal.SIGINT, signal.SIGTERM) if self.terminate else (signal.SIGINT,)
            for sig in sigs:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.signum is None:
            self.signum = signum
        if self.terminate:
            if self.in_task:
                self.in_task = False
                raise _TaskAborted
        elif self.count == 1:
            print(
                "\ninterrupt: no new runs start; the running ones finish and are kept "
                "(Ctrl-C again to abandon them)",
                file=sys.stderr,
            )
        else:
            raise KeyboardInterrupt

    @contextmanager
    def task(self) -> Iterator[None]:
        """The in-process task runs: in terminate mode a signal now raises out of it."""
        self.in_task = True
        try:
            if self.terminate and self.count:  # came just before: the task never starts
                raise _TaskAborted
            yield
        finally:
            self.in_task = False

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _bar(total: int, cfg: PoolConfig) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=cfg.desc,
        unit="run",
        disable=not (cfg.progress and sys.stderr.isatty()),
        smoothing=0.1,
        dynamic_ncols=True,
    )


def run_tasks(
    fn: Callable[..., R],
    items: Sequence[tuple[Any, ...]],
    cfg: PoolConfig,
    *,
    on_result: Callable[[int, R], None] | None = None,
    cancel: threading.Event | None = None,
) -> list[R | None]:
    """Run ``fn(*items[i])`` for every ``i`` and return the results in item order.

    ``on_result(i, result)`` is called in this process as each one arrives (completion
    order); what it writes is what survives an interruption. An exception in a task is
    re-raised here after the running tasks are cancelled (a task that wants to report its
    own failure returns it as data). ``cancel``, once set (e.g. by the caller's own signal
    handler before the batch started, or by ``on_result``), stops the batch as a first
    signal would, in ``cfg.stop`` mode; it is looked at between tasks in process and every
    0.2 s otherwise.

    Raises
    ------
    BatchInterrupted
        A stop request (SIGINT; in terminate mode SIGTERM too; ``cancel``) or a
        KeyboardInterrupt from ``on_result``; the results delivered so far went through
        ``on_result``.
    """
    out: list[R | None] = [None] * len(items)

    def deliver(i: int, r: R) -> None:
        out[i] = r
        if on_result is not None:
            on_result(i, r)

    if not items:
        return out
    with _Stops(cfg.stop, cancel) as stops:
        if cfg.dask is not None:
            _run_dask(fn, items, cfg, deliver, stops)
        elif (cfg.workers or default_workers()) == 1:
            _run_serial(fn, items, cfg, deliver, stops)
        else:
            _run_pool(fn, items, cfg, deliver, stops)
    return out


def _run_serial(
    fn: Callable[..., R],
    items: Sequence[tuple[Any, ...]],
    cfg: PoolConfig,
    deliver: Any,
    stops: _Stops,
) -> None:
    done = 0
    with _bar(len(items), cfg) as bar:
        for i, args in enumerate(items):
            if stops.requested:
                raise stops.interrupted(done, len(items))
            try:
                with stops.task():
                    result = fn(*args)
                deliver(i, result)
            except BatchInterrupted:
                raise
            except (KeyboardInterrupt, _TaskAborted):
                raise stops.interrupted(done, len(items)) from None
            done += 1
            bar.update(1)
        if stops.requested:  # the last run finished after the stop: nothing was abandoned
            raise stops.interrupted(done, len(items))


def _run_pool(
    fn: Callable[..., R],
    items: Sequence[tuple[Any, ...]],
    cfg: PoolConfig,
    deliver: Any,
    stops: _Stops,
) -> None:
    workers = min(cfg.workers or default_workers(), len(items))
    done = 0

    def collect(futures: Sequence[Future[R]]) -> None:
        nonlocal done
        for fut in futures:
            i = running.pop(fut)
            if fut.cancelled():
                continue
            deliver(i, fut.result())
            done += 1
            bar.update(1)

    with pinned_threads(), _bar(len(items), cfg) as bar:
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_init
        )
        try:
            # at most 2 per worker in flight: a stop leaves little queued, all are cheap to make
            queue = list(enumerate(items))[::-1]
            running: dict[Future[R], int] = {}
            while queue or running:
                while queue and len(running) < 2 * workers and not stops.requested:
                    i, args = queue.pop()
                    with _sigint_blocked():
                        running[pool.submit(fn, *args)] = i
                if stops.requested and (stops.terminate or stops.count >= 2 or not running):
                    collect([f for f in running if f.done()])  # finished meanwhile: kept
                    raise stops.interrupted(done, len(items))
                finished, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
                collect(list(finished))
                if stops.requested == 1 and not stops.terminate:  # queued: never will start
                    for fut in [f for f in running if f.cancel()]:
                        running.pop(fut)
            if stops.requested:
                raise stops.interrupted(done, len(items))
        except BatchInterrupted:
            _abandon(pool)
            raise
        except KeyboardInterrupt:
            _abandon(pool)
            raise stops.interrupted(done, len(items)) from None
        except BrokenProcessPool as err:
            _abandon(pool)
            if stops.requested:
                raise stops.interrupted(done, len(items)) from None
            raise RunError(
                f"a worker process died ({err}); {done} of {len(items)} finished and were kept"
            ) from err
        except BaseException:
            _abandon(pool)
            raise
        else:
            pool.shutdown(wait=True)


def _abandon(pool: ProcessPoolExecutor) -> None:
    """Stop a process pool now: cancel what waits, end the pool's own worker processes."""
    procs = list(getattr(pool, "_processes", {}).values())  # the pool's children, by object
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():  # pragma: no cover - SIGTERM is not ignored in the workers
            p.kill()
            p.join(timeout=5)
    # Let the pool's manager thread see its dead workers and close its wake-up pipe now: left
    # running, it may close that pipe while concurrent.futures' exit hook writes to it
    # (CPython 3.11's _ThreadWakeup checks and writes without a lock of its own; newer
    # versions lock it, python/cpython gh-125451), and the run that
    # a signal stopped ends with "Exception ignored ... OSError: Bad file descriptor" (seen
    # once in `hil report` stopped by SIGTERM on a loaded machine).
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(timeout=5)


def _run_dask(
    fn: Callable[..., R],
    items: Sequence[tuple[Any, ...]],
    cfg: PoolConfig,
    deliver: Any,
    stops: _Stops,
) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as err:
        raise ConfigError(
            "--dask needs the dask extra: pip install 'mhev-hil[dask]' (dask[distributed])"
        ) from err
    cluster = None
    try:
        if cfg.dask == "local":
            cluster = LocalCluster(  # type: ignore[no-untyped-call]
                n_workers=cfg.workers or default_workers(),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,  # not the nanny's shutdown warnings
                env=PINNED_THREADS,
            )
            client = Client(cluster)  # type: ignore[no-untyped-call]
        else:
            client = Client(  # type: ignore[no-untyped-call]
                cfg.dask, timeout=f"{cfg.connect_timeout_s}s"
            )
    except OSError as err:
        if cluster is not None:
            cluster.close()
        raise ConfigError(f"--dask {cfg.dask}: cannot connect: {err}") from err
    done = 0
    batch = uuid.uuid4().hex[:12]  # task keys unique on a scheduler shared with others
    try:
        with _bar(len(items), cfg) as bar:
            futures = {
                client.submit(fn, *args, pure=False, key=f"{cfg.desc}-{i}-{batch}"): i
                for i, args in enumerate(items)
            }
            pending = set(futures)
            arrived: Any = as_completed(futures)  # type: ignore[no-untyped-call]
            while not arrived.is_empty():
                if stops.count >= 2 or (stops.requested and stops.terminate):
                    break
                if stops.requested == 1 and pending:
                    running = _dask_processing(client)  # let these finish: cancel the queued
                    queued = [f for f in pending if f.key not in running]
                    client.cancel(queued)  # type: ignore[no-untyped-call]
                    pending -= set(queued)
                if not arrived.has_ready():  # polled: a stop must not wait for a completion
                    time.sleep(0.2)
                    continue
                for fut in arrived.next_batch(block=False):
                    i = futures[fut]
                    pending.discard(fut)
                    if fut.status == "cancelled":
                        continue
                    deliver(i, fut.result())
                    done += 1
                    bar.update(1)
            if stops.requested:
                client.cancel(list(pending), force=True)  # type: ignore[no-untyped-call]
                raise stops.interrupted(done, len(items))
    except BatchInterrupted:
        raise
    except KeyboardInterrupt:
        raise stops.interrupted(done, len(items)) from None
    finally:
        client.close()  # type: ignore[no-untyped-call]
        if cluster is not None:
            cluster.close()


def _dask_processing(client: Any) -> set[str]:
    """Keys the Dask workers are running now."""
    try:
        return {k for keys in client.processing().values() for k in keys}
    except Exception:  # scheduler gone: treat nothing as running
        return set()
