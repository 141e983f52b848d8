"""The grid tool's place-and-route records, and the fmax a configuration is charted at."""

import json
import os

RESULTS = os.path.join("docs", "results")


def load_records():
    path = os.path.join(RESULTS, "grid-ecp5.json")
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return json.load(f)


def placed(records):
    """Records of grids that were placed and routed and fit their device."""
    return [r for r in records if r.get("fits", True) and r.get("fmax_mhz")]


def fmax_for(records, macs, widths_b, device="LFE5U-85F", config=None, slots=None):
    """The measured fmax for a configuration ``config = (coord_bits, dir_bits,
    compare_bits)``: a grid placed at exactly that configuration when there is one (with
    ``slots`` slots if measured, else the most), else the closest (same MACs per
    processor, nearest datapath width, exact compare preferred).
    Returns ``(fmax, record, exact)`` or ``(None, None, False)``."""
    cands = [r for r in placed(records) if r["macs_per_np"] == macs and r["device"] == device]
    if not cands:
        return None, None, False
    if config is not None:
        cb, db, cmp_bits = config
        same = [r for r in cands if (r["coord_bits"], r["dir_bits"],
                                     r.get("compare_bits", "exact")) == (cb, db, cmp_bits or "exact")]
        if same:
            r = max(same, key=lambda r: (r["slots"] == slots, r["slots"]))
            return r["fmax_mhz"], r, True
    r = min(cands, key=lambda r: (abs(r["widths"]["b"] - widths_b),
                                  r.get("compare_bits", "exact") != "exact", -r["slots"]))
    return r["fmax_mhz"], r, False

