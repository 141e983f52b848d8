"""The frame in the board's SDRAM: where the build puts the frame (place_frame, --frame-in),
the board's clocking of the part (the PLL's shifted output, plan_sdram_io), the board top
with the SDRAM's pins, and the whole path simulated in CXXRTL on the gateware part."""

import dataclasses
import os

import numpy as np
import pytest
from amaranth import Signal
from amaranth.sim import Simulator

from boards.pll import ECP5PLL
from boards.sdram import ULX3S_IO, plan_sdram_io
from boards.ulx3s import ULX3STop, plan_clocks, platform_for
from conftest import TORUS
from crema_hw.design import design_for_scene
from crema_hw.errors import CremaError
from crema_hw.gateware.sdramfb import hold_margin_for
from crema_hw.resources import check_fits, estimate, frame_ebr, place_frame
from crema_hw.scene import load_scene
from crema_hw.sdram_timing import ULX3S_SDRAM
from crema_hw.sidecar import BuiltDesign
from crema_hw.system import RayTracer
from test_inputs import one_line_error, run

HERE = os.path.dirname(__file__)
KNOT640 = os.path.join(HERE, "..", "crema_hw", "scenes", "knot640.toml")
KNOT320 = os.path.join(HERE, "..", "crema_hw", "scenes", "knot320.toml")


def small_design(**kw):
    return design_for_scene(load_scene(TORUS, width=16, height=8), **kw)


# ------------------------------------------------------------------ where the frame goes

def test_a_frame_that_fits_stays_in_block_ram_and_one_that_does_not_goes_to_the_sdram():
    """The default scene's 256x128 frame (32 blocks) stays in block RAM; the knot at
    640x480 would take 300 blocks (360 in all, of 208), so it goes to the SDRAM, where
    it needs only the write FIFO and the line buffer, and then fits."""
    small, why = place_frame(small_design(), "85F")
    assert small.frame_in == "bram" and "block RAM" in why
    knot = design_for_scene(load_scene(KNOT640), engine="stream")
    placed, why = place_frame(knot, "85F")
    assert placed.frame_in == "sdram" and "300 blocks" in why and "SDRAM" in why
    assert frame_ebr(knot) == 300
    assert frame_ebr(placed) == 2 + 2          # 256 x 39-bit FIFO entries, 2 x 640 words
    assert estimate(placed)["ebr"] == estimate(knot)["ebr"] - 300 + 4
    check_fits(placed, "85F")
    with pytest.raises(CremaError, match="block RAMs"):
        check_fits(place_frame(knot, "85F", "bram")[0], "85F")
    asked, why = place_frame(small_design(), "85F", "sdram")
    assert asked.frame_in == "sdram" and "--frame-in" in why
    with pytest.raises(CremaError, match="one of bram, sdram"):
        place_frame(small_design(), "85F", "dram")


def test_the_frame_place_is_a_fact_of_the_design_only_where_it_is_the_sdram():
    """Designs with their frame in block RAM keep the facts (and so the build plans) they
    had; the SDRAM's is in the facts and the sidecar, and a bad sidecar value is refused."""
    d = small_design()
    assert "frame_in" not in d.facts()
    sd = dataclasses.replace(d, frame_in="sdram")
    assert sd.facts()["frame_in"] == "sdram"
    built = BuiltDesign.from_design(sd)
    assert built.frame_in == "sdram"
    assert BuiltDesign.from_json(built.to_json(), "x").frame_in == "sdram"
    bad = built.to_json().replace('"frame_in": "sdram"', '"frame_in": "ddr"')
    with pytest.raises(CremaError, match="'bram' or 'sdram'"):
        BuiltDesign.from_json(bad, "x.design.json")
    assert RayTracer(sd).double_buffered and not RayTracer(d).double_buffered


@pytest.mark.parametrize("args,needle", [
    (["--pattern", "--frame-in", "sdram"], "--frame-in does not apply"),
    (["--frame-in", "dram"], "invalid choice"),
    (["--scene", KNOT640, "--frame-in", "bram", "--plan"], "block RAMs"),
])
def test_build_frame_refusals(args, needle):
    r = run("crema_hw.build", "--board", "ulx3s", *args, cwd=HERE, timeout=300)
    if needle == "invalid choice":
        assert r.returncode != 0 and needle in r.stderr
    else:
        assert needle in one_line_error(r)


def test_the_build_says_where_it_put_the_frame():
    r = run("crema_hw.build", "--board", "ulx3s", "--scene", KNOT320, "--plan", cwd=HERE,
            timeout=300)
    assert r.returncode == 0, r.stderr
    assert "[frame] the 320x240 frame in block RAM" in r.stderr


# ------------------------------------------------------------------ the board's clocking

def test_the_sdram_clock_is_a_fourth_pll_output_at_the_ray_clock_shifted():
    """With the SDRAM the PLL gets a fourth output at the ray clock's frequency; the
    other three are as without it; its phase is whole VCO periods on CPHASE, and it
    drives a pin, no clock domain."""
    plain, both = plan_clocks(75.0), plan_clocks(75.0, sdram=True)
    assert both.outputs[:3] == plain.outputs and both.outputs[3] == both.outputs[2]
    pll = ECP5PLL(Signal(), both, ("fast", "pixel", "sync", "sdram_clk"),
                  phases={"sdram_clk": 3}, pins=("sdram_clk",))
    assert [cd.name for cd in pll.clock_domains()] == ["fast", "pixel", "sync"]
    inst = pll.elaborate(None).submodules.pll
    assert inst.parameters["CLKOS3_CPHASE"] == both.clkop_div // 2 + 3
    assert inst.parameters["CLKOS2_CPHASE"] == both.clkop_div // 2
    for bad in ({"fast": 1}, {"sdram_clk": 200}, {"nope": 1}):
        with pytest.raises(ValueError, match="phases"):
            ECP5PLL(Signal(), both, ("fast", "pixel", "sync", "sdram_clk"), phases=bad)


def test_the_io_plan_meets_every_rule_at_the_ray_clock_and_refuses_what_it_cannot():
    """At 75 MHz (VCO 750) the plan's phase meets the part's command setup and hold and
    the read window at the input registers, with a margin; wider board spreads never
    give a larger margin; a board whose read window is too narrow is refused."""
    vco = plan_clocks(75.0, sdram=True).f_vco
    p = plan_sdram_io(ULX3S_SDRAM, 75.0, vco)
    assert p.margin > 0 and min(p.command_setup, p.command_hold, p.read_setup,
                                p.read_hold) == p.margin
    assert 0 <= p.phase_steps < vco / 75.0 and 1 <= p.read_delay <= 3
    assert p.phase_ns == pytest.approx(p.phase_steps * 1e3 / vco)
    wider = dataclasses.replace(ULX3S_IO, out=(ULX3S_IO.out[0], ULX3S_IO.out[1] + 0.2))
    assert plan_sdram_io(ULX3S_SDRAM, 75.0, vco, board=wider).margin <= p.margin
    slow = dataclasses.replace(ULX3S_IO, hold=ULX3S_IO.hold + 8.0)
    with pytest.raises(ValueError, match="no phase of the SDRAM clock"):
        plan_sdram_io(ULX3S_SDRAM, 75.0, vco, board=slow)


def _board_rtlil(top):
    plan = platform_for("85F").prepare(top, name="top")
    return plan.files["top.il"]


def test_the_board_top_drives_the_sdram_pins_through_the_io_registers():
    """A double-buffered design's board top elaborates with the SDRAM frame buffer, its
    controller's read delay from the clocking plan, and every pin of the sdram resource;
    a block-RAM design's top requests no SDRAM pin."""
    d = dataclasses.replace(small_design(), frame_in="sdram")
    top = ULX3STop(ray_mhz=75.0, engine=RayTracer(d))
    assert top.sdram and top.sdram_io.read_delay >= 1
    assert len(top.plan.outputs) == 4 and top.clocks_mhz["sync"] == 75.0
    text = _board_rtlil(top)
    for pin in ("sdram_0__dq", "sdram_0__a", "sdram_0__clk", "sdram_0__cs"):
        assert pin in text, pin
    assert "EHXPLLL" in text and "CLKOS3_CPHASE" in text
    plain = _board_rtlil(ULX3STop(ray_mhz=75.0, engine=RayTracer(small_design())))
    assert "sdram_0" not in plain


# ------------------------------------------------------------------ the whole path

@pytest.mark.slow
def test_sim_frame_shows_a_frame_through_the_sdram_equal_to_the_model(tmp_path):
    """``sim.frame --frame-in sdram`` in CXXRTL: the ray tracer's frame written into the
    SDRAM frame buffer (on the gateware part), swapped at vertical blank and shown row
    by row through the line buffer; the DVI output decodes to the frame buffer, which
    equals the golden model. The frame is 640 wide, the screen's width, whose two-row line
    buffer (1,280 words) is not a power of two deep: between rows its write address must
    stay inside it (CXXRTL checks every clock; this case found that it did not)."""
    out = tmp_path / "f.png"
    r = run("sim.frame", TORUS, "--width", "640", "--height", "16", "--frame-in", "sdram",
            "--out", str(out), cwd=HERE, timeout=1800)
    assert r.returncode == 0, r.stderr
    assert "[frame] the 640x16 frame in the SDRAM" in r.stderr
    assert "golden model: equal" in r.stdout and "equals the frame buffer" in r.stdout
    assert out.exists()


def test_sim_frame_refuses_the_sdram_under_pysim(tmp_path):
    msg = one_line_error(run("sim.frame", TORUS, "--width", "16", "--height", "8",
                             "--frame-in", "sdram", "--engine", "pysim", "--out",
                             str(tmp_path / "f.png"), cwd=HERE, timeout=300))
    assert "--engine cxxrtl only" in msg
    assert not (tmp_path / "f.png").exists()


# ------------------------------------------------------------------ the ray tracer's hold

def _frame_with_holds(design, hold_pattern, max_cycles=200_000):
    """A double-buffered ray tracer's first frame, ``hold`` driven by ``hold_pattern(t)``;
    returns the frame buffer and the most pixels written in one stretch of ``hold`` high
    (from the clock after it rose)."""
    rt = RayTracer(design, double_buffered=True)
    fb = np.full(design.pixels, -1, np.int64)
    worst = {"run": 0}

    async def tb(ctx):
        ctx.set(rt.fb_ready, 1)
        held_writes, was_held = 0, False
        for t in range(max_cycles):
            hold = hold_pattern(t)
            ctx.set(rt.hold, hold)
            await ctx.delay(1e-9)
            if ctx.get(rt.pixels.en):
                fb[ctx.get(rt.pixels.addr)] = ctx.get(rt.pixels.data)
                if was_held:
                    held_writes += 1
                    worst["run"] = max(worst["run"], held_writes)
            if ctx.get(rt.frame_done):
                break
            if not hold:
                held_writes = 0
            was_held = bool(hold)
            await ctx.tick()
    sim = Simulator(rt)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return fb, worst["run"]


@pytest.mark.slow
@pytest.mark.parametrize("engine,stretch", [("grid", 3000), ("stream", 12_000)])
def test_the_ray_tracer_stops_its_rays_on_hold_and_draws_the_same_frame(engine, stretch):
    """With ``hold`` high in long stretches, a double-buffered ray tracer writes at most
    the hold margin's pixels in each (those of the rays already in the engine), and its
    frame is the frame it draws without a hold."""
    kw = dict(engine="stream", units=4) if engine == "stream" else {}
    d = design_for_scene(load_scene(TORUS, width=32, height=16), **kw)
    free, _ = _frame_with_holds(d, lambda t: 0)
    assert (free >= 0).all()
    # (each stretch long enough for an ungated engine to write more than the margin:
    # checked, both fail without the hold)
    held, run_max = _frame_with_holds(d, lambda t: (t // stretch) % 3 == 1)
    assert (held == free).all()
    assert 0 < run_max <= hold_margin_for(d.units)
