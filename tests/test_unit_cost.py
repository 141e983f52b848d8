"""``tools.unit_cost``: a ray unit synthesised alone, its compare, the gigatest arithmetic,
and the record."""

import json
import math

import pytest

from conftest import box_on_plane, star_mesh, write_scene
from crema_hw.errors import CremaError
from tools import unit_cost


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("unitcost")
    plain = write_scene(d, star_mesh(3, subdivisions=0), width=8, height=4, name="plain")
    lit = write_scene(d, box_on_plane(), width=8, height=4, name="lit",
                      light="position = [0.5, -1.0, 3.0]",
                      extra="[shading]\nmode = \"diffuse\"\nshadows = true\n")
    return d, plain, lit


@pytest.mark.slow
def test_a_unit_synthesised_alone_is_what_the_fit_check_estimates(scenes):
    """The build refuses a scene by the fit estimate (``crema_hw.resources``: ``UNIT_LUT +
    UNIT_LUT_PER_BIT * b`` a unit, more with shadows); the unit yosys makes at the scene's
    widths is within a fifth of it, its multipliers are the estimate's, and its compare
    is part of it."""
    d, plain, lit = scenes
    for scene, shadows in ((plain, False), (lit, True)):
        row = unit_cost.measure_scene(scene, str(d))
        u, c = row["unit"], row["compare"]
        assert row["shadows"] is shadows
        assert abs(u["lut"] - row["fit_estimate_lut"]) < 0.2 * row["fit_estimate_lut"], row
        assert 0 < c["lut"] < u["lut"] and 0 < c["dsp"] < u["dsp"]
        assert row["compare_lut_share"] == round(c["lut"] / u["lut"], 3)
        assert u["dsp"] == row["fit_estimate_multipliers"]
        assert u["cells"]["MULT18X18D"] == u["dsp"]


@pytest.mark.parametrize("macs", [pytest.param(3, marks=pytest.mark.slow),
                                  pytest.param(4, marks=pytest.mark.slow)])
def test_a_queued_unit_is_estimated_and_refused_with_shadows(scenes, macs):
    """``--macs 3`` and ``4``: the unit (its MACs, the hit queue) synthesised alone is
    within a fifth of the fit estimate with :data:`crema_hw.resources.THREE_MAC_UNIT_LUT`
    (or ``FOUR_MAC_UNIT_LUT``), has its MACs' multipliers and its compare's (none for the
    four-MAC unit's, in LUTs), and tests at most 2/5 (1/2) of a test a clock; a scene
    that casts shadows is refused in one line."""
    d, plain, lit = scenes
    row = unit_cost.measure_scene(plain, str(d), macs=macs)
    u, c = row["unit"], row["compare"]
    assert row["macs"] == macs and row["peak_tests_per_clock"] == {3: 0.4, 4: 0.5}[macs]
    assert abs(u["lut"] - row["fit_estimate_lut"]) < 0.2 * row["fit_estimate_lut"], row
    one = unit_cost.measure_scene(plain, str(d))
    mac = one["unit"]["dsp"] - one["compare"]["dsp"]
    assert u["dsp"] == row["fit_estimate_multipliers"] == macs * mac + c["dsp"]
    assert (c["dsp"] == 0) == (macs == 4) and c["lut"] > 0
    assert one["unit"]["lut"] < u["lut"] < 2 * one["unit"]["lut"]
    with pytest.raises(CremaError, match=f"{macs} MACs cast no shadows"):
        unit_cost.measure_scene(lit, str(d), macs=macs)


@pytest.mark.parametrize("macs", [1, 3, 4])
def test_the_gigatest_arithmetic_takes_the_fewest_units_that_reach_the_goal(macs):
    peak = unit_cost.peak_tests_per_clock(macs)
    from crema_hw.gateware.rayunit import clocks_per_slot
    assert peak == 2 / clocks_per_slot(macs) == 2 / {1: 15, 3: 5, 4: 4}[macs]
    for mhz in (62.5, 75.0, 96.0):
        g = unit_cost.gigatest({"lut": 1000, "dsp": 2}, {"lut": 300, "dsp": 1}, mhz=mhz,
                               macs=macs)
        reach = lambda n: n * peak * mhz * 1e6 >= unit_cost.GOAL_TESTS_PER_S
        assert reach(g["units"]) and not reach(g["units"] - 1)
        assert g["unit_luts"] == 1000 * g["units"] and g["unit_multipliers"] == 2 * g["units"]
        assert g["luts_without_compare"] == 700 * g["units"]
        assert g["multipliers_without_compare"] == g["units"]
        assert (g["die_luts"], g["die_multipliers"]) == (83_640, 156)


def test_the_record_is_written_only_from_a_clean_checkout(scenes, monkeypatch, capsys):
    import crema_hw.plan as prov
    d, plain, _ = scenes
    record = d / "unit.json"
    monkeypatch.setattr(prov, "commit", lambda: "0123456789ab+dirty")
    with pytest.raises(CremaError, match="--record needs a clean git checkout"):
        unit_cost.main([plain, "--record", str(record)])
    assert not record.exists()
    with pytest.raises(CremaError, match="--record"):
        unit_cost.main([plain, "--record", str(d / "unit.txt")])
    assert not (d / "unit.txt").exists()
    monkeypatch.setattr(prov, "commit", lambda: "0123456789ab")
    out = d / "work"
    assert unit_cost.main([plain, "--out", str(out), "--record", str(record)]) == 0
    rec = json.loads(record.read_text())
    assert "one ray unit:" in capsys.readouterr().out
    assert unit_cost.main([plain, "--plan", "--record", str(record)]) == 0
    assert rec["kind"] == "synthesis" and rec["plan"] == capsys.readouterr().out.strip()
    assert rec["commit"] == "0123456789ab"
    assert rec["command"].startswith("python -m tools.unit_cost ") and "--record" in rec["command"]
    (row,) = rec["scenes"]
    assert row["scene"] == plain and row["unit"]["lut"] > 0
    assert math.isclose(rec["peak_tests_per_clock_per_unit"], unit_cost.peak_tests_per_clock(),
                        rel_tol=1e-5)
    assert (out / "unit_plain.rpt").exists()          # the yosys log is kept in --out


def test_the_hold_estimate_works_off_a_shared_compares_backlog():
    """One compare shared by a group: each request costs ``steps`` clocks; a slot's period
    works the backlog off; beyond one period the stream holds for the excess."""
    import numpy as np
    hold = lambda r: unit_cost.hold_clocks(np.array(r), 8, period=15)
    assert hold([0, 0, 1, 0]) == 0               # one request fits in a slot
    assert hold([2]) == 16 - 15                  # two: one clock over
    assert hold([16]) == 128 - 15                # a whole tile of 16 at once
    assert hold([16, 16]) == 2 * (128 - 15)      # the backlog left is a period: no credit
    assert hold([16, 0, 0, 1]) == 128 - 15       # the gap worked it off
    assert hold([1, 1, 1]) == 0 and hold([]) == 0


def test_compare_demand_counts_only_hits_meeting_a_held_one(scenes):
    """On a scene, the compares a frame needs are its hits less the first of each ray
    that has one, and the hold estimate names each group no larger than the units."""
    from crema_hw.model import render
    from crema_hw.scene import load_scene, quantise
    from crema_hw.design import design_for_scene
    _, plain, _ = scenes
    design = design_for_scene(load_scene(plain), engine="stream")
    d = unit_cost.compare_demand(design)
    frame = render(quantise(load_scene(plain)))
    rays_hit = int((frame.ids >= 0).sum())
    assert d["candidates"] - d["compares"] == rays_hit > 0
    assert d["ray_slot_pairs"] >= d["candidates"] >= d["compares"]
    assert set(d["hold_estimate"]) == {f"{g} units a compare" for g in unit_cost.SHARING
                                       if g <= design.units}
