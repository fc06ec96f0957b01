"""Campaign summary: ``summary.csv``, ``report.md`` and terminal tables (SPEC "Outputs").

A *row* is one run: a flat dict with ``maneuver, controller, powertrain, solver`` and the KPIs of
:func:`experiments.sim.kpis.compute_kpis` (a nested ``"kpis"`` dict is merged in as well).

* :func:`write_summary` -> ``summary.csv``: one line per run, the four identifying columns, then
  every scalar KPI (``experiments.sim.kpis.KPI_KEYS`` order, then any other scalar keys), and the
  allocator status counts flattened to ``alloc_status_<status>`` columns.
* :func:`write_report` -> ``report.md``: per maneuver, the seed-style table (the columns of
  the seed's Fig 13-14/41/55-58 tables) with the seed's own published rows beside ours where
  the seed has that maneuver, a second table with the extra KPIs, the allocator comparison, and
  a **Findings** section whose every sentence is computed from the rows.
* :func:`seed_reference` -> the seed's published table rows (transcribed from the text).
* :func:`format_terminal_tables` -> the same tables as plain text.

Row labels: ``<controller>[-<solver>][@<powertrain>][+<variant>]`` (the run directory's name).
A run of non-default parameter files (a *variant*, ``--vsc default,roll_row``) is a row of its
own, with a ``variant`` column in ``summary.csv`` after the four ids; the report compares it
with the default run in a "Parameter variants" table and finding
(experiments/reporting/variant_report.py); the other findings and the seed claims use the
default runs only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from experiments.reporting.fault_report import NOTE as FAULT_NOTE
from experiments.reporting.fault_report import fault_table
from experiments.reporting.outputs import atomic_write_text, write_csv
from experiments.reporting.variant_report import NOTE as VARIANT_NOTE
from experiments.reporting.variant_report import variant_findings, variant_table
from experiments.sim.kpis import KPI_KEYS, shaft_yield_mpa

__all__ = [
    "ID_COLUMNS",
    "SEED_SCALARS",
    "format_terminal_tables",
    "row_label",
    "seed_reference",
    "summary_columns",
    "write_report",
    "write_summary",
]

ID_COLUMNS = ("maneuver", "controller", "powertrain", "solver")
SUMMARY_NAME = "summary.csv"
REPORT_NAME = "report.md"
GAP_TOL = 1e-6  # "gap stays below" threshold of the findings
ASPHALT = ("lane_change_dry", "lane_change_wet", "j_turn_dry", "j_turn_wet")
CONTROLLER_ORDER = {"none": 0, "fuzzy1": 1, "fuzzy2": 2, "stock": 3, "proposed": 4}
BATT_DISCHARGE_A, BATT_CHARGE_A = 600.0, 300.0  # seed Section 5.4 limits (about)

SEED_COLUMNS = (
    ("vx_err_max_kph", "(Vx_error)max [kph]"),
    ("vx_err_rms_kph", "(Vx_error)rms [kph]"),
    ("r_err_max_degs", "(r_error)max [deg/s]"),
    ("r_err_rms_degs", "(r_error)rms [deg/s]"),
    ("beta_max_deg", "beta_max [deg]"),
    ("beta_dev_max_deg", "(beta_deviation)max [deg]"),
)
ENERGY_HEADER = "Consumed energy [kJ] (Tractive+Brake=Total)"
EXTRA_COLUMNS = (
    ("slip_max", "slip max [-]", "{:.3f}"),
    ("slip_bound_viol_max", "slip over bound max [-]", "{:.3g}"),
    ("twist_max_deg", "twist max [deg]", "{:.3f}"),
    ("shaft_stress_max_mpa", "stress max [MPa]", "{:.1f}"),
    ("i_batt_max_a", "I_batt max [A]", "{:.0f}"),
    ("i_batt_min_a", "I_batt min [A]", "{:.0f}"),
    ("soc_swing", "SOC swing [%]", "pct"),
    ("phi_max_deg", "roll max [deg]", "{:.2f}"),
    ("ay_max", "ay max [m/s^2]", "{:.2f}"),
    ("rollover_ay", "roll-over ay (Eq 116) [m/s^2]", "{:.1f}"),
    ("rollover_margin", "roll-over margin [-]", "{:.2f}"),
    ("path_dev_max_m", "path dev max [m]", "{:.2f}"),
)
# two clocks, never pooled: "compute" is the allocator's own time (the in-house kernel's; an
# external solver's reported solve time), "call" the Python allocate call (Python driver only)
ALLOC_HEADERS = ("run", "allocator", "calls", "compute median [us]", "compute p99 [us]",
                 "call median [us]", "iter median",
                 "iter max", "flops median", "bound viol max", "alloc err max",
                 "gap median", "gap max", "polished", "raw gap max", "fallbacks", "not optimal")


# --------------------------------------------------------------------------- seed numbers

def _seed(fig: str, man: str, label: str, ctl: str, pt: str, vals: Sequence[float | None],
          energy: tuple[float, float, float], note: str = "") -> dict[str, Any]:
    row: dict[str, Any] = {"figure": fig, "maneuver": man, "label": label, "controller": ctl,
                           "powertrain": pt, "solver": None}
    for (key, _), v in zip(SEED_COLUMNS, vals, strict=True):
        row[key] = v
    row["e_traction_kj"], row["e_brake_kj"], row["e_total_kj"] = energy
    row["note"] = note
    return row


_LCD, _LCW, _JD, _JW = ASPHALT
_SEED_ROWS: tuple[dict[str, Any], ...] = (
    # Fig 13 (Section 2.4): fuzzy VSC, conventional powertrain (FWD V6, engine intervention)
    _seed("13a", _LCD, "Fuzzy1", "fuzzy1", "conventional", (7.92, 5.14, 1.30, 0.71, 5.91, None),
          (724.8, 165.4, 890.2)),
    _seed("13a", _LCD, "Fuzzy2", "fuzzy2", "conventional", (8.81, 6.01, 4.25, 1.28, 5.14, None),
          (724.8, 197.4, 922.2)),
    _seed("13b", _LCW, "Fuzzy1", "fuzzy1", "conventional", (4.13, 2.48, 0.65, 0.39, 4.44, 0.56),
          (458.2, 122.0, 580.2)),
    _seed("13b", _LCW, "Fuzzy2", "fuzzy2", "conventional", (2.86, 1.61, 1.51, 0.63, 3.99, None),
          (570.6, 135.7, 706.2), "printed sum 706.2 (parts add to 706.3)"),
    # Fig 14
    _seed("14a", _JD, "Fuzzy1", "fuzzy1", "conventional", (1.76, 1.19, 1.78, 0.63, 7.39, None),
          (353.6, 294.5, 648.0), "printed sum 648.0 (parts add to 648.1)"),
    _seed("14a", _JD, "Fuzzy2", "fuzzy2", "conventional", (1.97, 1.30, 4.03, 1.36, 5.50, None),
          (366.0, 335.2, 701.1), "printed sum 701.1 (parts add to 701.2)"),
    _seed("14b", _JW, "Fuzzy1", "fuzzy1", "conventional", (4.02, 0.27, 1.07, 0.50, 8.21, 3.82),
          (286.1, 248.0, 534.1), "rms 0.27 below max 4.02 as printed"),
    _seed("14b", _JW, "Fuzzy2", "fuzzy2", "conventional", (1.15, 0.83, 5.20, 1.94, 4.23, None),
          (325.3, 320.7, 646.0)),
    # Fig 41 (Section 4.2): stock VSC (Fuzzy1; Fuzzy2 on the wet J-turn), Con vs Hyb (Eq 60)
    _seed("41a", _LCD, "Con", "stock", "conventional", (7.92, 5.14, 1.30, 0.71, 5.91, None),
          (724.8, 165.4, 890.2)),
    _seed("41a", _LCD, "Hyb", "stock", "hybrid", (0.59, 0.24, 1.34, 0.51, 5.77, None),
          (487.3, 134.8, 625.1), "printed sum 625.1 (parts add to 622.1)"),
    _seed("41b", _LCW, "Con", "stock", "conventional", (4.13, 2.48, 0.65, 0.39, 4.44, 0.56),
          (458.2, 122.0, 580.2)),
    _seed("41b", _LCW, "Hyb", "stock", "hybrid", (0.68, 0.36, 0.50, 0.34, 4.41, 0.53),
          (301.3, 119.8, 421.1)),
    _seed("41c", _JD, "Con", "stock", "conventional", (1.76, 1.19, 1.78, 0.63, 7.39, None),
          (353.6, 294.5, 648.0), "printed sum 648.0 (parts add to 648.1)"),
    _seed("41c", _JD, "Hyb", "stock", "hybrid", (2.50, 1.09, 2.44, 0.87, 7.76, None),
          (96.0, 185.4, 281.4)),
    _seed("41d", _JW, "Con", "stock", "conventional", (1.15, 0.83, 5.20, 1.94, 4.23, None),
          (325.3, 320.7, 646.0)),
    _seed("41d", _JW, "Hyb", "stock", "hybrid", (1.70, 0.90, 5.08, 1.95, 4.28, None),
          (41.1, 182.4, 223.5)),
    # Fig 55-58 (Section 5.4): proposed (hybrid) vs stock (= Con of Fig 41)
    _seed("55", _LCD, "Stock", "stock", "conventional", (7.92, 5.14, 1.30, 0.71, 5.91, None),
          (724.8, 165.4, 890.2)),
    _seed("55", _LCD, "Proposed", "proposed", "hybrid", (1.40, 1.01, 1.38, 0.58, 5.69, None),
          (460.8, 139.9, 600.7)),
    _seed("56", _LCW, "Stock", "stock", "conventional", (4.13, 2.48, 0.65, 0.39, 4.44, 0.56),
          (458.2, 122.0, 580.2)),
    _seed("56", _LCW, "Proposed", "proposed", "hybrid", (0.72, 0.51, 0.95, 0.51, 4.20, 0.32),
          (282.4, 126.3, 408.7)),
    _seed("57", _JD, "Stock", "stock", "conventional", (1.76, 1.19, 1.78, 0.63, 7.39, None),
          (353.6, 294.5, 648.0), "printed sum 648.0 (parts add to 648.1)"),
    _seed("57", _JD, "Proposed", "proposed", "hybrid", (2.75, 2.03, 2.32, 1.10, 7.36, None),
          (128.0, 247.3, 375.3)),
    _seed("58", _JW, "Stock", "stock", "conventional", (1.15, 0.83, 5.20, 1.94, 4.23, None),
          (325.3, 320.7, 646.0)),
    _seed("58", _JW, "Proposed", "proposed", "hybrid", (1.40, 1.08, 2.14, 1.51, 5.32, 1.09),
          (39.3, 177.0, 216.3)),
)

#: Single numbers the seed states in the text (Section 5.4, 5.6).
SEED_SCALARS: dict[str, tuple[float, str]] = {
    "twist_max_deg": (0.5, "Fig 59: twist amplitude below half a degree (four asphalt maneuvers)"),
    "shaft_stress_max_mpa": (34.6, "Section 5.4, second Eq 114: max stress 34.6 MPa"),
    "yield_mpa": (shaft_yield_mpa(), "Section 5.4: steel yield strength in shear (plant/data/powertrain.toml)"),
    "i_batt_max_a": (500.0, "Fig 60: discharge reaches about 500 A (lane change dry)"),
    "i_batt_min_a": (-200.0, "Fig 60: charge reaches about 200 A (J-turn dry)"),
    "i_batt_discharge_limit_a": (600.0, "Section 5.4: pack discharge limit about 600 A"),
    "i_batt_charge_limit_a": (300.0, "Section 5.4: pack charge limit about 300 A"),
    "phi_max_deg": (6.0, "Section 5.6: roll angle around 6 deg at most (asphalt)"),
    "rollover_ay": (12.2, "Section 5.6, Eq 116 at phi = 6 deg, h = 0.58 m"),
    "ay_max": (9.5, "Section 5.6: max lateral acceleration around 9.5 m/s^2"),
    "slip_max_snow": (0.01, "Section 5.5, Fig 67-68: slip below 1% on snow"),
}


def seed_reference() -> list[dict[str, Any]]:
    """The seed's published KPI table rows (Fig 13-14, 41, 55-58), one dict per row:
    ``figure, maneuver, label`` (as printed), ``controller, powertrain`` (ours), the six
    seed columns under our KPI keys (None for the seed's "-"), ``e_traction_kj, e_brake_kj,
    e_total_kj`` (the printed total, even where the parts do not add up: see ``note``)."""
    return [dict(r) for r in _SEED_ROWS]


# --------------------------------------------------------------------------- rows

def _flat(row: Mapping[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in row.items() if k != "kpis"}
    if isinstance(row.get("kpis"), Mapping):
        for k, v in row["kpis"].items():
            out.setdefault(k, v)
    return out


def config_label(row: Mapping[str, Any]) -> str:
    """``<controller>[-<solver>][@<powertrain>]``."""
    s = str(row.get("controller") or "?")
    if row.get("solver"):
        s += f"-{row['solver']}"
    if row.get("powertrain"):
        s += f"@{row['powertrain']}"
    return s


def row_label(row: Mapping[str, Any]) -> str:
    """``<controller>[-<solver>][@<powertrain>][+<variant>]``."""
    return config_label(row) + (f"+{row['variant']}" if row.get("variant") else "")


def _sort_key(r: Mapping[str, Any]) -> tuple:
    return (str(r.get("maneuver") or ""), CONTROLLER_ORDER.get(str(r.get("controller")), 9),
            str(r.get("controller") or ""), str(r.get("powertrain") or ""),
            str(r.get("solver") or ""), str(r.get("variant") or ""))


def _rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    return sorted((_flat(r) for r in rows), key=_sort_key)


def _num(v: Any) -> float | None:
    if v is None or isinstance(v, bool | str | Mapping):
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _is_scalar(v: Any) -> bool:
    return v is None or isinstance(v, bool | int | float | str) or hasattr(v, "dtype")


def summary_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Columns of ``summary.csv``: ids, KPI_KEYS (scalars), status counts, other scalars."""
    flat = [_flat(r) for r in rows]
    variants = ["variant"] if any(r.get("variant") for r in flat) else []
    cols = list(ID_COLUMNS) + variants + [k for k in KPI_KEYS if k != "alloc_status_counts"]
    statuses: dict[str, None] = {}
    for r in flat:
        for s in (r.get("alloc_status_counts") or {}):
            statuses.setdefault(f"alloc_status_{s}", None)
    cols += list(statuses)
    seen = set(cols) | {"variant"}
    for r in flat:
        for k, v in r.items():
            if k not in seen and k != "alloc_status_counts" and _is_scalar(v):
                cols.append(k)
                seen.add(k)
    return cols


def write_summary(out_dir: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``<out_dir>/summary.csv`` atomically (one line per run); returns its path."""
    cols = summary_columns(rows)
    colset = set(cols)
    lines = []
    for r in _rows(rows):
        line = {k: v for k, v in r.items() if k in colset}
        for s, c in (r.get("alloc_status_counts") or {}).items():
            line[f"alloc_status_{s}"] = c
        lines.append(line)
    return write_csv(Path(out_dir) / SUMMARY_NAME, lines, cols)


# --------------------------------------------------------------------------- tables

def _fmt(v: Any, spec: str = "{:.2f}") -> str:
    x = _num(v)
    if x is None:
        return "-"
    if spec == "pct":
        return f"{100 * x:.2f}"
    return spec.format(x)


def _g(v: Any) -> str:
    x = _num(v)
    return "-" if x is None else f"{x:.3g}"


def _energy_cell(r: Mapping[str, Any]) -> str:
    tr, br, tot = (_num(r.get(k)) for k in ("e_traction_kj", "e_brake_kj", "e_total_kj"))
    if tr is None and br is None and tot is None:
        return "-"
    return f"{_fmt(tr, '{:.1f}')}+{_fmt(br, '{:.1f}')}={_fmt(tot, '{:.1f}')}"


def _seed_style(rows: list[dict[str, Any]], maneuver: str, with_seed: bool = True,
                ) -> tuple[list[str], list[list[str]]]:
    header = ["run"] + [h for _, h in SEED_COLUMNS] + [ENERGY_HEADER]
    body = []
    for r in rows:
        body.append([row_label(r)] + [_fmt(r.get(k)) for k, _ in SEED_COLUMNS]
                    + [_energy_cell(r)])
    if with_seed:
        merged: dict[tuple, dict[str, Any]] = {}
        for s in seed_reference():
            if s["maneuver"] != maneuver:
                continue
            key = (s["controller"], s["powertrain"])
            if key in merged:
                merged[key]["figs"].append(s["figure"])
            else:
                merged[key] = {**s, "figs": [s["figure"]]}
        for s in merged.values():
            label = f"seed Fig {'/'.join(s['figs'])} {s['label']} ({s['controller']}@" \
                    f"{s['powertrain']})"
            body.append([label] + [_fmt(s.get(k)) for k, _ in SEED_COLUMNS]
                        + [_energy_cell(s)])
    return header, body


def _extra(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["run"] + [h for _, h, _ in EXTRA_COLUMNS]
    body = [[row_label(r)] + [_fmt(r.get(k), f) for k, _, f in EXTRA_COLUMNS] for r in rows]
    return header, body


def _alloc_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if (_num(r.get("alloc_calls")) or 0) > 0]


def _us(v: Any) -> str:
    x = _num(v)
    return "-" if x is None else f"{x / 1e3:.1f}"


def _not_optimal(r: Mapping[str, Any]) -> str:
    c = r.get("alloc_status_counts") or {}
    parts = [f"{k} {v}" for k, v in c.items() if k != "optimal" and v]
    return ", ".join(parts) if parts else "0"


# every column of the allocator table, defined (written under it in report.md)
ALLOC_COLUMN_DEFS = (
    ("run", "the run (controller[-solver][@powertrain])"),
    ("allocator", "the allocator that run used: the proposed VSC's --solver; the stock fuzzy "
     "VSCs (fuzzy1, fuzzy2, stock) always allocate brake torques with wheel_select"),
    ("calls", "allocation calls in the KPI window (one per 1 ms control step while the VSC acts)"),
    ("time median/p99 [us]", "solve time per call measured inside the allocator"),
    ("iter", "iterations per call (the allocator's own count)"),
    ("flops median", "floating-point operations per call; '~' = estimated, not counted"),
    ("bound viol max", "largest violation of the slip bounds lb <= u <= ub, as returned"),
    ("alloc err max", "largest |B u - v|_2: the distance between the demanded and the allocated "
     "virtual control (net force Fx in N and yaw moment Mz in N m, mixed: the Eq 91 residual)"),
    ("gap median/max", "relative objective gap (J(u) - J(u*)) / J(u*) of Eq 91 against the "
     "exact optimum u*, over the calls where it is defined; '-' where it is not: an allocator "
     "of another criterion (cvxpy_l1, cvxpy_linf, cvxpy_lex) or calls whose do-nothing cost "
     "is zero (experiments/sim/gaps.py)"),
    ("polished", "calls whose answer is the certificate's KKT point, solved on the face the "
     "solver's answer identified (allocators/verify.py), instead of the solver's own answer"),
    ("raw gap max", "the largest relative gap of the solver's own answers, before the "
     "certificate polished them (the gap columns measure what the loop used)"),
    ("fallbacks", "calls where the controller used its fallback (allocator failed)"),
    ("not optimal", "calls by status other than optimal (max_iter: the iteration cap ended it)"),
)


def _allocator_of(r: Mapping[str, Any]) -> str:
    """The allocator a run used (stock runs use wheel_select)."""
    if r.get("controller") == "proposed":
        return str(r.get("solver") or "active_set")
    if r.get("controller") in ("fuzzy1", "fuzzy2", "stock"):
        return "wheel_select"
    return "-"


def _alloc_table(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    body = []
    for r in _alloc_rows(rows):
        flops = _g(r.get("alloc_flops_median"))
        if flops != "-" and r.get("alloc_flops_exact") is not True:
            flops += "~"
        body.append([row_label(r), _allocator_of(r), str(int(_num(r.get("alloc_calls")) or 0)),
                     _us(r.get("alloc_compute_ns_median")),
                     _us(r.get("alloc_compute_ns_p99")), _us(r.get("alloc_call_ns_median")),
                     _g(r.get("alloc_iter_median")), _g(r.get("alloc_iter_max")), flops,
                     _g(r.get("alloc_viol_max")), _g(r.get("alloc_err_max")),
                     _g(r.get("alloc_gap_median")), _g(r.get("alloc_gap_max")),
                     str(int(_num(r.get("alloc_polished_calls")) or 0)),
                     _g(r.get("alloc_raw_gap_max")),
                     str(int(_num(r.get("alloc_fallbacks")) or 0)), _not_optimal(r)])
    return list(ALLOC_HEADERS), body


def _md_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    esc = [[c.replace("|", "\\|") for c in row] for row in [list(header), *body]]
    lines = ["| " + " | ".join(esc[0]) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in esc[1:]]
    return "\n".join(lines)


def _text_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    allrows = [list(header), *[list(b) for b in body]]
    widths = [max(len(r[i]) for r in allrows) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*allrows[0]), "  ".join("-" * w for w in widths)]
    lines += [fmt.format(*r) for r in allrows[1:]]
    return "\n".join(lines)


def _by_maneuver(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(str(r.get("maneuver") or "?"), []).append(r)
    return out


# --------------------------------------------------------------------------- findings

def _find(rows: list[dict[str, Any]], maneuver: str, controller: str,
          powertrain: str | None = None) -> list[dict[str, Any]]:
    return [r for r in rows if r.get("maneuver") == maneuver and r.get("controller") == controller
            and (powertrain is None or r.get("powertrain") in (powertrain, None, ""))]


def _median(xs: list[float]) -> float:
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def _finding_fastest(rows: list[dict[str, Any]]) -> list[str]:
    per: dict[str, list[dict[str, Any]]] = {}
    for r in _alloc_rows(rows):
        if r.get("controller") == "proposed" and r.get("solver"):
            per.setdefault(str(r["solver"]), []).append(r)
    if not per:
        return []
    ok, bad = [], []
    for s, rs in per.items():
        gaps = [_num(r.get("alloc_gap_max")) for r in rs]
        times = [t for r in rs if (t := _num(r.get("alloc_compute_ns_median"))) is not None]
        t = _median(times) if times else math.inf
        if all(g is not None and g < GAP_TOL for g in gaps):
            ok.append((t, s, len(rs)))
        else:
            worst = max((g for g in gaps if g is not None), default=None)
            bad.append((s, worst, sum(g is None for g in gaps)))
    out = []
    ok.sort()
    if ok:
        t, s, n = ok[0]
        txt = (f"Fastest allocator whose gap to the exact reference stays below {GAP_TOL:g} on "
               f"every maneuver it ran ({n}): **{s}** (median over maneuvers of the median "
               f"solve time {t / 1e3:.1f} us)")
        if len(ok) > 1:
            txt += "; then " + ", ".join(f"{s2} ({t2 / 1e3:.1f} us)" for t2, s2, _ in ok[1:4])
        out.append(txt + ".")
    else:
        out.append(f"No allocator kept the gap to the exact reference below {GAP_TOL:g} on "
                   "every maneuver.")
    for s, worst, nnone in sorted(bad):
        why = f"max gap {worst:.3g}" if worst is not None else "no gap recorded"
        if nnone and worst is not None:
            why += f" (no gap recorded on {nnone} maneuver(s))"
        out.append(f"{s} does not ({why}).")
    return out


def _finding_fixed_point(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for m, rs in _by_maneuver(rows).items():
        a = [r for r in rs if r.get("controller") == "proposed" and r.get("solver") ==
             "fixed_point_seed"]
        b = [r for r in rs if r.get("controller") == "proposed" and r.get("solver") ==
             "fixed_point"]
        if not a or not b:
            continue
        a, b = a[0], b[0]
        parts = []
        for key, name, unit in (("alloc_gap_max", "gap max", ""),
                                ("alloc_gap_median", "gap median", ""),
                                ("r_err_rms_degs", "r error rms", " deg/s"),
                                ("beta_max_deg", "beta max", " deg"),
                                ("vx_err_max_kph", "Vx error max", " kph"),
                                ("e_total_kj", "energy", " kJ")):
            x, y = _num(a.get(key)), _num(b.get(key))
            if x is None and y is None:
                continue
            parts.append(f"{name} {_g(x)} vs {_g(y)}{unit}")
        if parts:
            out.append(f"{m}: printed Appendix D (`fixed_point_seed`) vs corrected "
                       f"(`fixed_point`): " + "; ".join(parts) + ".")
    return out + _finding_fixed_point_variants(rows)


#: the fixed-point family (issue 13): Appendix D as printed, corrected, and the variants
FIXED_POINT_FAMILY = ("fixed_point_seed", "fixed_point", "fixed_point_jacobi", "fixed_point_fista",
                      "fixed_point_anderson", "fixed_point_newton")


def _finding_fixed_point_variants(rows: list[dict[str, Any]]) -> list[str]:
    """Which fixed-point-family allocator wins on flops, on time and on gap, per maneuver
    (medians of the per-call figures; gap: the worst call), where two or more ran."""
    out = []
    for m, rs in _by_maneuver(rows).items():
        fam = {str(r["solver"]): r for r in rs if r.get("controller") == "proposed"
               and r.get("solver") in FIXED_POINT_FAMILY}
        if len(fam) < 2:
            continue
        parts = []
        for key, what, fmt in (("alloc_flops_median", "flops", lambda x: f"{x:.0f} median"),
                               ("alloc_compute_ns_median", "compute time",
                                lambda x: f"{x / 1e3:.1f} us median"),
                               ("alloc_gap_max", "gap", lambda x: f"{x:.2g} max")):
            vals = [(x, s) for s, r in fam.items() if (x := _num(r.get(key))) is not None]
            if vals:
                x, s = min(vals)
                parts.append(f"on {what} **{s}** ({fmt(x)})")
        it = [(x, s) for s, r in fam.items() if (x := _num(r.get("alloc_iter_median"))) is not None]
        if it:
            parts.append("median iterations " + ", ".join(f"{s} {x:.0f}" for x, s in sorted(it)))
        if parts:
            out.append(f"{m}: of the fixed-point family ({len(fam)} ran) the winner " +
                       "; ".join(parts) + ".")
    return out


def _finding_beta(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for m, rs in _by_maneuver(rows).items():
        under, over = [], []
        for r in rs:
            if _num(r.get("beta_max_deg")) is None:
                continue
            d = _num(r.get("beta_dev_max_deg"))
            if d is None:
                under.append(row_label(r))
            else:
                over.append(f"{row_label(r)} (+{d:.2f} deg)")
        if under or over:
            txt = f"{m}: beta stayed under Eq 7 with " + (", ".join(under) or "no controller")
            if over:
                txt += "; exceeded with " + ", ".join(over)
            out.append(txt + ".")
    return out


def _count(pairs: list[bool]) -> str:
    return f"{sum(pairs)} of {len(pairs)}"


CAR_KPIS = (("vx_err_max_kph", "Vx error max", "kph", "{:.2f}"),
            ("r_err_rms_degs", "r error rms", "deg/s", "{:.2f}"),
            ("beta_max_deg", "beta max", "deg", "{:.2f}"),
            ("e_total_kj", "energy", "kJ", "{:.0f}"))


def _finding_allocators_on_the_car(rows: list[dict[str, Any]]) -> list[str]:
    """Per maneuver with two or more proposed runs: how the allocators differ in what the
    car did (speed error, yaw tracking, sideslip, energy), not only in time and gap."""
    out = []
    for m, mr in _by_maneuver(rows).items():
        prop = [r for r in mr if r.get("controller") == "proposed" and r.get("solver")]
        if len(prop) < 2:
            continue
        parts = []
        for key, what, unit, fmt in CAR_KPIS:
            vals = [(str(r["solver"]), _num(r.get(key))) for r in prop]
            if any(v is None for _, v in vals):
                continue
            parts.append(f"{what} " + " vs ".join(f"{fmt.format(v)}" for _, v in vals) + f" {unit}")
        if parts:
            out.append(f"{m}: the car with the proposed VSC, by allocator ("
                       + " vs ".join(str(r["solver"]) for r in prop) + "): " + "; ".join(parts) + ".")
    return out


def _finding_hub(rows: list[dict[str, Any]]) -> list[str]:
    """Per maneuver and allocator run on both: the proposed VSC on the four hub motors vs the
    hybrid's two axle motors (issue 17): energy (battery, brake heat), yaw tracking, sideslip."""
    out = []
    keys = (("e_traction_kj", "battery", "kJ", "{:.0f}"), ("e_brake_kj", "brake heat", "kJ", "{:.0f}"),
            ("r_err_rms_degs", "r error rms", "deg/s", "{:.2f}"),
            ("beta_max_deg", "beta max", "deg", "{:.2f}"))
    for m, mr in _by_maneuver(rows).items():
        prop = [r for r in mr if r.get("controller") == "proposed" and r.get("solver")]
        for s in dict.fromkeys(str(r["solver"]) for r in prop):
            hub = [r for r in prop if r["solver"] == s and r.get("powertrain") == "hub"]
            hyb = [r for r in prop if r["solver"] == s and r.get("powertrain") == "hybrid"]
            if not hub or not hyb:
                continue
            parts = []
            for key, what, unit, fmt in keys:
                x, y = _num(hub[0].get(key)), _num(hyb[0].get(key))
                if x is not None and y is not None:
                    parts.append(f"{what} {fmt.format(x)} vs {fmt.format(y)} {unit}")
            if parts:
                out.append(f"{m}: proposed-{s}, four hub motors vs the hybrid's axle motors: "
                           + "; ".join(parts) + ".")
    return out


def findings(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Statements computed from the rows (each a sentence; empty when nothing to say). The
    allocator comparisons are on the seed's hybrid car; the hub car has its own finding."""
    every = _rows(rows)
    rs = [r for r in every if not r.get("variant")]
    hy = [r for r in rs if not (r.get("controller") == "proposed" and r.get("powertrain") == "hub")]
    return (_finding_fastest(hy) + _finding_fixed_point(hy) + _finding_allocators_on_the_car(hy)
            + _finding_hub(rs) + _finding_beta(rs) + variant_findings(_by_maneuver(every)))


# --------------------------------------------------------------------------- outputs

def write_report(out_dir: str | Path, rows: Sequence[Mapping[str, Any]],
                 provenance: str | None = None) -> Path:
    """Write ``<out_dir>/report.md`` atomically; returns its path. ``provenance`` (one line,
    ``experiments.reporting.outputs.provenance_line``) goes under the title."""
    rs = _rows(rows)
    lines = ["# alloc-bench report", ""] + ([provenance, ""] if provenance else []) + [
             f"{len(rs)} run(s). Errors are desired - actual over the KPI window (max of the "
             "magnitude, rms over the window); energy over the window (Eq 8/9, 61/62), "
             "tractive = battery (hybrid) or fuel (conventional). Seed rows are the "
             "dissertation's published tables. '-' = not applicable or never over the limit. "
             "Flops marked '~' are estimates.", "",
             "Desired values: one reference per maneuver for every controller, the nominal "
             "Eq 4/5 yaw rate (fixed k_us) and the driver's desired speed. The proposed VSC's "
             "Section 5.3.2 adaptation (k_us raised while |beta| > Eq 7) changes only its own "
             "internal target (time series column r_des_ctrl), not the one its KPIs are "
             "measured against.", ""]
    srcs = sorted({str(r.get("mu_source") or "true") for r in rs if r.get("controller") == "proposed"})
    if srcs:
        lines += [f"Friction seen by the proposed VSC (mu_source): {', '.join(srcs)} "
                  "(true = the road's; estimated = the Section 3.2.5 estimator, Fig 40).", ""]
    for m, mr in _by_maneuver(rs).items():
        lines += [f"## {m}", "", "### Seed-style KPIs", ""]
        lines += [_md_table(*_seed_style(mr, m)), ""]
        lines += ["### Drivetrain, battery, roll", "", _md_table(*_extra(mr)), ""]
        if _alloc_rows(mr):
            lines += ["### Allocators", "", _md_table(*_alloc_table(mr)), ""]
        ft = fault_table(mr, row_label, _fmt)  # issue 17: a fault maneuver's allocation error
        if ft is not None:
            lines += ["### Under the fault", "", FAULT_NOTE, "", _md_table(*ft), ""]
        vt = variant_table(mr, config_label)  # issue 17: e.g. the roll row's trade-off
        if vt is not None:
            lines += ["### Parameter variants", "", VARIANT_NOTE, "", _md_table(*vt), ""]
    if any(_alloc_rows(mr) for mr in _by_maneuver(rs).values()):
        lines += ["### The allocator columns", ""]
        lines += [f"- **{k}**: {v}." for k, v in ALLOC_COLUMN_DEFS] + [""]
    f = findings(rs)
    lines += ["## Findings", ""]
    lines += [f"- {s}" for s in f] if f else ["- (no comparison possible with these runs)"]
    lines.append("")
    rs = [r for r in rs if not r.get("variant")]  # the seed's claims: the default files
    if any(r.get("maneuver") in ASPHALT for r in rs):
        from experiments.reporting import claims  # the one source of the claim table (README too)

        lines += ["## Seed claims", "",
                  f"The SPEC's claims on the seed's maneuvers (proposed rows: `{claims.EXACT_SOLVER}`; "
                  "criteria as in tests/test_claims.py).", "", claims.markdown(rs)]
    lines += standard_tests_section(out_dir)
    return atomic_write_text(Path(out_dir) / REPORT_NAME, "\n".join(lines))


def standard_tests_section(out_dir: str | Path) -> list[str]:
    """"## Standard tests": every ``<out_dir>/<test>/table.md`` the standard-test runner
    (``alloc-bench test``, experiments/standards/runner.py) wrote, with its figure; [] if none."""
    tables = sorted(Path(out_dir).glob("*/table.md"))
    if not tables:
        return []
    lines = ["## Standard tests", ""]
    for t in tables:
        lines += [t.read_text(encoding="utf-8").rstrip(), ""]
        for png in sorted(t.parent.glob("*.png")):
            lines += [f"![{png.stem}]({png.relative_to(Path(out_dir)).as_posix()})", ""]
    return lines


def format_terminal_tables(rows: Sequence[Mapping[str, Any]], seed: bool = False) -> str:
    """Plain-text tables (per maneuver: seed-style KPIs, then the allocators) and findings."""
    rs = _rows(rows)
    parts = []
    for m, mr in _by_maneuver(rs).items():
        parts.append(f"== {m} ==")
        parts.append(_text_table(*_seed_style(mr, m, with_seed=seed)))
        if _alloc_rows(mr):
            parts.append("")
            parts.append(_text_table(*_alloc_table(mr)))
        parts.append("")
    f = findings(rs)
    if f:
        parts.append("Findings:")
        parts += [f"- {s}" for s in f]
    return "\n".join(parts).rstrip() + "\n"
