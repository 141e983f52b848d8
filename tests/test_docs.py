"""The documents say what the code and the records say: the README's build figures are the
recorded reports' (the tool writes the record, the README quotes it), and the ROM format
page lists the header the writer writes."""

import json
import os
import re

from decimal import ROUND_HALF_UP, Decimal

import pytest

from crema_hw.rom import HEADER_FIELDS, VERSION

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _text(rel):
    with open(os.path.join(ROOT, rel)) as f:
        return f.read()


def _one_decimal(x):
    """``x`` to one decimal as a reader rounds it (30.15 -> 30.2)."""
    return str(Decimal(str(x)).quantize(Decimal("0.1"), rounding=ROUND_HALF_UP))


def _whole(x):
    """``x`` to a whole number as a reader rounds it (948.5 -> 949)."""
    return str(Decimal(str(x)).quantize(Decimal("1"), rounding=ROUND_HALF_UP))


def _bullet(readme, record):
    """The README's bullet that quotes ``record``, whitespace folded."""
    for item in re.split(r"\n(?=\* )", readme):
        folded = " ".join(item.split())
        if item.startswith("* ") and f"--record {record}" in folded:
            return folded
    raise AssertionError(f"no README bullet quotes {record}")


@pytest.mark.parametrize("record", ["docs/results/default-build.json",
                                    "docs/results/stream-1152.json",
                                    "docs/results/stream-4000.json",
                                    "docs/results/capacity-1536.json",
                                    "docs/results/shadow-build.json",
                                    "docs/results/stream-1152-u32.json",
                                    "docs/results/stream-1152-u16m3.json",
                                    "docs/results/stream-1152-u32m3.json",
                                    "docs/results/stream-1152-u32m4.json"])
def test_readme_quotes_the_recorded_build(record):
    """Every figure the README gives for a recorded build is the record's: the commit,
    the LUTs, multipliers and block RAMs, the clocks, the frame's clocks and the modeled
    frame rate."""
    with open(os.path.join(ROOT, record)) as f:
        rec = json.load(f)
    text = _bullet(_text("README.md"), record)
    u = rec["utilisation"]
    want = [f"commit {rec['commit']}", f"{u['lut']['used']:,} LUTs",
            f"{u['dsp']['used']} of {u['dsp']['available']} multipliers",
            f"{u['ebr']['used']} of {u['ebr']['available']} block RAMs",
            f"fmax {rec['fmax_mhz']:.1f} MHz", f"{rec['frame_clocks']:,} clocks a frame",
            f"{_one_decimal(rec['fps'])} frames/s"]
    if rec.get("frame_clocks_without_shadows") and rec.get("shadows"):
        want.append(f"{rec['frame_clocks_without_shadows']:,} without")
    for w in want:
        assert w in text, (record, w)
    assert "modeled" in text


def test_readme_first_steps_quote_the_default_builds_time():
    """The first steps give the default build's synthesis and place-and-route seconds from
    its record."""
    with open(os.path.join(ROOT, "docs/results/default-build.json")) as f:
        t = json.load(f)["times_s"]
    first = " ".join(_text("README.md").split("## Other commands")[0].split())
    assert (f"the record's {_whole(t['synth'])} s of synthesis and {_whole(t['pnr'])} s of "
            "place and route") in first


def test_readme_quotes_the_unit_cost_record():
    """The README's tests-per-second figures are the unit-cost record's (the knot's unit,
    its compare, the compare demand and the multiplier bounds) and the 32-unit build's."""
    with open(os.path.join(ROOT, "docs/results/unit-cost.json")) as f:
        rec = json.load(f)
    text = " ".join(_text("README.md").split())
    assert "python -m tools.unit_cost" in text and "docs/results/unit-cost.json" in text
    knot = next(r for r in rec["scenes"] if r["scene"].endswith("knot.toml"))
    default = next(r for r in rec["scenes"] if r["scene"] == "embedded default")
    bounds = knot["multiplier_bound_tests_per_s"]
    for want in (f"{knot['unit']['lut']:,} LUTs and {knot['unit']['dsp']} multipliers",
                 f"the compare {knot['compare']['lut']:,} LUTs",
                 f"{knot['compare_demand']['compare_share']:.2%} of its ray-slot pairs",
                 f"{default['compare_demand']['compare_share']:.2%} for the default scene",
                 f"bounds the tests at {bounds['every_slot'] / 1e9:.2f} G",
                 f"those pairs only at {bounds['held_hits_only'] / 1e9:.2f} G",
                 f"all 16 of the knot's units would hold the stream for about "
                 f"{knot['compare_demand']['hold_estimate']['16 units a compare']['share_of_frame']:.1%}"
                 f" of the frame ("
                 f"{knot['compare_demand']['hold_estimate']['4 units a compare']['share_of_frame']:.1%}"
                 " with one compare per 4 units)"):
        assert want in text, want


@pytest.mark.parametrize("record", ["docs/results/sim-knot.json",
                                    "docs/results/sim-default.json",
                                    "docs/results/sim-knot-u32m3.json",
                                    "docs/results/sim-knot-u32m4.json"])
def test_readme_quotes_the_recorded_simulation(record):
    """Every figure the README gives for a recorded whole-frame simulation is the
    record's: the commit, the clocks simulated and modeled, the compile and the whole
    run's time, and the simulator's speed; and the record compared every ray of its frame
    with the golden model (pixels, ids, lit flags) and found them equal, as the README
    says."""
    with open(os.path.join(ROOT, record)) as f:
        rec = json.load(f)
    text = _bullet(_text("README.md"), record)
    t = rec["times_s"]
    want = [f"commit {rec['commit']}", f"{rec['frame_cycles']:,} cycles",
            f"{rec['modeled_frame_clocks']:,} modeled", f"{t['total']:.0f} s in all",
            f"ray tracer's C++ in {t['ray_tracer_compile']:.0f} s",
            f"{rec['cycles_per_s'] / 1e3:.1f} k cycles/s", f"{rec['machine']['cores']} cores"]
    for w in want:
        assert w in text, (record, w)
    cmp = rec["golden_model"]
    assert cmp["pixels_compared"] == rec["rays"] and cmp["equal"]
    assert not (cmp["pixels_differ"] or cmp["ids_differ"] or cmp["lit_differ"])
    assert f"{rec['rays']:,} pixels, their triangle ids and lit flags, 0 differing" in text


def test_rom_format_page_lists_the_header():
    """docs/rom-format.md names the version, the header's size and every field in order."""
    page = _text("docs/rom-format.md")
    assert f"# Scene ROM format (version {VERSION})" in page
    assert f"`version` is {VERSION}; `header_words` is {len(HEADER_FIELDS)}" in page
    rows = re.findall(r"^\| (\d+) \| `([a-z_0-9]+)` \| (signed|unsigned) \|$", page, re.M)
    kinds = {"s": "signed", "u": "unsigned"}
    assert [(int(i), n, k) for i, n, k in rows] == [
        (i, name, kinds[kind]) for i, (name, kind) in enumerate(HEADER_FIELDS)]


def test_readme_quotes_the_three_mac_knots_modeled_clocks():
    """The README's three-MAC figures are the design's own: the knot on 32 three-MAC units,
    its modeled frame clocks, the queues' share by their twin, the tests a clock and the
    clock a gigatest needs."""
    from crema_hw.scene import load_scene
    from crema_hw.design import design_for_scene
    d = design_for_scene(load_scene(os.path.join(ROOT, "crema_hw/scenes/knot.toml")),
                         engine="stream", units=32, macs=3)
    text = " ".join(_text("README.md").split())
    per_clock = d.tests_per_frame / d.frame_clocks
    for want in (f"{d.frame_clocks:,} clocks a frame by the model",
                 f"({d.queue_clocks} of them the queues'",
                 f"{per_clock:.1f} executed tests a clock",
                 f"10^9 tests/s from {1e3 / per_clock:.0f} MHz"):
        assert want in text, want
