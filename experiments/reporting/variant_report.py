"""The report's table and findings of parameter variants (issue 17: roll as an objective).

A variant is a run of non-default parameter files (``--vsc default,roll_row``:
experiments/sim/variants.py). Per maneuver, every configuration (controller, allocator,
powertrain) run with the default files and with at least one variant gets one line per
variant: what the variant changes in roll-over margin against what it costs in yaw tracking,
sideslip and speed, so that the trade-off is read per allocator.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

# (KPI, header, format): the roll margin first (what the roll row buys), then what it costs
KEYS = (("rollover_margin", "roll-over margin [%]", "{:.1f}", 100.0),
        ("ay_max", "ay max [m/s^2]", "{:.2f}", 1.0),
        ("phi_max_deg", "phi max [deg]", "{:.2f}", 1.0),
        ("r_err_rms_degs", "r err rms [deg/s]", "{:.2f}", 1.0),
        ("beta_max_deg", "beta max [deg]", "{:.2f}", 1.0),
        ("vx_err_max_kph", "vx err max [kph]", "{:.2f}", 1.0))
DEFAULT_LABEL = "default"
NOTE = ("Each variant beside the same controller, allocator and powertrain run with the default "
        "parameter files; a cell is the variant's value and, in brackets, its change from the "
        "default run. Roll-over margin = 1 - ay max / the Eq 116 threshold (positive: below it).")


def config_of(r: Mapping[str, Any]) -> tuple[str, str, str]:
    return (str(r.get("controller") or ""), str(r.get("solver") or ""),
            str(r.get("powertrain") or ""))


def paired(rows: Sequence[Mapping[str, Any]]) -> list[tuple[Mapping[str, Any], Mapping[str, Any]]]:
    """(default run, variant run) of every configuration of one maneuver run both ways, in the
    rows' order."""
    base = {config_of(r): r for r in rows if not r.get("variant")}
    return [(base[config_of(r)], r) for r in rows
            if r.get("variant") and config_of(r) in base]


def _num(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if x == x and abs(x) != float("inf") else None


def _cell(v: Any, ref: Any, fmt: str, scale: float) -> str:
    x, y = _num(v), _num(ref)
    if x is None:
        return "-"
    s = fmt.format(x * scale)
    if y is None:
        return s
    return f"{s} ({(x - y) * scale:+{fmt[2:-1]}})"


def variant_table(rows: Sequence[Mapping[str, Any]],
                  label: Callable[[Mapping[str, Any]], str]) -> tuple[list[str], list[list[str]]] | None:
    """(header, body) of one maneuver's variants; None when no configuration has both. One
    line for each default run that has a variant (its plain values), then one per variant."""
    pairs = paired(rows)
    if not pairs:
        return None
    header = ["run", "parameters"] + [h for _, h, _, _ in KEYS]
    body: list[list[str]] = []
    seen: set[int] = set()
    for b, v in pairs:
        if id(b) not in seen:
            seen.add(id(b))
            body.append([label(b), DEFAULT_LABEL]
                        + [_cell(b.get(k), None, f, s) for k, _, f, s in KEYS])
        body.append([label(b), str(v["variant"])]
                    + [_cell(v.get(k), b.get(k), f, s) for k, _, f, s in KEYS])
    return header, body


def variant_findings(by_maneuver: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[str]:
    """One sentence per maneuver and variant: per configuration, the roll-over margin, the
    yaw-rate error rms and the speed error max with the default files and with the variant, and which allocator of the
    proposed VSC the variant gives the most margin."""
    out = []
    for m, rows in by_maneuver.items():
        by_var: dict[str, list[tuple[Mapping[str, Any], Mapping[str, Any]]]] = {}
        for b, v in paired(rows):
            by_var.setdefault(str(v["variant"]), []).append((b, v))
        for var, prs in by_var.items():
            parts, gains = [], []
            for b, v in prs:
                m0, m1 = _num(b.get("rollover_margin")), _num(v.get("rollover_margin"))
                e0, e1 = _num(b.get("r_err_rms_degs")), _num(v.get("r_err_rms_degs"))
                ctl, solver, pt = config_of(b)
                name = ctl + (f"-{solver}" if solver else "") + (f"@{pt}" if pt else "")
                bits = []
                if m0 is not None and m1 is not None:
                    bits.append(f"roll-over margin {100 * m0:.1f} -> {100 * m1:.1f} %")
                    if ctl == "proposed" and solver:
                        gains.append((m1 - m0, solver))
                if e0 is not None and e1 is not None:
                    bits.append(f"r error rms {e0:.2f} -> {e1:.2f} deg/s")
                x0, x1 = _num(b.get("vx_err_max_kph")), _num(v.get("vx_err_max_kph"))
                if x0 is not None and x1 is not None:
                    bits.append(f"vx error max {x0:.1f} -> {x1:.1f} kph")
                if bits:
                    parts.append(f"{name}: " + ", ".join(bits))
            if not parts:
                continue
            s = f"{m}, {var} against the default parameters: " + "; ".join(parts) + "."
            if len(gains) > 1:
                g, best = max(gains)
                if max(gains)[0] - min(gains)[0] < 5e-4:  # the same to the table's 0.1 point
                    s += f" Every allocator alike ({100 * g:+.1f} points)."
                elif g > 0:
                    s += f" The most margin gained: {best} ({100 * g:+.1f} points)."
                else:
                    s += f" No allocator gains margin (best {best}, {100 * g:+.1f} points)."
            out.append(s)
    return out
