"""RayGenerator, Shader and FrameBufferReader against their golden twins."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from amaranth.sim import Simulator

from crema_hw import model
from crema_hw.scene.tiles import tile_pixels
from crema_hw.gateware.raygen import RayGenerator
from crema_hw.gateware.records import COLOUR_READ_LATENCY
from crema_hw.gateware.shader import Shader
from crema_hw.gateware.video import MODE_640x480_60, FrameBufferReader, VideoMode
from crema_hw.model import Hit


def simulate(dut, tb):
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()


# ------------------------------------------------------------------ RayGenerator

@pytest.mark.parametrize("tile", [(1, 1), (4, 4), (8, 4)])
def test_ray_generator_whole_frame_equals_the_model(default_scene, tile):
    """Every pixel once, in the order of ``tile_pixels`` (raster for tiles of one pixel),
    with its address as the tag, under random stalls."""
    _, qs = default_scene
    r = qs.rays
    assert (r.width, r.height) == (256, 128)
    rg = RayGenerator(r.width, r.height, r.frac_bits, qs.quant.dir_bits, tile_w=tile[0],
                      tile_h=tile[1])
    order = tile_pixels(r.width, r.height, *tile).reshape(-1)
    want = model.ray_directions(r)[order]
    got = np.zeros_like(want)
    seen = np.zeros(len(want), bool)
    stalls = np.random.default_rng(0).random(len(want) * 2) < 0.2

    async def tb(ctx):
        for c in range(3):
            ctx.set(rg.camera.d0[c], r.d0[c])
            ctx.set(rg.camera.du[c], r.du[c])
            ctx.set(rg.camera.dv[c], r.dv[c])
        ctx.set(rg.start, 1)
        await ctx.tick()
        ctx.set(rg.start, 0)
        k = 0
        cyc = 0
        async for _, _, valid, ready, tag, dx, dy, dz in ctx.tick().sample(
                rg.rays.valid, rg.rays.ready, rg.rays.payload.tag, *rg.rays.payload.d):
            # the consumer stalls now and then: a ray is taken only with ready
            if valid and ready:
                assert tag == order[k] and not seen[k]
                got[k] = (dx, dy, dz)
                seen[k] = True
                k += 1
            ctx.set(rg.rays.ready, 0 if stalls[cyc % len(stalls)] else 1)
            cyc += 1
            if k == len(want):
                break
        for _ in range(3):
            await ctx.tick()
            assert not ctx.get(rg.rays.valid) and not ctx.get(rg.busy)
    simulate(rg, tb)
    assert seen.all()
    assert np.array_equal(got, want)
    # the raster reaches the extremes of the direction range the widths were sized for
    assert np.abs(want).max() == (1 << (qs.quant.dir_bits - 1)) - 1


# ------------------------------------------------------------------ Shader

def shader_case(mode, a, b, ids, back, valid, colours, depth_params, retime=False):
    """Run records through the Shader; return the RGB565 words in order of their tags."""
    aw = max(1, int(max(a.max(), 1)).bit_length())
    bw = max(1, int(max(b.max(), 1)).bit_length())
    idw = max(1, int(max(len(colours) - 1, 1)).bit_length())
    m, o, g = depth_params
    sh = Shader(aw, bw, idw, 8, m_width=max(16, m.bit_length() + 1),
                o_width=max(24, o.bit_length() + 1), retime=retime)
    table = [int(f) | (int(bk) << 16) for f, bk in model.pack_pixel(colours).tolist()]
    out = {}
    n = len(a)

    async def tb(ctx):
        ctx.set(sh.params.depth_mode, mode == "depth")
        ctx.set(sh.params.depth_m, m)
        ctx.set(sh.params.depth_o, o)
        ctx.set(sh.params.depth_g, g)
        ctx.set(sh.params.background, 0x1234)
        asked = [0] * COLOUR_READ_LATENCY
        for cyc in range(n + sh.latency + 4):
            # the colour table answers COLOUR_READ_LATENCY clocks after the address, as the
            # loader's ROM port does
            ctx.set(sh.colours.data, table[asked[0]] if asked[0] < len(table) else 0)
            if cyc < n:
                ctx.set(sh.hits.valid, 1)
                hit = sh.hits.payload.hit
                ctx.set(hit.valid, int(valid[cyc]))
                ctx.set(hit.a, int(a[cyc]))
                ctx.set(hit.b, int(b[cyc]))
                ctx.set(hit.id, int(ids[cyc]))
                ctx.set(hit.back, int(back[cyc]))
                ctx.set(sh.hits.payload.tag, cyc)
            else:
                ctx.set(sh.hits.valid, 0)
            if ctx.get(sh.pixels.en):
                out[ctx.get(sh.pixels.addr)] = ctx.get(sh.pixels.data)
            asked = asked[1:] + [ctx.get(sh.colours.addr)]
            await ctx.tick()
    simulate(sh, tb)
    return np.array([out[k] for k in range(n)], np.int64)


def shade_model(mode, a, b, ids, back, valid, colours, depth_params):
    hit = Hit(valid, np.where(valid, a, 0), np.where(valid, b, 0), np.where(valid, ids, -1),
              back & valid)
    bg = model.unpack_pixel(np.array([0x1234], np.uint16))[0]
    return model.pack_pixel(model.shade(hit, colours, bg, mode, depth_params))


@pytest.mark.parametrize("retime", [False, True])
@pytest.mark.parametrize("mode", ["diffuse", "depth"])
def test_shader_random_records(mode, retime):
    """Random records against the model; with ``retime`` (the three-MAC designs'
    shader: a register on each side of its multipliers) two clocks later."""
    base = Shader(8, 8, 4, 8).latency
    assert Shader(8, 8, 4, 8, retime=retime).latency == base + (2 if retime else 0)
    rng = np.random.default_rng(1 if mode == "depth" else 2)
    n = 120
    colours = rng.integers(0, 256, (40, 2, 3)).astype(np.uint8)
    b = rng.integers(1, 1 << 30, n)
    a = (b * rng.uniform(0.5, 3.0, n)).astype(np.int64) + 1
    ids = rng.integers(0, 40, n)
    back = rng.random(n) < 0.5
    valid = rng.random(n) < 0.8
    params = (7919, 3000, 6)
    got = shader_case(mode, a, b, ids, back, valid, colours, params, retime)
    assert np.array_equal(got, shade_model(mode, a, b, ids, back, valid, colours, params))
    assert len(np.unique(got)) > 10


@pytest.mark.parametrize("mode", ["diffuse", "depth"])
def test_shader_directed_records(mode):
    """Background, both sides, t at the near and far clamp, exact code boundaries, the
    widest operands."""
    colours = np.array([[[255, 0, 0], [0, 255, 0]], [[1, 2, 3], [250, 251, 252]]], np.uint8)
    m, o, g = 256, 512, 2          # code = ((a*256)//b - 512) >> 2
    top = (1 << 40) - 1
    recs = [  # (a, b, id, back, valid)
        (1, 1, 0, 0, 0),            # no hit: background
        (1, 1, 0, 0, 1), (1, 1, 0, 1, 1), (5, 3, 1, 0, 1), (5, 3, 1, 1, 1),
        (2, 1, 0, 0, 1),            # (512 - 512) >> 2 = 0: nearest grey
        (3, 1, 0, 0, 1),            # 256 >> 2 = 64
        (1, 2, 0, 0, 1),            # negative: clamped to 0
        (6, 1, 1, 0, 1),            # 1024 >> 2 = 256: clamped to 255
        (top, 1, 1, 0, 1), (top, top, 0, 1, 1), (1, top, 1, 1, 1),
        (2 * 4 + 1, 4, 0, 0, 1),    # (2.25 * 256 - 512) >> 2 = 16
    ]
    a, b, ids, back, valid = (np.array(v) for v in zip(*recs))
    back, valid = back.astype(bool), valid.astype(bool)
    got = shader_case(mode, a, b, ids, back, valid, colours, (m, o, g))
    assert np.array_equal(got, shade_model(mode, a, b, ids, back, valid, colours, (m, o, g)))


# ------------------------------------------------------------------ FrameBufferReader

@pytest.mark.parametrize("mode,size", [
    (MODE_640x480_60, (256, 128)),                              # scale 2, centred
    (VideoMode("96x40", 25.0, 96, 2, 2, 2, 40, 1, 1, 1), (30, 12)),   # scale 2, odd margins
    (VideoMode("16x8", 25.0, 16, 2, 2, 2, 8, 1, 1, 1), (16, 8)),      # scale 1, no margin
])
def test_frame_buffer_reader_scales_and_centres(mode, size):
    w, h = size
    rd = FrameBufferReader(w, h, mode)
    scale, x0, y0 = rd.scale, rd.x0, rd.y0
    assert w * scale <= mode.h_active < 2 * w * scale or h * scale * 2 > mode.v_active
    assert x0 == (mode.h_active - w * scale) // 2 and y0 == (mode.v_active - h * scale) // 2
    rng = np.random.default_rng(w)
    fb = rng.integers(0, 1 << 16, w * h)
    # every column and row at the frame's edges and a few inside, and some outside
    xs = sorted({0, max(0, x0 - 1), x0, x0 + 1, x0 + w * scale - 1, x0 + w * scale,
                 mode.h_active - 1, mode.h_total - 1, x0 + (w // 2) * scale})
    ys = sorted({0, max(0, y0 - 1), y0, y0 + h * scale - 1, y0 + h * scale,
                 mode.v_active - 1, mode.v_total - 1, y0 + (h // 2) * scale + 1})
    points = [(x, y) for y in ys for x in xs]
    got = []

    async def tb(ctx):
        # after the clock edge that follows point k, the pixel register holds point
        # k - (latency - 1): ``latency`` edges from a raster position to its pixel
        for k in range(len(points) + rd.latency - 1):
            if k < len(points):
                ctx.set(rd.x, points[k][0])
                ctx.set(rd.y, points[k][1])
            # the frame buffer: a synchronous read, the word of last cycle's address
            addr = ctx.get(rd.fb.addr)
            await ctx.tick()
            ctx.set(rd.fb.data, int(fb[addr]))
            if k >= rd.latency - 1:
                got.append(tuple(int(ctx.get(getattr(rd.pixel, c))) for c in "rgb"))
    simulate(rd, tb)
    for (x, y), pix in zip(points, got):
        fx, fy = (x - x0) // scale, (y - y0) // scale
        inside = x >= x0 and y >= y0 and fx < w and fy < h
        want = tuple(model.unpack_pixel(np.array([fb[fy * w + fx]], np.uint16))[0]) \
            if inside else (0, 0, 0)
        assert pix == tuple(int(v) for v in want), (x, y)


@pytest.mark.parametrize("n_leaves,branching,depth", [(1, 4, 1), (4, 4, 1), (16, 4, 2),
                                                      (36, 4, 2), (56, 4, 2), (200, 4, 2)])
def test_fan_out_reaches_every_leaf_within_two_stages(n_leaves, branching, depth):
    """The registered fan-out tree: at most two flip-flop stages (a three-stage tree of
    TRELLIS_FFs stops yosys; the tree widens instead), each leaf the source's value that
    many clocks later, no flip-flop driving more than the widened branching."""
    from amaranth import Module, Signal
    from crema_hw.gateware.fanout import (MAX_FAN_OUT_DEPTH, fan_out, fan_out_branching,
                                          fan_out_depth)
    assert fan_out_depth(n_leaves, branching) == depth <= MAX_FAN_OUT_DEPTH
    b = fan_out_branching(n_leaves, branching)
    assert b >= branching and b ** depth >= n_leaves
    assert b == branching or (b - 1) ** MAX_FAN_OUT_DEPTH < n_leaves    # no wider than needed
    m = Module()
    src = Signal(8)
    leaves = fan_out(m, src, n_leaves, branching=branching)
    seen = []

    async def tb(ctx):
        for k in range(6):
            ctx.set(src, 17 * k + 3)
            await ctx.tick()
            seen.append([ctx.get(x) for x in leaves])
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    for k in range(depth - 1, 6):
        assert seen[k] == [17 * (k - depth + 1) + 3] * n_leaves


@pytest.mark.parametrize("n_leaves,branching,depth", [(1, 4, 1), (4, 4, 1), (5, 4, 2),
                                                    (32, 4, 3), (17, 2, 5)])
def test_fan_in_any_is_the_or_some_clocks_late(n_leaves, branching, depth):
    """The registered fan-in tree (the three-MAC engine's ``hold`` and ``busy``): its
    output is the OR of random leaf bits exactly :func:`fan_in_depth` clocks earlier."""
    from amaranth import Module, Signal
    from crema_hw.gateware.fanout import fan_in_any, fan_in_depth
    assert fan_in_depth(n_leaves, branching) == depth
    rng = np.random.default_rng(n_leaves)
    m = Module()
    leaves = [Signal(name=f"leaf{i}") for i in range(n_leaves)]
    out = fan_in_any(m, leaves, branching=branching)
    bits = rng.random((40, n_leaves)) < 0.5 / n_leaves
    seen = []

    async def tb(ctx):
        for row in bits:
            for leaf, b in zip(leaves, row):
                ctx.set(leaf, int(b))
            seen.append(ctx.get(out))
            await ctx.tick()
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    want = bits.any(axis=1)
    assert any(want) and not all(want)
    assert seen[depth:] == [int(v) for v in want[:-depth]]
    with pytest.raises(ValueError, match="branching of at least 2"):
        fan_in_any(Module(), leaves, branching=1)


# ------------------------------------------------------------------ delay_line

@pytest.mark.parametrize("n", [0, 1, 3])
@pytest.mark.parametrize("gated", [False, True])
def test_delay_line_holds_each_value_n_clocks(n, gated):
    """Element i of a delay line is the input i + 1 clocks (enabled clocks, when gated)
    ago: a random input stream against a Python list."""
    from amaranth import Module, Signal, signed
    from crema_hw.gateware.pipeline import delay_line
    m = Module()
    x = Signal(signed(7))
    en = Signal()
    stages = delay_line(m, x, n, name="d", en=en if gated else None)
    assert len(stages) == n and all(s.shape() == signed(7) for s in stages)
    rng = np.random.default_rng(n)
    xs = [int(v) for v in rng.integers(-64, 64, 60)]
    ens = [bool(v) for v in rng.random(60) < 0.6] if gated else [True] * 60
    seen = []

    async def tb(ctx):
        for v, e in zip(xs, ens):
            ctx.set(x, v)
            ctx.set(en, e)
            await ctx.tick()
            seen.append([ctx.get(s) for s in stages])

    from simutil import run
    if n:
        run(m, tb)
        history = [0] * n
        for v, e, got in zip(xs, ens, seen):
            if e:
                history = [v] + history[:-1]
            assert got == history
    with pytest.raises(ValueError, match="at least 0"):
        delay_line(Module(), x, -1, name="bad")


# ------------------------------------------------------------------ StreamRegister

@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans(), st.integers(0, 255)),
                min_size=1, max_size=80))
def test_stream_register_passes_every_payload_in_order(steps):
    """The register slice against its twin, the identity: under random valid and ready
    patterns every payload taken on ``i`` leaves on ``o`` once, in order; neither
    ``i.ready`` nor ``o.valid`` follows the other side within a clock; with ``o`` always
    ready a payload a clock passes, one clock later."""
    from crema_hw.gateware.pipeline import StreamRegister
    from simutil import run
    dut = StreamRegister(8)
    sent, recv = [], []

    async def tb(ctx):
        for valid, ready, value in steps + [(False, True, 0)] * 3:
            ctx.set(dut.i.valid, valid)
            ctx.set(dut.i.payload, value)
            ctx.set(dut.o.ready, ready)
            # the handshake seen at this clock's edge
            i_ready, o_valid = ctx.get(dut.i.ready), ctx.get(dut.o.valid)
            ctx.set(dut.o.ready, not ready)
            ctx.set(dut.i.valid, not valid)
            assert (ctx.get(dut.i.ready), ctx.get(dut.o.valid)) == (i_ready, o_valid)
            ctx.set(dut.o.ready, ready)
            ctx.set(dut.i.valid, valid)
            if valid and i_ready:
                sent.append(value)
            if ready and o_valid:
                recv.append(ctx.get(dut.o.payload))
            await ctx.tick()
    run(dut, tb)
    assert recv == sent


def test_stream_register_passes_a_payload_a_clock_when_always_ready():
    from crema_hw.gateware.pipeline import StreamRegister
    from simutil import run
    dut = StreamRegister(8)
    seen = []

    async def tb(ctx):
        ctx.set(dut.o.ready, 1)
        ctx.set(dut.i.valid, 1)
        for t in range(20):
            ctx.set(dut.i.payload, t)
            assert ctx.get(dut.i.ready)
            seen.append(ctx.get(dut.o.payload) if ctx.get(dut.o.valid) else None)
            await ctx.tick()
    run(dut, tb)
    lat = StreamRegister.latency
    assert seen == [None] * lat + list(range(20 - lat))
