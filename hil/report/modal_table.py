"""`hil modal`: free-vibration tables of a vehicle beside the paper's Tables 1-2."""

from __future__ import annotations

from dataclasses import dataclass

from plant.modal import modes_for
from plant.paper import paper_tables
from plant.vehicle import Vehicle

__all__ = ["ModalRecord", "format_modal_table", "modal_records"]


@dataclass(frozen=True)
class ModalRecord:
    model: str  # "ice" | "mhev"
    clutch: str  # "locked" | "open"
    gear: int
    mode: int  # 1-based, by descending frequency; rigid-body modes last
    natural_frequency_hz: float
    damping_ratio_percent: float

    def as_dict(self) -> dict[str, object]:
        return {
            "model": self.model,
            "clutch": self.clutch,
            "gear": self.gear,
            "mode": self.mode,
            "natural_frequency_hz": self.natural_frequency_hz,
            "damping_ratio_percent": self.damping_ratio_percent,
        }


def modal_records(vehicle: Vehicle) -> list[ModalRecord]:
    """All modes (eqs. 12-13) of the conventional and mild-HEV variants, gears 1..n,
    clutch locked and open, rigid-body modes included (f = 0)."""
    out: list[ModalRecord] = []
    variants = (("ice", vehicle.without_motor()), ("mhev", vehicle.with_motor()))
    for model, v in variants:
        for clutch in ("locked", "open"):
            for gear in range(1, v.driveline.n_gears + 1):
                ms = modes_for(v.driveline, gear=gear, clutch_locked=clutch == "locked")
                for k, m in enumerate(ms, start=1):
                    out.append(
                        ModalRecord(
                            model, clutch, gear, k, m.natural_frequency_hz, m.damping_ratio_percent
                        )
                    )
    return out


def _pct_err(model: float, paper: float) -> float:
    return 100.0 * (model - paper) / paper


def format_modal_table(vehicle: Vehicle, records: list[ModalRecord]) -> str:
    """Human-readable table: frequencies per gear, the paper's values and the % error."""
    tabs = paper_tables()
    lines = [
        f"Free vibration (eqs. 12-13) of vehicle '{vehicle.name}' ({vehicle.source})",
        "natural frequency = |lambda|/2pi (Hz), damping ratio = -Re(lambda)/|lambda| (%)",
        "",
    ]
    gears = sorted({r.gear for r in records})
    for model in ("ice", "mhev"):
        title = "conventional (ICE)" if model == "ice" else "mild HEV (motor on output shaft)"
        for clutch in ("locked", "open"):
            rows = [r for r in records if r.model == model and r.clutch == clutch]
            n_modes = max(r.mode for r in rows)
            paper_f = tabs.frequency_hz[model] if clutch == "locked" else None
            lines.append(f"== {title}, clutch {clutch} ==")
            head = "mode  " + "".join(f"   gear {g} (Hz)" for g in gears) + "   zeta g1 (%)"
            if paper_f is not None:
                head += "   paper g1 zeta"
            lines.append(head)
            for k in range(1, n_modes + 1):
                mrows = {r.gear: r for r in rows if r.mode == k}
                cells = "".join(f"{mrows[g].natural_frequency_hz:15.4f}" for g in gears)
                z = mrows[gears[0]].damping_ratio_percent
                line = f"{k:>5} {cells}{z:14.3f}"
                if paper_f is not None and k <= len(paper_f):
                    line += f"{tabs.damping_percent_gear1[model][k - 1]:17g}"
                lines.append(line)
                zcells = "".join(f"{mrows[g].damping_ratio_percent:15.4f}" for g in gears)
                lines.append(f"{'zeta%':>5} {zcells}")
                if paper_f is not None and k <= len(paper_f):
                    pcells = "".join(f"{paper_f[k - 1][g - 1]:15.4f}" for g in gears)
                    ecells = "".join(
                        f"{_pct_err(mrows[g].natural_frequency_hz, paper_f[k - 1][g - 1]):14.4f}%"
                        for g in gears
                    )
                    lines.append(f"{'paper':>5} {pcells}")
                    lines.append(f"{'err':>5} {ecells}")
            lines.append("")
    worst = _worst_locked_error(records)
    lines.append(
        f"largest |error| against Table 2 (clutch locked, all modes and gears): {worst:.4f} %"
    )
    if worst > 1.0:
        lines.append(
            "note: this vehicle uses the real reduction ratios; the paper's tables "
            "treat the printed ratios as speed increasers (see README, 'gear-ratio "
            "finding'). Compare with --vehicle paper-as-printed."
        )
    return "\n".join(lines)


def _worst_locked_error(records: list[ModalRecord]) -> float:
    tabs = paper_tables()
    worst = 0.0
    for r in records:
        if r.clutch != "locked":
            continue
        table = tabs.frequency_hz[r.model]
        if r.mode <= len(table):
            worst = max(worst, abs(_pct_err(r.natural_frequency_hz, table[r.mode - 1][r.gear - 1])))
    return worst
