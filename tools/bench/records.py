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


def fmax_holding(records, macs, config, slots, device="LFE5U-85F"):
    """The placed grid that holds a scene of ``slots`` slots at exactly ``config =
    (coord_bits, dir_bits, compare_bits)`` with ``macs`` MACs per processor: the fewest
    slots of at least ``slots`` (the scene's own size, or the nearest larger one placed),
    or None. No other configuration stands in: a grid of another size or precision is not
    the scene's design."""
    cb, db, cmp_bits = config
    cands = [r for r in placed(records) if r["macs_per_np"] == macs and r["device"] == device
             and (r["coord_bits"], r["dir_bits"], r.get("compare_bits", "exact"))
             == (cb, db, cmp_bits or "exact") and r["slots"] >= slots]
    return min(cands, key=lambda r: r["slots"]) if cands else None
