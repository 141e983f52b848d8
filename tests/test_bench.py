"""Smoke test of the measurement script: quickest form, files and columns (no wall time)."""

import csv
import subprocess
import sys


def test_bench_quick_writes_results_and_charts(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tools.bench", "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    md = (tmp_path / "results.md").read_text()
    for section in ("Speed against accuracy", "Cost against scene size",
                    "Tests per second against area", "Stability", "Shadow stability"):
        assert section in md
    res = tmp_path / "results"
    cols = {
        "speed_accuracy": {"scene", "coord_bits", "dir_bits", "compare_bits", "macs_per_np",
                           "clocks_per_ray", "clock_mhz", "rays_per_s", "mismatch",
                           "depth_err_max", "default"},
        "scaling": {"kind", "triangles", "model_rays_per_s"},
        "stability": {"offset", "scale", "target", "method", "rays", "leaks", "leak_share",
                      "wrong_nearest", "behind_max", "wrong_nearest_cause"},
        "throughput": {"design", "engine", "lut", "dsp", "clock_mhz", "tests_per_s", "current"},
    }
    for name, want in cols.items():
        assert (res / f"{name}.png").stat().st_size > 1000
        with open(res / f"{name}.csv") as f:
            rows = list(csv.DictReader(f))
        assert rows and want <= set(rows[0])
    with open(res / "speed_accuracy.csv") as f:
        sa = list(csv.DictReader(f))
    assert len(sa) >= 8 and len({r["scene"] for r in sa}) >= 3
    # speed only at a grid that holds the scene: the knot does not fit the 85F as a grid
    grid = [r for r in sa if r["engine"] == "grid"]
    knot = [r for r in grid if r["scene"].startswith("knot")]
    assert knot and all(r["rays_per_s"] == "" and "does not fit" in r["fmax_source"]
                        for r in knot)
    for r in grid:
        assert r["rays_per_s"] == "" or "placed at this configuration" in r["fmax_source"]
    for r in sa:        # a streaming-engine row: the clock of a build that holds the scene
        if r["engine"] == "stream":
            assert r["coord_bits"] == "10"
            assert ("the build of" in r["fmax_source"]) == (r["rays_per_s"] != "")
    with open(res / "stability.csv") as f:
        st = list(csv.DictReader(f))
    integer = [r for r in st if r["method"].startswith("integer")]
    assert integer and all(r["leaks"] == "0" and r["wrong_nearest"] == "0" for r in integer)
    # a float method's wrong nearest hits are told apart from its leaks, with their cause
    for r in st:
        assert (r["wrong_nearest"] != "0") == (r["wrong_nearest_cause"] != "")


def test_fmax_holding_takes_only_a_grid_that_holds_the_scene():
    """A speed/accuracy row's fmax is a grid at exactly its configuration with at least
    the scene's slots (the fewest such); no other size or precision stands in."""
    from tools.bench import fmax_holding

    def rec(slots, cb, fmax, fits=True, cmp="exact", macs=1):
        return dict(device="LFE5U-85F", macs_per_np=macs, slots=slots, coord_bits=cb,
                    dir_bits=cb, compare_bits=cmp, fmax_mhz=fmax, fits=fits, widths={"b": 30})
    recs = [rec(8, 10, 80.0), rec(16, 10, 70.0), rec(32, 10, 65.0),
            rec(64, 10, None, fits=False), rec(16, 10, 72.0, cmp=16), rec(16, 8, 90.0)]
    assert fmax_holding(recs, 1, (10, 10, None), 14)["fmax_mhz"] == 70.0   # fewest >= 14
    assert fmax_holding(recs, 1, (10, 10, None), 8)["slots"] == 8
    assert fmax_holding(recs, 1, (10, 10, None), 20)["slots"] == 32
    assert fmax_holding(recs, 1, (10, 10, None), 40) is None    # only an unrouted 64
    assert fmax_holding(recs, 1, (10, 10, 16), 10)["fmax_mhz"] == 72.0
    assert fmax_holding(recs, 1, (12, 12, None), 4) is None     # no nearest stand-in
    assert fmax_holding(recs, 3, (10, 10, None), 4) is None


def test_stream_holding_takes_only_a_build_that_holds_the_scene():
    """A streaming-engine row's fmax is a build record of the same units with at least the
    scene's slots (the fewest such); a smaller build does not stand in."""
    from tools.bench import stream_holding

    def rec(slots, units, fmax):
        return dict(slots=slots, units=units, fmax_mhz=fmax, record=f"s{slots}-{units}.json")
    recs = [rec(576, 16, 64.5), rec(2000, 16, 52.2), rec(584, 8, 62.9)]
    assert stream_holding(recs, 208, 16)["fmax_mhz"] == 64.5
    assert stream_holding(recs, 576, 16)["slots"] == 576
    assert stream_holding(recs, 577, 16)["slots"] == 2000
    assert stream_holding(recs, 2048, 16) is None               # larger than any build
    assert stream_holding(recs, 500, 8)["fmax_mhz"] == 62.9
    assert stream_holding(recs, 100, 4) is None                 # no build of 4 units


def test_stream_records_are_the_current_builds_without_shadows(tmp_path):
    """Only a current streaming-engine build record without shadows, of one-MAC units, is
    a clock for the stream columns; simulation records are not builds."""
    import json
    from tools.bench import stream_records
    base = dict(engine="stream", slots=576, units=16, fmax_mhz=60.0, commit="c",
                command="python -m crema_hw.build --board ulx3s", shadows=False)
    cases = {"now.json": base, "old.json": base, "three.json": dict(base, macs_per_np=3),
             "shadow.json": dict(base, shadows=True), "grid.json": dict(base, engine="grid"),
             "sim.json": dict(base, kind="simulation")}
    for name, rec in cases.items():
        (tmp_path / name).write_text(json.dumps(rec))
    (tmp_path / "list.json").write_text("[]")
    current = {name: name != "old.json" for name in cases}
    assert [r["record"] for r in stream_records(str(tmp_path), current)] == ["now.json"]


def test_shadow_stability_sweep_counts_failures_of_each_method():
    """The shadow sweep: the exact integer test leaks no light and has no acne; a float
    shadow ray with no epsilon shows acne (so the sweep can tell methods apart)."""
    from tools.bench.sweeps import SHADOW_EXACT, shadow_stability
    rows = shadow_stability(True)
    exact = [r for r in rows if r["method"] == SHADOW_EXACT]
    assert exact and all(r["failures"] == 0 and r["rays"] > 40 for r in exact)
    cases = {r["case"] for r in exact}
    assert {"leak: shared edge", "leak: shared vertex",
            "acne: convex, facing the light"} <= cases
    no_eps = [r for r in rows if r["method"] == "float64 shadow ray, eps 0"
              and r["case"].startswith("acne")]
    assert no_eps and all(r["failures"] > 0 for r in no_eps)


def test_throughput_rows_and_the_line_through_the_knots_units():
    """Each build record's modeled tests/s at its met clock (and scaled to its fmax), each
    placed 85F grid's ``2 * slots`` tests a ray at fmax; simulation and synthesis records
    left out; the line through two builds of one scene that differ in units."""
    from tools.bench.throughput import throughput_rows, unit_line

    def build(units, lut, tests, name=None, **kw):
        return (f"docs/results/{name or f's{units}'}.json",
                dict(engine="stream", units=units, slots=576, triangles=1152,
                     shadows=False, target_mhz=75.0, timing_met=True, fmax_mhz=90.0,
                     tests_per_s=tests, command="python -m crema_hw.build --placer heap",
                     nextpnr={"placer": "heap"},
                     utilisation={"lut": {"used": lut}, "dsp": {"used": 2 * units}}, **kw))
    builds = [build(16, 23_000, 150e6), build(32, 40_000, 300e6),
              build(8, 20_000, 70e6, name="s8"),
              ("docs/results/sim.json", dict(kind="simulation", tests_per_s=1))]
    grids = [dict(device="LFE5U-85F", slots=8, fmax_mhz=100.0, clocks_per_ray=15,
                  macs_per_np=1, coord_bits=8, triangles=16, lut=9_000, dsp=15,
                  target_mhz=75.0),
             dict(device="LFE5U-12F", slots=8, fmax_mhz=100.0, clocks_per_ray=15,
                  macs_per_np=1, coord_bits=8, triangles=16, lut=9_000, dsp=15),
             dict(device="LFE5U-85F", slots=64, fmax_mhz=None, clocks_per_ray=15,
                  macs_per_np=1, coord_bits=8, triangles=128, lut=70_000, dsp=127)]
    current = {"s16.json": True, "s32.json": True, "s8.json": False,
               "grid-ecp5.json[0]": True}
    rows = throughput_rows(builds, grids, current)
    assert [r["design"] for r in rows] == ["grid 8 slots, 1 MAC, 8-bit", "s8.json", "s16.json",
                                           "s32.json"]
    grid, old, b16, b32 = rows
    # at the clock the grid met: its 75 MHz target, below its 100 MHz fmax
    assert grid["tests_per_s"] == round(2 * 8 * 75e6 / 15) and grid["current"] == "yes"
    assert grid["tests_per_s_at_fmax"] == round(2 * 8 * 100e6 / 15)
    assert old["current"] == "stale" and b16["current"] == "yes"
    assert b32["clock_mhz"] == 75.0 and b32["tests_per_s_at_fmax"] == round(300e6 * 90 / 75)
    per_unit, fixed, tests, ends = unit_line(rows)
    assert (per_unit, tests) == (17_000 / 16, 150e6 / 16)
    assert fixed + per_unit * 16 == 23_000 and ends == [b16, b32]
    assert unit_line(rows[:3]) is None          # one current build of the scene: no line
    # a build of three-MAC units (same units, more LUTs) is its own kind: not on the line
    three = build(32, 46_000, 900e6, macs_per_np=3)
    rows3 = throughput_rows(builds + [three], grids, dict(current, **{"s32.json": True}))
    assert [r["macs"] for r in rows3 if r["design"] == "s32.json"] == [1, 3]
    assert unit_line(rows3) == (per_unit, fixed, tests, ends)
    assert unit_line(rows3, macs=3) is None
