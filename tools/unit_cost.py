"""Where a ray unit's LUTs go, and what a gigatest would take: ``python -m tools.unit_cost``.

``python -m tools.unit_cost [SCENE ...] [--units N] [--macs 1|3|4] [--out DIR] [--record FILE.json]``
synthesises, for each scene (default: the embedded scene and ``crema_hw/scenes/knot.toml``),
one ray unit of the streaming engine at the scene's own widths
(:class:`crema_hw.gateware.RayUnit`), and its eq. 3 compare alone (the unit's
:class:`~crema_hw.gateware.Selector`, and the :class:`~crema_hw.gateware.ShadowCompare`
of a scene that casts shadows), with the build's own yosys script (``synth_ecp5``, no
place and route). It prints each one's LUTs (a ``CCU2C`` counts two, as nextpnr counts
them), flip-flops and multipliers, the compare's share of the unit, and the arithmetic of
the issue's goal of 10^9 executed ray-triangle tests a second: a unit tests the two
triangles of a slot in :data:`~crema_hw.gateware.rayunit.CLOCKS_PER_SLOT` clocks at most
(five with ``--macs 3``, four with ``--macs 4``, whose compare is the
:class:`~crema_hw.gateware.selector.SerialSelector` in LUTs: :func:`peak_tests_per_clock`,
an upper bound: a tile's swap and drain are not counted),
so the units a gigatest needs at a clock, and their LUTs and multipliers against the
LFE5U-85F's, follow; also with the compare taken out of every unit, the most that sharing
one compare among units could save. From the golden model it counts the compares a frame
needs (a hit meeting a hit already held: :func:`compare_demand`), the bound the die's
multipliers put on the tests with and without a compare on every slot
(:func:`multiplier_bound`), and an estimate of how long a stream would hold for one compare
shared by a group of units (:func:`hold_clocks`; a design not built).

Every figure is yosys's cell count of a unit synthesised alone; a whole design's units
come out within a few per cent of it (the build records' LUTs against their units).
``--record`` (clean checkout only) writes the figures keyed by their build plan
(:mod:`crema_hw.plan`); ``--plan`` prints that key; ``--out`` keeps the RTLIL and yosys logs (default: a temporary folder).
"""

import argparse
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time

import numpy as np
from amaranth.back import rtlil

import crema_hw
from crema_hw.errors import CremaError, check_outputs, progress, run_cli
from crema_hw.flow import (DEVICE_RESOURCES, DIE_LUTS, YOSYS_AFTER_READ, synth_cells,
                           synth_estimate, tool_path)
from crema_hw.gateware import RayUnit, Selector
from crema_hw.gateware.rayunit import CLOCKS_PER_SLOT, clocks_per_slot, unit_widths
from crema_hw.gateware.selector import SerialSelector, ShadowCompare, plan_limbs
from crema_hw.gateware.streamtiming import queue_timing
from crema_hw.model import ray_directions
from crema_hw.model.nano import edge_volumes, frame_setup, nano_processor
from crema_hw.model.stream import tile_directions
from crema_hw.plan import clean_commit, plan_key, tool_versions, write_record
from crema_hw.resources import unit_luts, unit_multipliers
from crema_hw.scene import load_scene
from crema_hw.spec import slot_folds
from crema_hw.design import design_for_scene

__all__ = ["main", "measure_scene", "compare_demand", "hold_clocks", "multiplier_bound",
           "peak_tests_per_clock", "gigatest", "GOAL_TESTS_PER_S", "GOAL_MHZ"]

#: The issue's goal: executed ray-triangle tests a second.
GOAL_TESTS_PER_S = 1e9

#: The ray clock the goal's arithmetic is worked at (the build's ``--ray-mhz`` default).
GOAL_MHZ = 75.0

#: The die the arithmetic is against.
VARIANT = "85F"

DEFAULT_SCENES = (None, "crema_hw/scenes/knot.toml")


def _default_path(path):
    """A default scene as named (from the checkout's root), else the installed copy."""
    if path is None or os.path.exists(path):
        return path
    return os.path.join(os.path.dirname(crema_hw.__file__), os.path.relpath(path, "crema_hw"))


def peak_tests_per_clock(macs=1):
    """Ray-triangle tests a ray unit with ``macs`` MACs executes a clock at most: two
    triangles a slot, one slot every :func:`~crema_hw.gateware.rayunit.clocks_per_slot`
    clocks (15 with one MAC, 5 with three)."""
    return 2 / clocks_per_slot(macs)


def gigatest(unit, compare, mhz=GOAL_MHZ, goal=GOAL_TESTS_PER_S, variant=VARIANT, macs=1):
    """What ``goal`` tests a second at ``mhz`` takes in units of ``unit`` cost (a dict of
    ``lut``, ``dsp``) with ``macs`` MACs a unit, with and without each unit's ``compare``:
    the units, their LUTs and multipliers, and the die's (the units alone; the rest of a
    design comes on top)."""
    units = math.ceil(goal / (mhz * 1e6 * peak_tests_per_clock(macs)))
    return {"mhz": mhz, "tests_per_s": goal, "units": units,
            "unit_luts": units * unit["lut"], "unit_multipliers": units * unit["dsp"],
            "luts_without_compare": units * (unit["lut"] - compare["lut"]),
            "multipliers_without_compare": units * (unit["dsp"] - compare["dsp"]),
            "die_luts": DIE_LUTS[variant], "die_multipliers": DEVICE_RESOURCES[variant]["dsp"]}


def compare_demand(design):
    """How often a unit's eq. 3 compare is needed, in the golden model's stream order
    (:func:`crema_hw.model.stream.trace_stream`'s, the design's cull at the ROM's
    eye, the primary pass): of the ray-slot pairs a frame streams, those with a candidate
    (a hit) and those whose candidate meets a running nearest hit already held (only these
    need the products; a first hit is simply kept). A counterpart of the shared compare's
    load, not of any gateware."""
    qs = design.qscene
    w = design.config.widths
    slots, ids = qs.slots, np.asarray(qs.slot_ids, np.int64)
    e, a = frame_setup(slots, qs.eye)
    fold = slot_folds(slots)
    dirs = tile_directions(ray_directions(qs.rays)[design.tile_order], design.units)
    masks = design.masks
    pairs = hits = compares = 0
    limbs = plan_limbs(w.a, w.b, CLOCKS_PER_SLOT)
    steps = limbs.steps                         # the unit's Selector.steps
    groups = {g: 0 for g in SHARING if g <= design.units}
    for t in range(dirs.shape[0]):
        keep = (np.ones(len(slots), bool) if masks is None
                else np.repeat(masks[t], design.cluster)[:len(slots)])
        sel = np.flatnonzero(keep)
        if len(sel) == 0:
            continue
        v = nano_processor(edge_volumes(e[sel], dirs[t]), a[sel], ids[sel], fold[sel]).valid
        held = np.cumsum(v, axis=1) - v
        pairs += v.size
        hits += int(v.sum())
        need = v & (held > 0)
        compares += int(need.sum())
        for g in groups:
            per_group = need.reshape(design.units // g, g, -1).sum(axis=1)
            groups[g] += sum(hold_clocks(r, steps) for r in per_group)
    return {"ray_slot_pairs": int(pairs), "candidates": hits, "compares": compares,
            "compare_share": round(compares / max(1, pairs), 6),
            "hold_estimate": {f"{g} units a compare": {
                "clocks": int(c), "share_of_frame": round(c / design.frame_clocks, 4)}
                for g, c in groups.items()}}


#: Units sharing one compare in the hold estimate of :func:`compare_demand`.
SHARING = (4, 16, 32)


def hold_clocks(requests, steps, period=None):
    """Clocks a stream would hold its next slot for one compare shared by a group of units,
    ``requests[k]`` of them at slot ``k``, each taking ``steps`` clocks of the compare's
    multiplier: the compare's backlog, less a slot's ``period`` each slot; while it is more
    than a period (the requests left would meet the next slot's), the stream holds, and the
    compare works the excess off. An estimate of a design not built, not a twin."""
    period = CLOCKS_PER_SLOT if period is None else period
    backlog = hold = 0
    last = 0
    for k in (int(i) for i in (requests > 0).nonzero()[0]):
        backlog = max(0, backlog - period * (k - last)) + steps * int(requests[k])
        last = k
        if backlog > period:
            hold += backlog - period
            backlog = period
    return hold


def multiplier_bound(compare_share, compare_steps, mhz=GOAL_MHZ, variant=VARIANT):
    """Tests a second the die's multipliers could execute at most, every one busy every
    clock: a slot's two tests take the fifteen products of eq. 1 and, on
    ``compare_share`` of the slots, the ``compare_steps`` limb products of eq. 3."""
    per_slot = CLOCKS_PER_SLOT + compare_steps * compare_share
    return DEVICE_RESOURCES[variant]["dsp"] * 2 / per_slot * mhz * 1e6


def _synthesise(component, name, work, parts, run=True):
    """yosys's cell counts (:func:`crema_hw.flow.synth_estimate`) of ``component`` alone,
    through the build's script: read, :data:`crema_hw.flow.YOSYS_AFTER_READ`,
    ``synth_ecp5``. What yosys reads goes into ``parts`` (the build plan); without
    ``run`` nothing else is done (None)."""
    parts[f"{name}.il"] = rtlil.convert(component, name=name)
    parts[f"{name}.ys"] = f"read_rtlil {name}.il\n{YOSYS_AFTER_READ}\nsynth_ecp5 -top {name}\n"
    if not run:
        return None
    for suffix in (".il", ".ys"):
        with open(os.path.join(work, name + suffix), "w") as f:
            f.write(parts[name + suffix])
    r = subprocess.run([tool_path("yosys"), "-q", "-l", f"{name}.rpt", f"{name}.ys"],
                       cwd=work, capture_output=True, text=True)
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
        raise CremaError(f"yosys failed on {name}: {tail[0]}")
    cells = synth_cells(os.path.join(work, f"{name}.rpt"))
    est = synth_estimate(cells)
    return {"lut": est["lut"], "ff": est["ff"], "dsp": est["dsp"],
            "cells": {k: v for k, v in sorted(cells.items()) if not k.startswith("$")}}


def measure_scene(scene, work, units=None, macs=1, parts=None, facts=None, run=True):
    """Synthesise one ray unit of ``scene``'s streaming design (``units`` ray units, else
    the scene's own; ``macs`` MACs a unit) and its compare alone; returns the figures as
    a dict. What yosys reads goes into ``parts`` and the design's facts into ``facts``
    (dicts, if given: the record's key is made of both); without ``run`` nothing is
    synthesised (None)."""
    parts = {} if parts is None else parts
    design = design_for_scene(load_scene(scene), engine="stream", units=units, macs=macs)
    if facts is not None:
        facts[scene or "embedded default"] = design.facts()
    w, sw = design.config.widths, design.shadow
    uw = unit_widths(w, sw)
    tag = "default" if scene is None else os.path.splitext(os.path.basename(scene))[0]
    if macs == 1:
        ray_unit = RayUnit(w, 0, design.units, 16, sw)
    else:
        tag += f"_{macs}mac"
        timing = queue_timing(w, design.units, design.cluster, macs=macs)
        ray_unit = RayUnit(w, 0, design.units, 16, macs=macs, hold_level=timing.hold_level)
    unit = _synthesise(ray_unit, f"unit_{tag}", work, parts, run)
    # the unit's compare: eq. 3 on a multiplier, or (four MACs) in LUTs; the multiplier
    # compare's limb products are what the bounds below count either way
    steps = plan_limbs(w.a, w.b, CLOCKS_PER_SLOT).steps
    compare = _synthesise(SerialSelector(w.a, w.b, w.id) if macs == 4
                          else Selector(w.a, w.b, w.id, cycles=CLOCKS_PER_SLOT),
                          f"selector_{tag}", work, parts, run)
    if sw is not None:
        shadow = _synthesise(ShadowCompare(uw.a, w.b, uw.b, cycles=CLOCKS_PER_SLOT),
                             f"shadow_compare_{tag}", work, parts, run)
    if not run:
        return None
    if sw is not None:
        compare = {k: compare[k] + shadow[k] for k in ("lut", "ff", "dsp")}
    progress(f"[unit cost] {tag}: counting the compares a frame needs (golden model)")
    demand = compare_demand(design)
    estimate = unit_luts(design)
    return {"scene": scene or "embedded default",
            "scene_triangles": int(design.qscene.n_used), "units": design.units,
            "macs": macs, "peak_tests_per_clock": round(peak_tests_per_clock(macs), 6),
            "shadows": sw is not None, "denominator_bits": uw.b,
            "unit": unit, "compare": {k: compare[k] for k in ("lut", "ff", "dsp")},
            "compare_lut_share": round(compare["lut"] / unit["lut"], 3),
            "fit_estimate_lut": estimate, "fit_estimate_multipliers": unit_multipliers(design),
            "gigatest": gigatest(unit, compare, macs=macs),
            "compare_steps": steps, "compare_demand": demand,
            "multiplier_bound_tests_per_s": {
                "every_slot": round(multiplier_bound(1.0, steps)),
                "held_hits_only": round(multiplier_bound(demand["compare_share"], steps))}}


def summary(row):
    u, c, g = row["unit"], row["compare"], row["gigatest"]
    return "\n".join([
        f"{row['scene']} ({row['scene_triangles']} triangles, {row['units']} units of "
        f"{row.get('macs', 1)} MAC{'s' * (row.get('macs', 1) != 1)}"
        f"{', shadows' if row['shadows'] else ''}; denominators of "
        f"{row['denominator_bits']} bits):",
        f"  one ray unit: {u['lut']:,} LUTs, {u['ff']:,} flip-flops, {u['dsp']} multipliers "
        f"(the fit estimate: {row['fit_estimate_lut']:,} LUTs, "
        f"{row['fit_estimate_multipliers']} multipliers)",
        f"  its eq. 3 compare: {c['lut']:,} LUTs, {c['dsp']} multiplier{'s' * (c['dsp'] != 1)} "
        f"({row['compare_lut_share']:.0%} of the unit's LUTs)",
        f"  1e9 tests/s at {g['mhz']:g} MHz (modeled peak): {g['units']} units, "
        f"{g['unit_luts']:,} LUTs and {g['unit_multipliers']} multipliers in units alone "
        f"({g['luts_without_compare']:,} and {g['multipliers_without_compare']} without "
        f"their compares); the {VARIANT} has {g['die_luts']:,} and {g['die_multipliers']}",
        f"  compares a frame needs: {row['compare_demand']['compares']:,} of "
        f"{row['compare_demand']['ray_slot_pairs']:,} ray-slot pairs "
        f"({row['compare_demand']['compare_share']:.2%}; {row['compare_demand']['candidates']:,}"
        f" with a hit)",
        "  the stream held for a compare shared by a group of units (an estimate): "
        + ", ".join(f"{k}: {v['clocks']:,} clocks ({v['share_of_frame']:.1%} of the frame)"
                    for k, v in row["compare_demand"]["hold_estimate"].items()),
        f"  the {VARIANT}'s multipliers, all busy every clock, at {g['mhz']:g} MHz: "
        f"{row['multiplier_bound_tests_per_s']['every_slot'] / 1e9:.2f} G tests/s comparing "
        f"every slot, {row['multiplier_bound_tests_per_s']['held_hits_only'] / 1e9:.2f} G "
        f"comparing only those",
    ])


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m tools.unit_cost",
                                description=__doc__.splitlines()[0])
    p.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="scene TOML or mesh files (default: the embedded scene and "
                        "crema_hw/scenes/knot.toml)")
    p.add_argument("--units", type=int,
                   help="ray units of each design (a power of two; default: each scene's)")
    p.add_argument("--macs", type=int, choices=(1, 3, 4), default=1,
                   help="MACs per ray unit: 1 (a slot in 15 clocks) or 3 (in 5; no "
                        "shadows) (default 1)")
    p.add_argument("--out", help="folder for the RTLIL and yosys logs (default: temporary)")
    p.add_argument("--record", metavar="FILE.json",
                   help="write the figures, keyed by their build plan and naming the "
                        "commit, to this record (only from a clean checkout)")
    p.add_argument("--plan", action="store_true",
                   help="print the build plan's key (what a record of this command is keyed "
                        "by) and stop: elaboration only, no synthesis")
    args = p.parse_args(argv)
    if not args.plan:
        check_outputs(("--record", args.record, (".json",)))
    if args.out is not None and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise CremaError(f"--out {args.out}: is a file, not a folder")
    scenes = args.scenes or [_default_path(p) for p in DEFAULT_SCENES]
    if args.plan:
        parts, facts = {}, {}
        for scene in scenes:
            measure_scene(scene, None, args.units, args.macs, parts, facts, run=False)
        print(plan_key(parts, facts))
        return 0
    measured = clean_commit("--record") if args.record is not None else None
    t0 = time.perf_counter()
    rows, parts, facts = [], {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        work = args.out or tmp
        os.makedirs(work, exist_ok=True)
        for scene in scenes:
            progress(f"[unit cost] {scene or 'embedded default'}: synthesising a ray unit "
                     "and its compare")
            rows.append(measure_scene(scene, work, args.units, args.macs, parts, facts))
            print(summary(rows[-1]))
    if args.record is not None:
        words = list(argv if argv is not None else sys.argv[1:])
        rec = {"kind": "synthesis", "what": "one ray unit and its eq. 3 compare, each "
               "synthesised alone by yosys (synth_ecp5), no place and route",
               "command": "python -m tools.unit_cost " + " ".join(shlex.quote(x) for x in words),
               "plan": plan_key(parts, facts), "commit": measured, "tools": tool_versions(),
               "peak_tests_per_clock_per_unit": round(peak_tests_per_clock(args.macs), 6),
               "scenes": rows, "times_s": {"total": round(time.perf_counter() - t0, 1)}}
        write_record(args.record, rec, indent=1)
        print(f"record: {args.record}")
    return 0


if __name__ == "__main__":
    run_cli(main)
