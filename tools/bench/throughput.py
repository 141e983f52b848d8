"""Executed ray-triangle tests a second against area: the recorded builds and grids beside
the issue's goal of 10^9, and what the ray unit's measured cost says of reaching it."""

import json
import os

from crema_hw.flow import met_mhz

from .records import RESULTS, current_mark, placed

__all__ = ["throughput_rows", "unit_line", "load_unit_cost", "GOAL"]

#: The goal: executed ray-triangle tests a second (modeled).
GOAL = 1e9


def throughput_rows(builds, grids, current=None):
    """One row per measured design: the whole-design build records (``(path, record)``,
    their modeled tests/s at the clock they met, and at fmax) and the placed grids of the
    grid tool (the grid alone; every slot tests its two triangles a ray: ``2 * slots`` a
    ray at the clock it met over the clocks per ray). ``current``: which records are
    current (:func:`~tools.bench.records.currency`; None: not marked). A build's tests
    count only those against the scene's triangles (padding apart, ``padding_tests_per_s``)."""
    rows = []
    for path, r in builds:
        if not r.get("tests_per_s") or r.get("kind"):
            continue
        u = r["utilisation"]
        rows.append({
            "design": os.path.basename(path), "engine": r.get("engine", "grid"),
            "units": r.get("units") or None, "macs": r.get("macs_per_np", 1),
            "slots": r["slots"], "triangles": r["triangles"], "shadows": bool(r.get("shadows")),
            "lut": u["lut"]["used"], "dsp": u["dsp"]["used"],
            "clock_mhz": round(r["target_mhz"], 1) if r.get("timing_met") else r["fmax_mhz"],
            "fmax_mhz": r["fmax_mhz"], "tests_per_s": r["tests_per_s"],
            "tests_per_s_at_fmax": round(r["tests_per_s"] * r["fmax_mhz"] / r["target_mhz"]),
            "padding_tests_per_s": r.get("padding_tests_per_s"),
            "current": "" if current is None else
            current_mark(current.get(os.path.basename(path))),
        })
    for i, r in enumerate(grids):
        if r.get("device") != "LFE5U-85F" or r not in placed([r]):
            continue
        t = round(2 * r["slots"] * met_mhz(r) * 1e6 / r["clocks_per_ray"])
        rows.append({
            "design": f"grid {r['slots']} slots, {r['macs_per_np']} MAC"
                      f"{'s' if r['macs_per_np'] > 1 else ''}, {r['coord_bits']}-bit"
                      + ("" if r.get("compare_bits", "exact") == "exact"
                         else f", compare {r['compare_bits']} bits"),
            "engine": "grid (alone)", "units": None, "macs": r["macs_per_np"],
            "slots": r["slots"],
            "triangles": r["triangles"], "shadows": False, "lut": r["lut"], "dsp": r["dsp"],
            "clock_mhz": met_mhz(r), "fmax_mhz": r["fmax_mhz"], "tests_per_s": t,
            "tests_per_s_at_fmax": round(2 * r["slots"] * r["fmax_mhz"] * 1e6
                                         / r["clocks_per_ray"]),
            "current": "" if current is None else
            current_mark(current.get(f"grid-ecp5.json[{i}]")),
        })
    return sorted(rows, key=lambda r: (r["engine"], r["lut"]))


def unit_line(rows, scene_triangles=1152, macs=1):
    """The straight line through the streaming builds of one scene that differ only in
    their units (the knot's, by default, with ``macs`` MACs a unit): ``(luts_per_unit,
    luts_fixed, tests_per_unit, rows)``, tests a second per unit at the met clock; None
    with fewer than two."""
    same = sorted((r for r in rows if r["engine"] == "stream" and not r["shadows"]
                   and r["triangles"] == scene_triangles and r["current"] != "stale"
                   and r["units"] and r.get("macs", 1) == macs), key=lambda r: r["units"])
    by_units = {r["units"]: r for r in same}
    if len(by_units) < 2:
        return None
    lo, hi = by_units[min(by_units)], by_units[max(by_units)]
    per_unit = (hi["lut"] - lo["lut"]) / (hi["units"] - lo["units"])
    fixed = lo["lut"] - per_unit * lo["units"]
    tests = (hi["tests_per_s"] - lo["tests_per_s"]) / (hi["units"] - lo["units"])
    return per_unit, fixed, tests, [lo, hi]


def load_unit_cost(results=RESULTS):
    """The record of ``tools.unit_cost --record`` (``unit-cost.json``), or None."""
    path = os.path.join(results, "unit-cost.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)
