"""The measuring tools' records (the grid tool's place-and-route records, the builds'
records), and the fmax a configuration is charted at."""

import glob
import json
import os

from tools.records import current_keys, entries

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


def build_records(results=RESULTS):
    """``(path, record)`` of every whole-design record (``crema_hw.build --record``,
    ``sim.frame --record``, ``tools.unit_cost --record``: a JSON object naming its
    ``command``) under ``results``, by path; the grid tool's list and other files are left
    out."""
    out = []
    for path in sorted(glob.glob(os.path.join(results, "*.json"))):
        with open(path) as f:
            try:
                rec = json.load(f)
            except ValueError:
                continue
        if isinstance(rec, dict) and "command" in rec:
            out.append((path, rec))
    return out


def currency(results=RESULTS, jobs=2, check=True):
    """``{record name: current?}`` for every record under ``results`` (the grid tool's as
    ``grid-ecp5.json[i]``): each record's command elaborated at the checkout with
    ``--plan`` (:mod:`tools.records`; minutes, no synthesis). Without ``check`` every
    record is None (not checked)."""
    items = entries(results)
    if not check:
        return {e.name: None for e in items}
    return {e.name: e.current for e in current_keys(items, jobs)}


def current_mark(value):
    """A table's word for a record's currency (:func:`currency`)."""
    return {True: "yes", False: "stale", None: "not checked"}[value]


def stream_records(results=RESULTS, current=None):
    """The streaming engine's build records (:func:`build_records`) that measured a
    design without shadows and are current (``current``: :func:`currency`, computed if
    not given): the clocks the stream columns may be charted at, fewest slots first. A
    stale record, one of a shadow design (a different engine: two MACs a unit and the
    light's tables) or of three-MAC units (the sweeps model one-MAC units), is no
    stand-in; a record not checked (None) is taken."""
    current = currency(results) if current is None else current
    recs = [dict(rec, record=os.path.basename(path)) for path, rec in build_records(results)
            if rec.get("engine") == "stream" and not rec.get("shadows") and not rec.get("kind")
            and rec.get("macs_per_np", 1) == 1
            and current.get(os.path.basename(path)) is not False and rec.get("fmax_mhz")]
    return sorted(recs, key=lambda r: (r["slots"], r["record"]))


def stream_holding(records, slots, units):
    """The streaming-engine record whose design holds a scene of ``slots`` slots on
    ``units`` ray units: the fewest slots of at least ``slots`` with exactly that many
    units, or None (then the scene has no measured clock: a smaller design's fmax is not
    its speed)."""
    cands = [r for r in records if r["units"] == units and r["slots"] >= slots]
    return min(cands, key=lambda r: r["slots"]) if cands else None
