"""Running many independent closed-loop runs: one runner, three executors.

:func:`run_tasks` calls one picklable function on every item and hands each result to the
caller as it arrives (completion order), so the caller can write it out at once (nothing
finished is lost when the batch is stopped). The executor is chosen by :class:`PoolConfig`:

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

The first Ctrl-C (SIGINT) stops the batch: no new task starts, the running ones finish and are
delivered; a second Ctrl-C abandons them too. Worker processes ignore SIGINT so only the
parent decides.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, TypeVar

from hil.errors import ConfigError, RunError

__all__ = [
    "PINNED_THREADS",
    "BatchInterrupted",
    "PoolConfig",
    "default_workers",
    "executor_name",
    "run_tasks",
]

T = TypeVar("T")
R = TypeVar("R")

#: environment variables that size the BLAS / OpenMP thread pools, pinned to 1 in workers
PINNED_THREADS: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the batch; ``done`` tasks were delivered, ``abandoned`` were not."""

    def __init__(self, done: int, abandoned: int) -> None:
        super().__init__(f"interrupted: {done} finished, {abandoned} not run")
        self.done = done
        self.abandoned = abandoned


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
    """

    workers: int | None = None
    dask: str | None = None
    progress: bool = True
    desc: str = "runs"

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers {self.workers}: must be >= 1")
        if self.dask is not None and self.dask != "local" and "://" not in self.dask:
            raise ConfigError(
                f"--dask {self.dask!r}: use 'local' or a scheduler address tcp://HOST:PORT"
            )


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
    """Process-pool worker start: ignore SIGINT (the parent stops the batch), pin threads."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(PINNED_THREADS)


class _Interrupts:
    """Counts Ctrl-C presses (main thread only) instead of raising KeyboardInterrupt."""

    def __init__(self) -> None:
        self.count = 0
        self.event = threading.Event()
        self._old: Any = None

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        self.count += 1
        self.event.set()
        if self.count == 1:
            print(
                "\ninterrupt: no new runs start; the running ones finish and are kept "
                "(Ctrl-C again to abandon them)",
                file=sys.stderr,
            )
        else:
            raise KeyboardInterrupt

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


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
) -> list[R | None]:
    """Run ``fn(*items[i])`` for every ``i`` and return the results in item order.

    ``on_result(i, result)`` is called in this process as each one arrives (completion
    order); what it writes is what survives an interruption. An exception in a task is
    re-raised here after the running tasks are cancelled (a task that wants to report its
    own failure returns it as data).

    Raises
    ------
    BatchInterrupted
        Ctrl-C (or a KeyboardInterrupt from ``on_result``); the results delivered so far
        went through ``on_result``.
    """
    out: list[R | None] = [None] * len(items)

    def deliver(i: int, r: R) -> None:
        out[i] = r
        if on_result is not None:
            on_result(i, r)

    if not items:
        return out
    if cfg.dask is not None:
        _run_dask(fn, items, cfg, deliver)
    elif (cfg.workers or default_workers()) == 1:
        _run_serial(fn, items, cfg, deliver)
    else:
        _run_pool(fn, items, cfg, deliver)
    return out


def _run_serial(
    fn: Callable[..., R], items: Sequence[tuple[Any, ...]], cfg: PoolConfig, deliver: Any
) -> None:
    done = 0
    with _bar(len(items), cfg) as bar, _Interrupts() as intr:
        for i, args in enumerate(items):
            if intr.count:
                raise BatchInterrupted(done, len(items) - done)
            try:
                deliver(i, fn(*args))
            except BatchInterrupted:
                raise
            except KeyboardInterrupt:
                raise BatchInterrupted(done, len(items) - done) from None
            done += 1
            bar.update(1)
        if intr.count:  # the last run finished after Ctrl-C: nothing was abandoned
            raise BatchInterrupted(done, 0)


def _run_pool(
    fn: Callable[..., R], items: Sequence[tuple[Any, ...]], cfg: PoolConfig, deliver: Any
) -> None:
    workers = min(cfg.workers or default_workers(), len(items))
    done = 0
    with pinned_threads(), _bar(len(items), cfg) as bar, _Interrupts() as intr:
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_init
        )
        try:
            # at most 2 per worker in flight: a stop leaves little queued, all are cheap to make
            queue = list(enumerate(items))[::-1]
            running: dict[Future[R], int] = {}
            while queue or running:
                while queue and len(running) < 2 * workers and not intr.count:
                    i, args = queue.pop()
                    running[pool.submit(fn, *args)] = i
                if intr.count >= 2 or (intr.count and not running):
                    raise BatchInterrupted(done, len(items) - done)
                finished, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = running.pop(fut)
                    if intr.count and fut.cancelled():
                        continue
                    deliver(i, fut.result())
                    done += 1
                    bar.update(1)
                if intr.count == 1:  # not yet started: never will
                    for fut in [f for f in running if f.cancel()]:
                        running.pop(fut)
            if intr.count:
                raise BatchInterrupted(done, len(items) - done)
        except BatchInterrupted:
            _abandon(pool)
            raise
        except KeyboardInterrupt:
            _abandon(pool)
            raise BatchInterrupted(done, len(items) - done) from None
        except BrokenProcessPool as err:
            _abandon(pool)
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


def _run_dask(
    fn: Callable[..., R], items: Sequence[tuple[Any, ...]], cfg: PoolConfig, deliver: Any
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
            client = Client(cfg.dask, timeout="10s")  # type: ignore[no-untyped-call]
    except OSError as err:
        if cluster is not None:
            cluster.close()
        raise ConfigError(f"--dask {cfg.dask}: cannot connect: {err}") from err
    done = 0
    batch = uuid.uuid4().hex[:12]  # task keys unique on a scheduler shared with others
    try:
        with _bar(len(items), cfg) as bar, _Interrupts() as intr:
            futures = {
                client.submit(fn, *args, pure=False, key=f"{cfg.desc}-{i}-{batch}"): i
                for i, args in enumerate(items)
            }
            pending = set(futures)
            for fut in as_completed(futures):  # type: ignore[no-untyped-call]
                i = futures[fut]
                pending.discard(fut)
                if intr.count >= 2:
                    break
                if fut.status == "cancelled":
                    continue
                deliver(i, fut.result())
                done += 1
                bar.update(1)
                if intr.count == 1 and pending:  # let the running ones finish: cancel queued
                    running = _dask_processing(client)
                    queued = [f for f in pending if f.key not in running]
                    client.cancel(queued)  # type: ignore[no-untyped-call]
                    pending -= set(queued)
            if intr.count:
                client.cancel(list(pending))  # type: ignore[no-untyped-call]
                raise BatchInterrupted(done, len(items) - done)
    except BatchInterrupted:
        raise
    except KeyboardInterrupt:
        raise BatchInterrupted(done, len(items) - done) from None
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
