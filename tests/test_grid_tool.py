"""tools/grid_ecp5.py: the fit plan, synthesis cell counts, records of grids that do not fit."""

import json
import subprocess

import pytest

from amaranth.back import rtlil

from crema_hw.errors import CremaError
from crema_hw.flow import synth_cells, synth_estimate, tool_path
from crema_hw.gateware.mac import MAC
from tools import grid_ecp5


def _records(points, macs=1, coord_bits=8):
    return [dict(slots=n, macs_per_np=macs, coord_bits=coord_bits, dir_bits=8, fits=True,
                 lut=lut, dsp=dsp) for n, lut, dsp in points]


def test_plan_largest_follows_the_binding_resource():
    recs = _records([(8, 1000 + 900 * 8, 2 * 8 - 1), (16, 1000 + 900 * 16, 2 * 16 - 1)])
    # 85F: the routable LUTs (0.7 * 83640 - 1000) / 900 = 63 slots, multipliers (156 + 1) / 2 = 78
    assert grid_ecp5.plan_largest(recs, 1, "85F") == 63
    # 25F: LUTs (0.7 * 24288 - 1000) / 900 = 17, multipliers (28 + 1) / 2 = 14
    assert grid_ecp5.plan_largest(recs, 1, "25F") == 14
    # 12F: on the 25F's die, so the datasheet's 12000 bind: (12000 - 1000) / 900 = 12 slots
    assert grid_ecp5.plan_largest(recs, 1, "12F") == 12


def test_lut_budget_is_the_datasheet_within_the_routable_share_of_the_die():
    from crema_hw.flow import DEVICE_RESOURCES, DIE_LUTS, ROUTABLE_LUT_SHARE, lut_budget
    assert lut_budget("12F") == DEVICE_RESOURCES["12F"]["lut"] == 12_000
    for v in ("25F", "45F", "85F"):
        assert lut_budget(v) == int(ROUTABLE_LUT_SHARE * DIE_LUTS[v]) < DEVICE_RESOURCES[v]["lut"]


def test_plan_largest_uses_only_this_configuration_and_needs_two_points():
    other = _records([(8, 100, 1), (16, 200, 2)], coord_bits=10)
    fresh = _records([(8, 1000 + 900 * 8, 15)])
    with pytest.raises(CremaError, match="two slot counts"):
        grid_ecp5.plan_largest(other + fresh, 1, "85F")
    with pytest.raises(CremaError, match="3 MAC"):
        grid_ecp5.plan_largest(_records([(8, 1, 1), (16, 2, 2)]), 3, "85F")


def test_synth_cells_reads_yosys_stat(tmp_path):
    (tmp_path / "mac.il").write_text(rtlil.convert(MAC(15, 10, 23, pipeline=2)))
    subprocess.run([tool_path("yosys"), "-q", "-l", "mac.rpt", "-p",
                    "read_rtlil mac.il; synth_ecp5 -top top; stat"], cwd=tmp_path, check=True)
    cells = synth_cells(tmp_path / "mac.rpt")
    assert cells["MULT18X18D"] == 1                 # 15 x 10 signed: one multiplier
    est = synth_estimate(cells)
    assert est["dsp"] == 1
    assert est["lut"] == cells["LUT4"] + 2 * cells["CCU2C"] + 4 * cells.get("TRELLIS_DPR16X4", 0)
    assert est["ff"] == cells["TRELLIS_FF"] > 0


@pytest.mark.slow
def test_grid_that_does_not_fit_gives_a_record(tmp_path):
    # 16 slots need 16 + 15 multipliers; the 12F has 28: refused after synthesis, no PnR
    rec = grid_ecp5.measure(16, 1, variant="12F", build_root=str(tmp_path))
    assert rec["fits"] is False and rec["fmax_mhz"] is None
    assert rec["dsp"] == 31 > rec["available"]["dsp"] == 28
    assert "dsp" in rec["reason"]
    # keyed by the build plan, which --plan prints without synthesis
    assert rec["plan"] == grid_ecp5.grid_plan(16, 1, variant="12F")[1].key(
        {k: rec[k] for k in grid_ecp5.grid_plan(16, 1, variant="12F")[2]})
    assert rec["command"] == grid_ecp5.single_command(rec)
    assert not list(tmp_path.rglob("*.report.json"))     # nextpnr never ran


def test_merge_replaces_the_records_it_remeasures(tmp_path):
    def rec(slots, fmax, cb=8):
        return dict(device="LFE5U-85F", slots=slots, macs_per_np=1, coord_bits=cb, dir_bits=8,
                    compare_bits="exact", fmax_mhz=fmax)
    out, lane = tmp_path / "all.json", tmp_path / "lane.json"
    out.write_text(json.dumps([rec(8, 90.0), rec(16, 78.0)]))
    lane.write_text(json.dumps([rec(8, 91.0), rec(8, 85.0, cb=10)]))
    assert grid_ecp5.main(["--out", str(out), "--merge", str(lane)]) == 0
    merged = json.loads(out.read_text())
    assert sorted((r["slots"], r["coord_bits"], r["fmax_mhz"]) for r in merged) == \
        [(8, 8, 91.0), (8, 10, 85.0), (16, 8, 78.0)]
    lane.write_text(json.dumps([{"slots": 8}]))
    with pytest.raises(CremaError, match="no 'device' key"):
        grid_ecp5.main(["--out", str(out), "--merge", str(lane)])
    assert json.loads(out.read_text()) == merged          # nothing half-written


def test_flow_names_its_routers(tmp_path):
    from crema_hw.flow import run_flow
    with pytest.raises(CremaError, match="router1"):
        run_flow(None, None, str(tmp_path / "b"), router="router3")
    assert not (tmp_path / "b").exists()                  # refused before anything ran


ROUTER2_LOG = """Info: Device utilisation:
Info: \t          MULT18X18D:     127/    156    81%
Info: \t          TRELLIS_FF:   38830/  83640    46%
Info: \t        TRELLIS_COMB:   68144/  83640    81%
Info: Max frequency for clock '$glbnet$harness.clk': 40.79 MHz (FAIL at 75.00 MHz)
Info: Routing globals...
Info: Running router2...
Info:     iter=1 wires=1231352 overused=92684 overuse=113684 archfail=NA
Info:     iter=2 wires=1270977 overused=60534 overuse=65778 archfail=NA
"""

ROUTER1_LOG = """Info: \t        TRELLIS_COMB:   39530/  43848    90%
Info: Max frequency for clock '$glbnet$harness.clk': 58.23 MHz (FAIL at 75.00 MHz)
Info: Routing globals...
Info: Routing 179705 arcs.
Info:       1000 |      777        222 |  777   222 |    179628|       9.02       9.02|
Info:       2000 |     1047        952 |  270   730 |    178972|       1.89      10.90|
"""


def test_pnr_progress_reads_how_far_nextpnr_got():
    from crema_hw.flow import describe_progress, pnr_progress
    p2 = pnr_progress(ROUTER2_LOG)
    assert p2["stage"] == "routing" and p2["router"] == "router2"
    assert (p2["iterations"], p2["overused"], p2["placed_fmax_mhz"]) == (2, 60534, 40.79)
    assert p2["utilisation"] == {"dsp": (127, 156), "ff": (38830, 83640),
                                 "lut": (68144, 83640)}
    assert "60,534 wires overused after 2 iterations" in describe_progress(p2, 3000)
    p1 = pnr_progress(ROUTER1_LOG)
    assert (p1["router"], p1["arcs"], p1["iterations"], p1["remaining"]) == \
        ("router1", 179705, 2000, 178972)
    placing = pnr_progress(ROUTER2_LOG.partition("Info: Max")[0])
    assert placing["stage"] == "placing" and "router" not in placing
    assert describe_progress(placing, 90) == "placing not finished in 90 s: not routed"
    assert pnr_progress("")["stage"] == "packing"


def test_a_stopped_tool_is_not_a_failure(tmp_path):
    import sys
    from crema_hw.flow import FlowStopped, FlowTimeout, _run
    with pytest.raises(FlowTimeout, match="limit of 1 s") as e:
        _run("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"],
             str(tmp_path), "sleep.log", timeout=1)
    assert e.value.seconds == 1
    # killed from outside (here: by itself): stopped, not "failed", so no verdict on fit
    with pytest.raises(FlowStopped, match="signal 15") as e:
        _run("killed", [sys.executable, "-c", "import os; os.kill(os.getpid(), 15)"],
             str(tmp_path), "kill.log")
    assert not isinstance(e.value, FlowTimeout)
    with pytest.raises(CremaError, match="failed after") as e:
        _run("failing", [sys.executable, "-c", "raise SystemExit(3)"], str(tmp_path), "f.log")
    assert not isinstance(e.value, FlowStopped)
    # yosys -q puts its error in the report (-l), the log stays empty: the ERROR line says
    (tmp_path / "x.rpt").write_text("-- Running command `synth_ecp5' --\n"
                                    "ERROR: Assert `ok' failed in passes/techmap/abc9.cc\n"
                                    "End of script.\n")
    with pytest.raises(CremaError, match="failed after .*: ERROR: Assert `ok' failed"):
        _run("synth", [sys.executable, "-c", "raise SystemExit(1)"], str(tmp_path), "y.log",
             report_name="x.rpt")


@pytest.mark.slow
def test_yosys_script_hides_indexed_wire_names(tmp_path):
    """The flow's Yosys script renames wires whose own names end in an index to hidden
    names before synth_ecp5 (ABC9's reintegration assertion, yosys 0.64 to 0.70)."""
    from crema_hw.flow import YOSYS_AFTER_READ, run_flow
    rec = grid_ecp5.measure(2, 1, variant="12F", build_root=str(tmp_path), synth_only=True)
    script = next(tmp_path.glob("grid-*/top.ys")).read_text()
    assert YOSYS_AFTER_READ == "rename -hide w:*[[]*"
    assert script.index(YOSYS_AFTER_READ) < script.index("synth_ecp5")
    assert script.index("read_rtlil") < script.index(YOSYS_AFTER_READ)
    assert rec["lut"] > 0


@pytest.mark.slow
def test_grid_stopped_in_pnr_gives_a_record_without_fmax(tmp_path):
    rec = grid_ecp5.measure(2, 1, variant="12F", build_root=str(tmp_path), pnr_minutes=0.02)
    assert rec["fits"] is None and rec["fmax_mhz"] is None
    assert rec["reason"].endswith("not finished in 1 s: not routed")
    assert rec["lut"] > 0 and rec["dsp"] == rec["synth"]["dsp"] == 3


def test_note_enters_a_record_only_through_the_option(tmp_path, monkeypatch):
    def fake_measure(slots, macs, **kw):
        return dict(device="LFE5U-85F", slots=slots, macs_per_np=macs, coord_bits=8,
                    dir_bits=8, compare_bits="exact", router="router2", fits=True,
                    lut=1, dsp=1)
    monkeypatch.setattr(grid_ecp5, "measure", fake_measure)
    out = tmp_path / "g.json"
    assert grid_ecp5.main(["--slots", "4", "--macs", "1", "--out", str(out),
                           "--note", "re-run on an idle machine"]) == 0
    recs = json.loads(out.read_text())
    recs = recs["records"] if isinstance(recs, dict) else recs
    assert [r.get("note") for r in recs] == ["re-run on an idle machine"]
    assert grid_ecp5.main(["--slots", "5", "--macs", "1", "--out", str(out), "--append"]) == 0
    recs = json.loads(out.read_text())
    recs = recs["records"] if isinstance(recs, dict) else recs
    assert sorted((r["slots"], r.get("note")) for r in recs) == [
        (4, "re-run on an idle machine"), (5, None)]
