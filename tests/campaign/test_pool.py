"""The shared runner (hil.run.pool) on stdlib functions: order, delivery, errors, interrupts."""

from __future__ import annotations

import operator
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hil.errors import ConfigError
from hil.run.pool import PINNED_THREADS, BatchInterrupted, PoolConfig, default_workers, run_tasks

ROOT = Path(__file__).resolve().parents[2]


def test_serial_results_in_item_order_and_each_delivered_once():
    seen = []
    out = run_tasks(
        operator.mul,
        [(k, k) for k in range(5)],
        PoolConfig(workers=1, progress=False),
        on_result=lambda i, r: seen.append((i, r)),
    )
    assert out == [0, 1, 4, 9, 16]
    assert sorted(seen) == [(k, k * k) for k in range(5)]


def test_process_pool_same_results_as_serial():
    items = [(k, 3) for k in range(7)]
    ref = run_tasks(operator.mul, items, PoolConfig(workers=1, progress=False))
    got = run_tasks(operator.mul, items, PoolConfig(workers=2, progress=False))
    assert got == ref == [3 * k for k in range(7)]


def test_pool_workers_pin_blas_threads():
    before = {k: os.environ.get(k) for k in PINNED_THREADS}
    env = run_tasks(
        os.getenv, [(k,) for k in PINNED_THREADS], PoolConfig(workers=2, progress=False)
    )
    assert env == ["1"] * len(PINNED_THREADS)
    assert {k: os.environ.get(k) for k in PINNED_THREADS} == before  # this process: restored


def test_a_task_error_is_raised_here():
    with pytest.raises(ZeroDivisionError):
        run_tasks(operator.truediv, [(1, 1), (1, 0)], PoolConfig(workers=2, progress=False))


def test_keyboard_interrupt_from_the_callback_stops_the_batch():
    seen = []

    def stop(i, r):
        seen.append(i)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(BatchInterrupted) as err:
        run_tasks(
            operator.add,
            [(k, 1) for k in range(6)],
            PoolConfig(workers=1, progress=False),
            on_result=stop,
        )
    assert err.value.done == 1 and seen == [0, 1]  # the 2nd was delivered but not counted done


def test_dask_scheduler_address():
    """--dask tcp://HOST:PORT: submit to a running scheduler (here a threads-only LocalCluster
    of this process), same results as in process."""
    distributed = pytest.importorskip("dask.distributed")
    items = [(k, 5) for k in range(6)]
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        got = run_tasks(
            operator.mul, items, PoolConfig(dask=cluster.scheduler_address, progress=False)
        )
    assert got == [5 * k for k in range(6)]


def test_unreachable_scheduler_is_one_config_error():
    pytest.importorskip("dask.distributed")
    cfg = PoolConfig(dask="tcp://127.0.0.1:9", progress=False, connect_timeout_s=1.0)
    with pytest.raises(ConfigError, match="cannot connect"):
        run_tasks(operator.mul, [(1, 2)], cfg)


def test_the_connect_timeout_reaches_the_client(monkeypatch: pytest.MonkeyPatch) -> None:
    distributed = pytest.importorskip("dask.distributed")
    seen: list[object] = []

    def refuse(address: str, timeout: object = None) -> None:
        seen.append((address, timeout))
        raise OSError("refused (test)")

    monkeypatch.setattr(distributed, "Client", refuse)
    cfg = PoolConfig(dask="tcp://127.0.0.1:9", progress=False, connect_timeout_s=2.5)
    with pytest.raises(ConfigError, match="cannot connect: refused"):
        run_tasks(operator.mul, [(1, 2)], cfg)
    assert seen == [("tcp://127.0.0.1:9", "2.5s")]


def test_config_errors():
    with pytest.raises(ConfigError, match="--workers 0"):
        PoolConfig(workers=0)
    with pytest.raises(ConfigError, match="tcp://HOST:PORT"):
        PoolConfig(dask="localhost")
    assert default_workers() >= 1
    with pytest.raises(ConfigError, match="connect timeout"):
        PoolConfig(connect_timeout_s=0.0)


def _note_pid_and_sleep(index: int, seconds: float, pids_dir: str) -> int:
    """A task (importable in a spawned worker): leaves ``PID-INDEX`` in ``pids_dir``, sleeps."""
    Path(pids_dir, f"{os.getpid()}-{index}").touch()
    time.sleep(seconds)
    return index


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _signal_self_when(
    cond, sig: int, sent: list[float], within_s: float = 120.0
) -> threading.Thread:
    """Send ``sig`` to this process once ``cond()`` holds (the time into ``sent``); SIGINT
    after ``within_s`` if it never does (the batch then ends early, the asserts say why)."""

    def go() -> None:
        deadline = time.monotonic() + within_s  # a hang guard, not a timing bound
        while not cond() and time.monotonic() < deadline:
            time.sleep(0.05)
        sent.append(time.monotonic())
        os.kill(os.getpid(), sig if cond() else signal.SIGINT)

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    return thread


@pytest.mark.parametrize(
    ("workers", "sig"),
    [(1, signal.SIGINT), (2, signal.SIGINT), (2, signal.SIGTERM)],
)
def test_terminate_mode_ends_the_running_tasks_at_the_first_signal(tmp_path, workers, sig):
    """stop="terminate": the first SIGINT/SIGTERM ends tasks that would sleep 600 s; what
    finished was delivered; no worker process is left; the signal number is carried."""
    items = [(0, 0.0, str(tmp_path))] + [(k, 600.0, str(tmp_path)) for k in range(1, 5)]
    seen: list[int] = []
    sent: list[float] = []

    def all_asleep() -> bool:  # the short task delivered, `workers` long ones started
        return (
            seen == [0] and len([p for p in tmp_path.iterdir() if p.name[-2:] != "-0"]) >= workers
        )

    timer = _signal_self_when(all_asleep, sig, sent)
    with pytest.raises(BatchInterrupted) as err:
        run_tasks(
            _note_pid_and_sleep,
            items,
            PoolConfig(workers=workers, progress=False, stop="terminate"),
            on_result=lambda i, r: seen.append(r),
        )
    stopped = time.monotonic()
    timer.join(timeout=5)
    assert err.value.signum == sig and (err.value.done, err.value.abandoned) == (1, 4)
    assert seen == [0]
    pids = {int(p.name.split("-")[0]) for p in tmp_path.iterdir()}
    if workers == 1:
        assert pids == {os.getpid()}
    else:
        assert len(pids) == workers and os.getpid() not in pids
        deadline = time.monotonic() + 30  # a hang guard: they were joined already
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids), "worker processes left running"
    # the tasks would sleep 600 s: a stop that waited for them could not end this early
    assert stopped - sent[0] < 120, f"stopped {stopped - sent[0]:.1f} s after the signal"


def test_terminate_mode_on_dask_cancels_and_ends_the_cluster(tmp_path):
    """stop="terminate" on a Dask LocalCluster: the first SIGINT cancels the 600 s tasks and
    closes client and cluster (its worker process ends); the short task was delivered."""
    pytest.importorskip("dask.distributed")
    items = [(0, 0.0, str(tmp_path))] + [(k, 600.0, str(tmp_path)) for k in range(1, 3)]
    seen: list[int] = []
    sent: list[float] = []

    def asleep() -> bool:
        return seen == [0] and any(p.name[-2:] != "-0" for p in tmp_path.iterdir())

    timer = _signal_self_when(asleep, signal.SIGINT, sent)
    with pytest.raises(BatchInterrupted) as err:
        run_tasks(
            _note_pid_and_sleep,
            items,
            PoolConfig(workers=1, dask="local", progress=False, stop="terminate"),
            on_result=lambda i, r: seen.append(r),
        )
    stopped = time.monotonic()
    timer.join(timeout=5)
    assert err.value.signum == signal.SIGINT and err.value.done == 1 and seen == [0]
    pids = {int(p.name.split("-")[0]) for p in tmp_path.iterdir()}
    assert len(pids) == 1 and os.getpid() not in pids
    deadline = time.monotonic() + 30  # a hang guard
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids), "dask worker process left running"
    assert stopped - sent[0] < 120, f"stopped {stopped - sent[0]:.1f} s after the signal"


CAMPAIGN = """
[campaign]
name = "sigint"
[base]
scenario = "upshifts-2-5"
duration_s = 3.5
[[factor]]
name = "ramp"
path = "controller.torque_ramp_rate_nm_s"
values = [400.0, 600.0, 800.0, 1000.0, 1200.0, 1500.0, 1800.0, 2000.0]
[[criterion]]
name = "fuel"
metric = "fuel_g"
op = "<"
value = 100.0
"""


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


@pytest.mark.slow
def test_sigint_keeps_every_finished_run_and_resume_completes(tmp_path):
    """A real Ctrl-C (SIGINT to the process group) on `hil campaign` with two pool workers:
    exit 130, every line of results.jsonl is a whole record, --resume runs only the rest."""
    import json

    f = tmp_path / "c.toml"
    f.write_text(CAMPAIGN)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hil", "campaign", str(f), "--out", str(out), "--workers", "2"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        cmd,
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 240
        while not _lines(out / "results.jsonl") and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        assert _lines(out / "results.jsonl"), "no run finished in 240 s"
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    first = [json.loads(line) for line in _lines(out / "results.jsonl")]  # every line whole
    assert 1 <= len(first) < 8 and "interrupt" in err
    done = {r["key"] for r in first}
    rc = subprocess.run(
        [*cmd, "--resume"], check=False, env=env, capture_output=True, text=True, timeout=600
    )
    assert rc.returncode == 0, rc.stderr
    final = [json.loads(line) for line in _lines(out / "results.jsonl")]
    assert len(final) == 8 and len({r["key"] for r in final}) == 8
    assert final[: len(first)] == first  # the finished runs were kept, not re-run
    assert f"{len(done)} already in results.jsonl, {8 - len(done)} to run" in rc.stderr
