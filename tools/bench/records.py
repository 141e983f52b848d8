"""The measuring tools' records (the grid tool's place-and-route records, the builds'
records), and the fmax a configuration is charted at."""

import glob
import json
import os
import shlex

RESULTS = os.path.join("docs", "results")

#: The placer of a build record that names none: nextpnr-ecp5's default, which every build
#: used before ``crema_hw.build --placer``.
UNNAMED_PLACER = "heap"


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
    """``(path, record)`` of every build record (``crema_hw.build --record``: a JSON object
    naming its ``netlist``) under ``results``, by path; the grid tool's list and other
    files are left out."""
    out = []
    for path in sorted(glob.glob(os.path.join(results, "*.json"))):
        with open(path) as f:
            try:
                rec = json.load(f)
            except ValueError:
                continue
        if isinstance(rec, dict) and "netlist" in rec:
            out.append((path, rec))
    return out


def command_placer(command):
    """The placer a build ``command`` (a shell line) places with now: its ``--placer X``
    or ``--placer=X``, else the build's default."""
    from crema_hw.build import DEFAULT_PLACER
    words = shlex.split(command or "")
    for i, w in enumerate(words):
        if w == "--placer" and i + 1 < len(words):
            return words[i + 1]
        if w.startswith("--placer="):
            return w.split("=", 1)[1]
    return DEFAULT_PLACER


def placer_changed(rec):
    """True when the build record ``rec`` names another placer than its ``command`` would
    place with now (:func:`command_placer`; a record naming none was placed by
    :data:`UNNAMED_PLACER`). A simulation's record (``sim.frame --record``) or a
    synthesis's (``tools.unit_cost --record``) places nothing: never."""
    if rec.get("kind") in ("simulation", "synthesis"):
        return False
    return (rec.get("nextpnr") or {}).get("placer", UNNAMED_PLACER) \
        != command_placer(rec.get("command"))


def build_record_current(rec, digest=None):
    """True when the build record ``rec`` measured what its command builds now: its
    ``netlist`` is the current digest (``digest``, else
    :func:`crema_hw.provenance.netlist_digest`) and its placer the one its command now
    places with (:func:`placer_changed`). What ``tools.remeasure`` re-runs is the rest."""
    if digest is None:
        from crema_hw.provenance import netlist_digest
        digest = netlist_digest()
    return rec.get("netlist") == digest and not placer_changed(rec)


def stream_records(results=RESULTS):
    """The streaming engine's build records (:func:`build_records`) that measured a
    design without shadows and are current (:func:`build_record_current`: the netlist and
    the placer its command builds now): the clocks the stream columns may be charted at,
    fewest slots first. A record at another netlist or placer, of a shadow design (a
    different engine: two MACs a unit and the light's tables) or of three-MAC units (the
    sweeps model one-MAC units), is no stand-in."""
    from crema_hw.provenance import netlist_digest
    current = netlist_digest()
    recs = [dict(rec, record=os.path.basename(path)) for path, rec in build_records(results)
            if rec.get("engine") == "stream" and not rec.get("shadows")
            and rec.get("macs_per_np", 1) == 1
            and build_record_current(rec, current) and rec.get("fmax_mhz")]
    return sorted(recs, key=lambda r: (r["slots"], r["record"]))


def stream_holding(records, slots, units):
    """The streaming-engine record whose design holds a scene of ``slots`` slots on
    ``units`` ray units: the fewest slots of at least ``slots`` with exactly that many
    units, or None (then the scene has no measured clock: a smaller design's fmax is not
    its speed)."""
    cands = [r for r in records if r["units"] == units and r["slots"] >= slots]
    return min(cands, key=lambda r: r["slots"]) if cands else None
