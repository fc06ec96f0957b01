"""The seed's claims (SPEC "What the seed's tables claim") evaluated on a results folder.

One source for every place that states them: the report's "Seed claims" section, the README's
claim table (between the ``claims:begin``/``claims:end`` markers, rewritten by
``python -m experiments.reporting.claims RESULTS --readme README.md``) and, with the same criteria,
``tests/test_claims.py``. Only the seed's own maneuvers count (the four asphalt ones, and snow
for claim 5); the proposed rows come from the exact allocator (``active_set``), as in
``experiments/reporting/reproduction.py``.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from experiments.reporting.reproduction import EXACT_SOLVER, load_summary
from experiments.sim.kpis import shaft_yield_mpa

ASPHALT = ("lane_change_dry", "lane_change_wet", "j_turn_dry", "j_turn_wet")
LANE_CHANGES = ("lane_change_dry", "lane_change_wet")
SNOW = ("lane_change_snow", "j_turn_snow")
BEGIN, END = "<!-- claims:begin -->", "<!-- claims:end -->"

Row = Mapping[str, Any]


def _num(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return None if v != v else v


def _pick(rows: Sequence[Row], m: str, c: str, pt: str, solver: str | None = None) -> Row | None:
    for r in rows:
        if (r.get("maneuver") == m and r.get("controller") == c and r.get("powertrain") == pt
                and (solver is None or (r.get("solver") or "") == solver)):
            return r
    return None


def _v(r: Row | None, key: str) -> float | None:
    return None if r is None else _num(r.get(key))


def _verdict(ok: Sequence[bool]) -> str:
    if not ok:
        return "no runs"
    return "holds" if all(ok) else ("does not hold" if not any(ok) else f"holds on {sum(ok)} of {len(ok)}")


def _short(m: str) -> str:
    return m.replace("lane_change", "LC").replace("j_turn", "JT").replace("_", " ")


def evaluate(rows: Sequence[Row], solver: str = EXACT_SOLVER) -> list[tuple[str, str]]:
    """``[(claim, what our results show)]``, one row per claim of the SPEC."""
    out: list[tuple[str, str]] = []
    # 1: without VSC beta exceeds Eq 7 on the asphalt maneuvers
    ok, notes = [], []
    for m in ASPHALT:
        r = _pick(rows, m, "none", "hybrid")
        if r is None:
            continue
        dev = _v(r, "beta_dev_max_deg")
        ok.append(dev is not None and dev > 0)
        if not ok[-1]:
            notes.append(f"not {_short(m)} (beta max {_v(r, 'beta_max_deg') or 0:.1f} deg)")
    out.append(("1. without VSC beta exceeds Eq 7 on asphalt",
                _verdict(ok) + (": " + ", ".join(notes) if notes else "")))
    # 2: Fuzzy1 lower r error rms than Fuzzy2, Fuzzy2 lower beta max
    r_ok, b_ok, nums = [], [], []
    for m in ASPHALT:
        f1, f2 = _pick(rows, m, "fuzzy1", "conventional"), _pick(rows, m, "fuzzy2", "conventional")
        a1, a2, b1, b2 = (_v(f1, "r_err_rms_degs"), _v(f2, "r_err_rms_degs"),
                          _v(f1, "beta_max_deg"), _v(f2, "beta_max_deg"))
        if None in (a1, a2, b1, b2):
            continue
        r_ok.append(a1 < a2)
        b_ok.append(b1 > b2)
        nums.append(f"{_short(m)} {a1:.2f}/{a2:.2f}")
    out.append(("2. Fuzzy1 tracks yaw better (r rms), Fuzzy2 keeps beta lower",
                f"yaw {_verdict(r_ok)}, beta {_verdict(b_ok)} (r rms F1/F2 deg/s: {', '.join(nums)})"))
    # 3: hybrid stock cuts the lane-change speed error several-fold, less energy
    ratios, e_ok = [], []
    for m in ASPHALT:
        h, c = _pick(rows, m, "stock", "hybrid"), _pick(rows, m, "stock", "conventional")
        vh, vc, eh, ec = _v(h, "vx_err_max_kph"), _v(c, "vx_err_max_kph"), _v(h, "e_total_kj"), _v(c, "e_total_kj")
        if m in LANE_CHANGES and vh and vc is not None:
            ratios.append((m, vc / vh))
        if eh is not None and ec is not None:
            e_ok.append(eh < ec)
    several = [x >= 3.0 for _, x in ratios]
    out.append(("3. hybrid stock cuts the lane-change speed error several-fold, less energy",
                f"speed error cut {', '.join(f'{_short(m)} {x:.1f}x' for m, x in ratios)} "
                f"(several-fold: {_verdict(several)}); less energy: {_verdict(e_ok)}"))
    # 4: proposed vs stock conventional: speed error far below, comparable yaw and beta, less energy
    v_ok, y_ok, b_ok, e_ok, ynotes = [], [], [], [], []
    for m in ASPHALT:
        p, s = _pick(rows, m, "proposed", "hybrid", solver), _pick(rows, m, "stock", "conventional")
        if p is None or s is None:
            continue
        vp, vs = _v(p, "vx_err_max_kph"), _v(s, "vx_err_max_kph")
        if m in LANE_CHANGES and vp is not None and vs is not None:
            v_ok.append(vp < 0.5 * vs or vp < 1.5)
        rp, rs = _v(p, "r_err_rms_degs"), _v(s, "r_err_rms_degs")
        if rp is not None and rs is not None:
            y_ok.append(rp < rs + 1.0)
            if not y_ok[-1]:
                ynotes.append(f"not {_short(m)}: {rp:.1f} vs {rs:.1f} deg/s")
        bp, bs = _v(p, "beta_max_deg"), _v(s, "beta_max_deg")
        if bp is not None and bs is not None:
            b_ok.append(bp < bs + 1.0)
        ep, es = _v(p, "e_total_kj"), _v(s, "e_total_kj")
        if ep is not None and es is not None:
            e_ok.append(ep < es)
    out.append((f"4. proposed ({solver}) vs stock: lane-change speed error far below, comparable yaw "
                "and beta, less energy",
                f"speed {_verdict(v_ok)}; yaw {_verdict(y_ok)}" + (f" ({'; '.join(ynotes)})" if ynotes else "")
                + f"; beta {_verdict(b_ok)}; energy {_verdict(e_ok)}"))
    # 5: allocated slips inside the bound; snow below 1 %
    viol, snow = [], []
    for m in ASPHALT + SNOW:
        p = _pick(rows, m, "proposed", "hybrid", solver)
        if p is None:
            continue
        av, sv = _v(p, "alloc_viol_max"), _v(p, "slip_bound_viol_max")
        viol.append((av is None or av <= 1e-9) and (sv is None or sv < 0.05))
        if m in SNOW and _v(p, "slip_max") is not None:
            snow.append(_v(p, "slip_max") or 0.0)
    out.append(("5. slips inside the allocation bound; on snow below 1%",
                f"bound {_verdict(viol)}; snow peak slip "
                + (f"{100 * max(snow):.1f}% ({'holds' if max(snow) < 0.01 else 'does not hold'})"
                   if snow else "no runs")))
    # 6: twist, stress, battery current (proposed, asphalt)
    prop = [p for m in ASPHALT if (p := _pick(rows, m, "proposed", "hybrid", solver)) is not None]
    tw = [x for p in prop if (x := _v(p, "twist_max_deg")) is not None]
    st = [x for p in prop if (x := _v(p, "shaft_stress_max_mpa")) is not None]
    ih = [x for p in prop if (x := _v(p, "i_batt_max_a")) is not None]
    il = [x for p in prop if (x := _v(p, "i_batt_min_a")) is not None]
    if tw and st and ih and il:
        ymp = shaft_yield_mpa()
        ok6 = [max(tw) < 0.5, max(st) < ymp, max(ih) <= 600 * 1.05 and min(il) >= -300 * 1.05]
        out.append((f"6. twist < 0.5 deg, stress < {ymp:g} MPa, battery within ~600/300 A",
                    f"{_verdict(ok6)} ({max(tw):.2f} deg, {max(st):.0f} MPa, {max(ih):.0f}/{min(il):.0f} A)"))
    # 7: roll a few degrees, below the Eq 116 threshold
    ph = [(x, _v(p, "rollover_margin")) for p in prop if (x := _v(p, "phi_max_deg")) is not None]
    if ph:
        ok7 = [x < 8.0 and (mg is None or mg > 0) for x, mg in ph]
        margins = [mg for _, mg in ph if mg is not None]
        out.append(("7. roll a few degrees, below the Eq 116 threshold",
                    f"{_verdict(ok7)} (roll max {max(x for x, _ in ph):.1f} deg"
                    + (f", smallest margin {min(margins):.2f}" if margins else "") + ")"))
    return out


def markdown(rows: Sequence[Row], solver: str = EXACT_SOLVER) -> str:
    """The claim table as markdown (what the report and the README show)."""
    lines = ["| claim (SPEC) | ours |", "| --- | --- |"]
    lines += [f"| {c} | {w} |" for c, w in evaluate(rows, solver)]
    return "\n".join(lines) + "\n"


def rewrite_block(text: str, table: str) -> str:
    """``text`` with the part between the claim markers replaced by ``table``."""
    pat = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pat.search(text):
        raise ValueError(f"no {BEGIN} ... {END} block")
    return pat.sub(lambda _: f"{BEGIN}\n{table}{END}", text)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or (len(argv) == 3 and argv[1] != "--readme") or len(argv) not in (1, 3):
        print("usage: python -m experiments.reporting.claims RESULTS_DIR [--readme README.md]", file=sys.stderr)
        return 2
    try:
        table = markdown(load_summary(Path(argv[0])))
    except OSError as e:
        print(f"claims: cannot read {argv[0]}: {e.strerror or e}", file=sys.stderr)
        return 2
    if len(argv) == 3:
        p = Path(argv[2])
        try:
            new = rewrite_block(p.read_text(encoding="utf-8"), table)
        except (OSError, ValueError) as e:
            print(f"claims: {p}: {e}", file=sys.stderr)
            return 2
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(new, encoding="utf-8")
        tmp.replace(p)
    else:
        print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
