"""Signal-by-signal comparison of two runs (``hil compare``): traces or controller outputs.

Two kinds of input, both sides of the same kind:

* signal traces (``--trace`` CSV or MDF4): every column but the time;
* frame logs (ASC, BLF, candump, MF4 bus logging): the messages of ``only`` (default the
  controller's, ``ecu``) decoded with the contract DBC (cantools, no E2E check), one signal
  per DBC signal named ``Message.Signal``; the E2E counter and CRC are left out (a replay
  with regenerated E2E differs there by design).

B is read at A's sample times by zero-order hold (the last B sample at or before, within
1 µs), over the time both cover; that is exact for states and for frames at equal times.
The difference of a signal is ``|a - b|`` (NaN on both sides counts as equal, on one side as
infinite); its largest value, where it occurs and both values there are reported, and a
signal is beyond tolerance if that largest value exceeds its tolerance (absolute, per
signal or one for all).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

import dbc
from hil.errors import ConfigError
from hil.io.mdf import is_mdf_path
from hil.io.readers import is_frame_mdf, read_frames, read_trace

__all__ = [
    "Comparison",
    "Series",
    "SignalDiff",
    "compare",
    "load_series",
    "plot_worst",
]

#: B's sample counts at A's time t if it is at most this much later (float times in logs)
_TIME_SLACK_S = 1e-6


@dataclass(frozen=True)
class Series:
    """Named signals of one run on their own time bases."""

    source: str
    kind: str  # "traces" or "frame logs"
    signals: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (time_s, values)
    units: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SignalDiff:
    """One signal compared."""

    signal: str
    unit: str
    samples: int
    max_abs_diff: float
    at_s: float | None
    a: float | None
    b: float | None
    rms_diff: float
    tolerance: float
    beyond: bool


@dataclass(frozen=True)
class Comparison:
    """Two runs compared, worst signal first."""

    a: str
    b: str
    kind: str
    diffs: tuple[SignalDiff, ...]
    only_in_a: tuple[str, ...]
    only_in_b: tuple[str, ...]
    overlap_s: tuple[float, float]

    @property
    def beyond(self) -> tuple[SignalDiff, ...]:
        return tuple(d for d in self.diffs if d.beyond)

    @property
    def worst(self) -> SignalDiff | None:
        return self.diffs[0] if self.diffs else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "a": self.a,
            "b": self.b,
            "kind": self.kind,
            "overlap_s": list(self.overlap_s),
            "signals": len(self.diffs),
            "beyond_tolerance": [d.signal for d in self.beyond],
            "worst": None if self.worst is None else self.worst.signal,
            "diffs": [_finite(asdict(d)) for d in self.diffs],
            "only_in_a": list(self.only_in_a),
            "only_in_b": list(self.only_in_b),
        }


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """JSON has no inf/nan: write them as text."""
    return {
        k: (str(v) if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()
    }


def _is_frame_log(path: Path) -> bool:
    if is_mdf_path(path):
        return path.is_file() and is_frame_mdf(path)
    return path.suffix.lower() not in (".csv",)


def load_series(
    path: str | os.PathLike[str],
    *,
    only: Iterable[str] = ("ecu",),
    contract: dbc.Contract | None = None,
) -> Series:
    """The signals of a trace or of a frame log (decoded with the contract)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such file")
    if not _is_frame_log(p):
        tr = read_trace(p)
        signals = {n: (tr.time_s, v.astype(float)) for n, v in tr.columns.items()}
        return Series(str(p), "traces", signals, dict(tr.units))
    return _decode_frames(p, tuple(only), contract or dbc.load_contract())


def _decode_frames(p: Path, only: tuple[str, ...], contract: dbc.Contract) -> Series:
    from hil.run.replay import selected_ids

    ids = selected_ids(only, contract)
    db = contract.database
    rows: dict[str, tuple[list[float], list[float]]] = {}
    units: dict[str, str] = {}
    e2e = set()
    for name in contract.message_names:
        e2e |= {contract.crc_signal(name), contract.counter_signal(name)}
    for m in read_frames(p):
        if m.is_error_frame or m.is_remote_frame or m.is_extended_id:
            continue
        fid = m.arbitration_id
        if ids is not None and fid not in ids:
            continue
        msg = contract.message_by_id(fid)
        if msg is None:
            continue
        try:
            decoded = db.decode_message(fid, bytes(m.data), decode_choices=False)
        except Exception:  # cantools' assortment on bad bytes: the frame carries no values
            continue
        values = cast(dict[str, float], decoded)
        for sig, v in values.items():
            if sig in e2e:
                continue
            key = f"{msg.name}.{sig}"
            t, x = rows.setdefault(key, ([], []))
            t.append(float(m.timestamp))
            x.append(float(v))
            if key not in units:
                units[key] = msg.get_signal_by_name(sig).unit or ""
    if not rows:
        raise ConfigError(f"{p}: no frames of {' '.join(only) or 'the contract'} to compare")
    signals = {k: (np.array(t), np.array(x)) for k, (t, x) in rows.items()}
    return Series(str(p), "frame logs", signals, units)


def _hold(tb: np.ndarray, xb: np.ndarray, ta: np.ndarray) -> np.ndarray:
    """B by zero-order hold at the times ``ta`` (all within B's span)."""
    idx = np.searchsorted(tb, ta + _TIME_SLACK_S, side="right") - 1
    return xb[np.clip(idx, 0, len(xb) - 1)]


def _diff(name: str, unit: str, a: Series, b: Series, tol: float) -> SignalDiff | None:
    ta, xa = a.signals[name]
    tb, xb = b.signals[name]
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    keep = (ta >= lo - _TIME_SLACK_S) & (ta <= hi + _TIME_SLACK_S)
    if not keep.any():
        return None
    t, va = ta[keep], xa[keep]
    vb = _hold(tb, xb, t)
    both_nan = np.isnan(va) & np.isnan(vb)
    d = np.where(both_nan, 0.0, np.abs(va - vb))
    d = np.where(np.isnan(d), np.inf, d)
    i = int(np.argmax(d))
    worst = float(d[i])
    finite = d[np.isfinite(d)]
    return SignalDiff(
        signal=name,
        unit=unit,
        samples=int(len(t)),
        max_abs_diff=worst,
        at_s=float(t[i]),
        a=float(va[i]),
        b=float(vb[i]),
        rms_diff=float(np.sqrt(np.mean(finite**2))) if len(finite) else 0.0,
        tolerance=tol,
        beyond=worst > tol,
    )


def compare(
    a: Series,
    b: Series,
    *,
    tolerance: float = 0.0,
    per_signal: Mapping[str, float] | None = None,
    signals: Iterable[str] | None = None,
) -> Comparison:
    """Compare every signal the two runs share (or ``signals``); worst first."""
    if a.kind != b.kind:
        raise ConfigError(
            f"cannot compare {a.source} ({a.kind[:-1]}) with {b.source} ({b.kind[:-1]}): give "
            "two traces or two frame logs"
        )
    per = dict(per_signal or {})
    wanted = list(signals) if signals else None
    names_a, names_b = set(a.signals), set(b.signals)
    for n in list(per) + (wanted or []):
        if n not in names_a | names_b:
            raise ConfigError(f"signal {n!r} is in neither {a.source} nor {b.source}")
    common = [n for n in a.signals if n in names_b and (wanted is None or n in wanted)]
    diffs = []
    for n in common:
        d = _diff(n, a.units.get(n, ""), a, b, per.get(n, tolerance))
        if d is not None:
            diffs.append(d)
    if not diffs:
        raise ConfigError(f"{a.source} and {b.source} share no signal over a common time span")
    diffs.sort(key=lambda d: (not d.beyond, -_excess(d), -d.max_abs_diff))
    spans = [
        (max(a.signals[n][0][0], b.signals[n][0][0]), min(a.signals[n][0][-1], b.signals[n][0][-1]))
        for n in common
    ]
    return Comparison(
        a=a.source,
        b=b.source,
        kind=a.kind,
        diffs=tuple(diffs),
        only_in_a=tuple(sorted(names_a - names_b)),
        only_in_b=tuple(sorted(names_b - names_a)),
        overlap_s=(float(min(s[0] for s in spans)), float(max(s[1] for s in spans))),
    )


def _excess(d: SignalDiff) -> float:
    """How far beyond its tolerance a signal is (a ratio; inf for a zero tolerance)."""
    if d.tolerance > 0:
        return d.max_abs_diff / d.tolerance
    return math.inf if d.max_abs_diff > 0 else 0.0


def plot_worst(a: Series, b: Series, diff: SignalDiff, path: str | os.PathLike[str]) -> None:
    """Figure of one signal: both runs over time, and their difference, the worst marked."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ConfigError(
            f"--figure {path}: needs matplotlib (pip install 'mhev-hil[report]')"
        ) from err
    ta, xa = a.signals[diff.signal]
    tb, xb = b.signals[diff.signal]
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5), height_ratios=(2, 1))
    unit = f" [{diff.unit}]" if diff.unit else ""
    ax1.plot(ta, xa, label=f"A {Path(a.source).name}", lw=1.2)
    ax1.plot(tb, xb, label=f"B {Path(b.source).name}", lw=1.0, ls="--")
    ax1.set_ylabel(diff.signal + unit)
    ax1.legend(loc="best", fontsize=8)
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    keep = (ta >= lo) & (ta <= hi)
    ax2.plot(ta[keep], xa[keep] - _hold(tb, xb, ta[keep]), lw=1.0, color="C3")
    if diff.at_s is not None:
        for ax in (ax1, ax2):
            ax.axvline(diff.at_s, color="0.5", lw=0.8, ls=":")
    ax2.set_ylabel("A - B" + unit)
    ax2.set_xlabel("time [s]")
    fig.suptitle(
        f"{diff.signal}: max |A - B| = {diff.max_abs_diff:.4g}{unit} at {diff.at_s:.3f} s "
        f"(tolerance {diff.tolerance:g})",
        fontsize=10,
    )
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as err:
        raise ConfigError(f"--figure {path}: cannot write it: {err.strerror}") from err
    finally:
        plt.close(fig)
