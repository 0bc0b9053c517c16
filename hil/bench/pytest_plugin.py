"""pytest plugin: the ``bench`` and ``bench_factory`` fixtures and the ``--hil-*`` options.

Registered as the ``pytest11`` entry point ``hil`` (active once the project is installed;
in a source tree ``-p hil.bench.pytest_plugin``). One test file runs against the built-in
emulator on the virtual clock by default, and against an external controller with flags::

    pytest examples/                                              # emulator, virtual clock
    pytest examples/ --hil-interface socketcan --hil-channel vcan0  # `hil ecu` or a real MCU
    pytest examples/ --hil-interface pcan --hil-channel PCAN_USBBUS1 --hil-bitrate 500000 \\
        --hil-map my_matrix.toml

A bus that cannot be opened skips the test with the reason. When a test fails, the trace,
frame log and summary JSON of each of its benches stay in its temporary folder and their
paths are printed in the failure report; after a pass they are removed. ``--junitxml``
carries vehicle, scenario, seed, controller and (on failure) the evidence paths as
properties. ``@pytest.mark.bench(**kwargs)`` passes keyword arguments of
:class:`hil.bench.Bench` to the ``bench`` fixture.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

__all__ = ["bench", "bench_factory"]

_BENCHES = pytest.StashKey[list[Any]]()
_REPORTS = pytest.StashKey[dict[str, pytest.TestReport]]()


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("hil", "mhev-hil bench (hil.Bench fixtures)")
    g.addoption(
        "--hil-interface",
        default=None,
        help="python-can interface of the controller under test (socketcan, pcan, ...); "
        "default: the built-in emulator in this process",
    )
    g.addoption("--hil-channel", default=None, help="python-can channel (vcan0, PCAN_USBBUS1)")
    g.addoption(
        "--hil-bitrate", type=int, default=None, help="bit rate, bit/s (real adapters need one)"
    )
    g.addoption(
        "--hil-map",
        default=None,
        help="mapping file binding the bench to the controller's own DBC (hil check-dbc --map)",
    )
    g.addoption("--hil-dbc", default=None, help="the controller's DBC, if --hil-map names none")
    g.addoption(
        "--hil-clock",
        choices=("virtual", "wall"),
        default=None,
        help="virtual (deterministic, emulator only) or wall; default: virtual for the "
        "emulator, wall for an external controller",
    )
    g.addoption(
        "--hil-speed",
        type=float,
        default=1.0,
        help="wall clock: simulated seconds per wall second (match `hil ecu --speed`)",
    )
    g.addoption("--hil-vehicle", default="reference", help="vehicle name or TOML file")
    g.addoption("--hil-seed", type=int, default=0, help="seed of the fault injector")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "bench(**kwargs): keyword arguments of hil.Bench for the `bench` fixture"
    )


def _controller(config: pytest.Config) -> Any:
    from hil.bench.controller import Emulator, ExternalBus

    opt = config.getoption
    if opt("--hil-interface") is None and opt("--hil-map") is None:
        if opt("--hil-channel") is not None or opt("--hil-bitrate") is not None:
            raise pytest.UsageError("--hil-channel/--hil-bitrate need --hil-interface")
        return Emulator()
    return ExternalBus(
        interface=opt("--hil-interface"),
        channel=opt("--hil-channel"),
        bitrate=opt("--hil-bitrate"),
        mapping=opt("--hil-map"),
        dbc=opt("--hil-dbc"),
    )


@pytest.fixture
def bench_factory(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """Make started benches: ``bench_factory(scenario=..., initial_gear=2, ...)``.

    Defaults come from the ``--hil-*`` options; keyword arguments are those of
    :class:`hil.bench.Bench` and win (e.g. ``controller=hil.Emulator(antijerk=False)`` for a
    reference run in this process). Every bench is closed after the test.
    """
    from hil.bench.bench import Bench
    from hil.bench.controller import BusUnavailable

    config = request.config
    item = request.node
    benches: list[Any] = item.stash.setdefault(_BENCHES, [])

    def make(**kwargs: Any) -> Bench:
        defaults: dict[str, Any] = {
            "vehicle": config.getoption("--hil-vehicle"),
            "controller": _controller(config),
            "clock": config.getoption("--hil-clock"),
            "speed": config.getoption("--hil-speed"),
            "seed": config.getoption("--hil-seed"),
        }
        args = defaults | kwargs
        if "controller" in kwargs and "clock" not in kwargs:
            args["clock"] = None  # the controller chosen here sets its own default clock
        args.setdefault("evidence_dir", tmp_path / f"hil-bench-{len(benches)}")
        b = Bench(**args)
        try:
            b.start()
        except BusUnavailable as err:
            b.close()
            pytest.skip(f"hil bench: {err}")
        benches.append(b)
        n = len(benches)
        sfx = "" if n == 1 else f"_{n}"
        item.user_properties.extend(
            [
                (f"hil_vehicle{sfx}", b.vehicle.name),
                (f"hil_scenario{sfx}", b.scenario.name),
                (f"hil_seed{sfx}", b.seed),
                (f"hil_controller{sfx}", b.controller.describe()),
                (f"hil_clock{sfx}", b.clock),
            ]
        )
        return b

    try:
        yield make
    finally:
        failed = _failed(item)
        errors = []
        for b in benches:
            try:
                b.close()
            except Exception as err:  # keep closing the others; reported below
                errors.append(err)
        for i, b in enumerate(benches):
            sfx = "" if i == 0 else f"_{i + 1}"
            if failed:
                for kind, path in b.evidence.items():
                    if path.exists():
                        item.user_properties.append((f"hil_evidence_{kind}{sfx}", str(path)))
            elif b.evidence_dir is not None and b.evidence_dir.is_relative_to(tmp_path):
                shutil.rmtree(b.evidence_dir, ignore_errors=True)
        if errors:
            raise errors[0]


@pytest.fixture
def bench(request: pytest.FixtureRequest, bench_factory: Callable[..., Any]) -> Any:
    """A started bench with the ``--hil-*`` defaults (``@pytest.mark.bench(...)`` adds
    keyword arguments of :class:`hil.bench.Bench`)."""
    marker = request.node.get_closest_marker("bench")
    return bench_factory(**(marker.kwargs if marker else {}))


def _failed(item: pytest.Item) -> bool:
    reports = item.stash.get(_REPORTS, {})
    return any(r.failed for r in reports.values())


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    rep: pytest.TestReport = yield
    item.stash.setdefault(_REPORTS, {})[rep.when] = rep
    benches = item.stash.get(_BENCHES, [])
    if rep.failed and rep.when == "call" and benches:
        lines = []
        for i, b in enumerate(benches):
            try:
                b.close()  # the files are complete before their paths are printed
            except Exception as err:
                lines.append(f"bench {i}: closing failed: {err}")
            for kind, path in b.evidence.items():
                lines.append(f"bench {i} {kind}: {path}")
        rep.sections.append(("hil bench evidence (kept)", "\n".join(lines)))
    return rep
