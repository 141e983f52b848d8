"""The double-buffered SDRAM frame buffer (crema_hw.gateware.sdramfb) with its controller
on the checking SDRAM model, in three clocks: frames written in random order, shown
whole and never torn, swapped at vertical blank; lost pixels are flagged."""

import random

from amaranth import ClockDomain, Module
from amaranth.sim import Simulator

from crema_hw.gateware.sdramfb import SDRAMFrameBuffer
from sim.sdram import SDRAMModel

W, H = 16, 4


def make():
    top = Module()
    top.domains.pixel = ClockDomain()
    top.domains.sdram = ClockDomain()
    top.submodules.fb = fb = SDRAMFrameBuffer(W, H, clock_mhz=100.0, power_up_ns=2_000)
    return top, fb


def simulate(top, fb, sdram, writer, video):
    """The writer at 75 MHz, the video at 25 and the SDRAM model at 100."""
    sim = Simulator(top)
    sim.add_clock(1e-6 / 75, domain="sync")
    sim.add_clock(1e-6 / 25, domain="pixel")
    sim.add_clock(1e-6 / 100, domain="sdram")
    sim.add_testbench(writer)
    sim.add_testbench(video)
    sim.add_testbench(sdram.process(fb.ctrl, domain="sdram"), background=True)
    sim.run()


def frame_of(seed):
    rng = random.Random(seed)
    return [rng.getrandbits(16) for _ in range(W * H)]


def run(top, fb, frames, *, writer_order, video_frames, line_clocks=300, flood=False,
        swap_wait=200_000, obey_hold=False):
    """Write ``frames`` one after another (each after ``swapped``), while the video shows
    ``video_frames`` frames; returns what the video saw, frame by frame, and the model."""
    sdram = SDRAMModel(fb.ctrl.timing, clock_mhz=100.0, power_up_ns=2_000)
    seen, done = [], {"writer": False}

    async def writer(ctx):
        for k, frame in enumerate(frames):
            for a in writer_order(k):
                while obey_hold and ctx.get(fb.hold):
                    done["held"] = done.get("held", 0) + 1
                    await ctx.tick()
                ctx.set(fb.write.addr, a)
                ctx.set(fb.write.data, frame[a])
                ctx.set(fb.write.en, 1)
                await ctx.tick()
                ctx.set(fb.write.en, 0)
                if not flood:
                    for _ in range(3):
                        await ctx.tick()
            ctx.set(fb.frame_done, 1)
            await ctx.tick()
            ctx.set(fb.frame_done, 0)
            for _ in range(swap_wait):        # (a swap that never comes fails, not hangs)
                if ctx.get(fb.swapped):
                    break
                await ctx.tick()
            else:
                break
        done["writer"] = True
        done["overflow"] = ctx.get(fb.overflow)

    async def video(ctx):
        for _ in range(video_frames):
            ctx.set(fb.vblank, 1)
            await ctx.tick("pixel")
            ctx.set(fb.vblank, 0)
            for _ in range(line_clocks):
                await ctx.tick("pixel")
            shown = []
            for r in range(H):
                ctx.set(fb.line_row, r)
                ctx.set(fb.line_strobe, 1)
                await ctx.tick("pixel")
                ctx.set(fb.line_strobe, 0)
                for _ in range(line_clocks):
                    await ctx.tick("pixel")
                for x in range(W):
                    ctx.set(fb.line.addr, (r % 2) * W + x)
                    await ctx.tick("pixel")
                    shown.append(ctx.get(fb.line.data))
            seen.append(shown)
    simulate(top, fb, sdram, writer, video)
    return seen, sdram, done


def test_frames_are_shown_whole_in_order_and_swap_at_blank():
    top, fb = make()
    a, b = frame_of(1), frame_of(2)
    rng = random.Random(3)

    def order(k):                       # every pixel, shuffled, some twice (the last wins)
        addrs = list(range(W * H))
        rng.shuffle(addrs)
        return addrs + addrs[:5]
    seen, sdram, done = run(top, fb, [a, b], writer_order=order, video_frames=9)
    assert done["writer"] and not done["overflow"] and sdram.violations == []
    blank = [0] * (W * H)
    kinds = []
    for shown in seen:
        assert shown in (blank, a, b), "a torn or wrong frame"
        kinds.append({tuple(blank): "0", tuple(a): "A", tuple(b): "B"}[tuple(shown)])
    # the unwritten front first, then A, then B, each for whole frames
    assert "".join(kinds).strip("0") and "A" in kinds and "B" in kinds
    assert "".join(kinds) == "".join(sorted(kinds, key="0AB".index))
    # pixels of one burst that follow each other went out as one write burst
    assert sdram.writes < 2 * (W * H + 5)


def test_a_flood_of_writes_faster_than_the_sdram_is_flagged_as_overflow():
    """One pixel every ray-tracer clock, scattered over the frame (each its own burst),
    is more than the SDRAM can write: the FIFO fills and ``overflow`` says so."""
    top, fb = make()
    rng = random.Random(4)

    def order(k):
        return [rng.randrange(W * H) for _ in range(400)]
    seen, sdram, done = run(top, fb, [frame_of(5)], writer_order=order, video_frames=3,
                            flood=True, swap_wait=2_000)
    assert done["overflow"] and sdram.violations == []


def test_a_writer_that_stops_on_hold_floods_without_overflow():
    """The same flood (a pixel every clock, each its own burst), but the writer makes no
    pixel while ``hold`` is high, as the ray tracer stops its rays: nothing is lost, the
    frame is swapped in, and the writer was held (the flood is more than the SDRAM
    takes)."""
    top, fb = make()
    rng = random.Random(4)
    frame = frame_of(5)
    addrs = list(range(W * H)) + [rng.randrange(W * H) for _ in range(600)]

    def order(k):
        return addrs
    seen, sdram, done = run(top, fb, [frame], writer_order=order, video_frames=4,
                            flood=True, obey_hold=True)
    assert not done["overflow"] and done["writer"] and sdram.violations == []
    assert done.get("held", 0) > 0
    assert seen[-1] == frame


def test_a_640_wide_row_arrives_within_a_raster_line_while_writes_flood_the_other_frame():
    """The bandwidth in simulation: with a 640-pixel frame shown, a row asked for is
    whole in the line buffer one 640x480 raster line (800 pixel clocks) later, while the
    writer puts runs of four pixels (a 4x4 tile's row) anywhere in the other frame, four
    pixels every 32 of its clocks (9.4 million a second: eleven times the default build's
    modeled 0.82 million rays a second). On paper (``budget``) the row takes at
    most 36 % of a raster line, and 640x480 video at 60 Hz with the ray tracer's frames
    at 30 a second in bursts of 4 pixels (4x4 tiles) take about 68 % of the SDRAM."""
    from crema_hw.gateware.video import MODE_640x480_60 as mode
    width, height = 640, 2
    top = Module()
    top.domains.pixel = ClockDomain()
    top.domains.sdram = ClockDomain()
    top.submodules.fb = fb = SDRAMFrameBuffer(width, height, clock_mhz=100.0,
                                              power_up_ns=2_000)
    sdram = SDRAMModel(fb.ctrl.timing, clock_mhz=100.0, power_up_ns=2_000)
    frame = [(7 * a + 3) & 0xFFFF for a in range(width * height)]
    shown, state = [], {"swapped": False, "stop": False}

    async def writer(ctx):
        while not ctx.get(fb.ready):             # the SDRAM initialised
            await ctx.tick()
        for a in range(width * height):          # the frame to show, in order
            ctx.set(fb.write.addr, a)
            ctx.set(fb.write.data, frame[a])
            ctx.set(fb.write.en, 1)
            await ctx.tick()
            ctx.set(fb.write.en, 0)
            await ctx.tick()
        ctx.set(fb.frame_done, 1)
        await ctx.tick()
        ctx.set(fb.frame_done, 0)
        for _ in range(100_000):
            if ctx.get(fb.swapped):
                break
            await ctx.tick()
        state["swapped"] = True
        rng = random.Random(9)
        while not state["stop"]:                 # then tile rows into the other frame
            base = rng.randrange(0, width * height, 4)
            for a in range(base, base + 4):
                ctx.set(fb.write.addr, a)
                ctx.set(fb.write.data, rng.getrandbits(16))
                ctx.set(fb.write.en, 1)
                await ctx.tick()
                ctx.set(fb.write.en, 0)
                await ctx.tick()
            for _ in range(24):
                await ctx.tick()
        state["overflow"] = ctx.get(fb.overflow)

    async def video(ctx):
        while not state["swapped"]:              # blanks until the frame is shown
            ctx.set(fb.vblank, 1)
            await ctx.tick("pixel")
            ctx.set(fb.vblank, 0)
            for _ in range(200):
                await ctx.tick("pixel")
        for r in (0, 1, 0, 1):
            ctx.set(fb.line_row, r)
            ctx.set(fb.line_strobe, 1)
            await ctx.tick("pixel")
            ctx.set(fb.line_strobe, 0)
            for _ in range(mode.h_total - 1):
                await ctx.tick("pixel")
            row = []
            for x in range(width):
                ctx.set(fb.line.addr, (r % 2) * width + x)
                await ctx.tick("pixel")
                row.append(ctx.get(fb.line.data))
            shown.append(row)
        state["stop"] = True
    simulate(top, fb, sdram, writer, video)
    assert sdram.violations == [] and not state["overflow"] and state["swapped"]
    for k, row in enumerate(shown):
        r = k % 2
        assert row == frame[r * width:(r + 1) * width]
    full = SDRAMFrameBuffer(640, 480, clock_mhz=100.0)
    b = full.budget(video_hz=mode.frame_rate, line_hz=mode.pixel_mhz * 1e6 / mode.h_total,
                    write_fps=30, pixels_per_burst=4)
    assert b["line"] < 0.37 and 0.6 < b["total"] < 0.7
