"""Video path in simulation: VGA timing, TMDS against its golden model, pattern via DVI."""

import random

import pytest
from amaranth import Module

from crema_hw import model
from crema_hw.gateware import video
from crema_hw.gateware.video import (DVIEncoder, MODE_640x480_60, TMDSEncoder,
                                     VGATiming, VideoMode)
from simutil import run


def test_640x480_mode_is_the_standard():
    md = MODE_640x480_60
    assert (md.h_active, md.h_front, md.h_sync, md.h_back, md.h_total) == (640, 16, 96, 48, 800)
    assert (md.v_active, md.v_front, md.v_sync, md.v_back, md.v_total) == (480, 10, 2, 33, 525)
    assert not md.h_sync_positive and not md.v_sync_positive
    assert abs(md.frame_rate - 59.52) < 0.01
    with pytest.raises(ValueError):
        VideoMode("bad", 25.0, 0, 1, 1, 1, 1, 1, 1, 1)


def _runs(seq):
    """Run-length encode a list of 0/1."""
    out = []
    for v in seq:
        if out and out[-1][0] == v:
            out[-1][1] += 1
        else:
            out.append([v, 1])
    return [tuple(r) for r in out]


@pytest.mark.slow
def test_vga_timing_one_full_640x480_frame():
    dut = VGATiming(MODE_640x480_60)
    md = dut.mode
    hs, de_line, vs_by_line, starts = [], [], [], 0

    async def tb(ctx):
        nonlocal starts
        for cyc in range(md.h_total * md.v_total + 1):
            x, y = ctx.get(dut.x), ctx.get(dut.y)
            if ctx.get(dut.frame_start):
                starts += 1
                assert cyc in (0, md.h_total * md.v_total)
            if y == 0:
                hs.append(ctx.get(dut.hsync))
                de_line.append(ctx.get(dut.active))
            if x == 0:
                vs_by_line.append(ctx.get(dut.vsync))
            if y >= md.v_active:
                assert not ctx.get(dut.active)
            await ctx.tick()
    run(dut, tb)
    # line: 640 active, 16 front porch, 96 sync (low), 48 back porch
    assert _runs(de_line[:800]) == [(1, 640), (0, 160)]
    assert _runs(hs[:800]) == [(1, 656), (0, 96), (1, 48)]
    # frame: 480 active lines, 10 front porch, 2 sync lines (low), 33 back porch
    assert _runs(vs_by_line[:525]) == [(1, 490), (0, 2), (1, 33)]
    assert starts == 2


def test_tmds_encoder_matches_model_in_many_disparity_states():
    dut = TMDSEncoder()
    rng = random.Random(1)
    # every byte, preceded by random bytes so it meets many running disparities
    seq = []
    for rep in range(6):
        values = list(range(256))
        rng.shuffle(values)
        for v in values:
            for _ in range(rng.randrange(0, 3)):
                seq.append((rng.randrange(256), 0, 1))
            seq.append((v, 0, 1))
        seq += [(0, c, 0) for c in range(4)]
    seen_states = set()

    async def tb(ctx):
        disparity = 0
        for data, c, de in seq:
            ctx.set(dut.data, data)
            ctx.set(dut.c, c)
            ctx.set(dut.de, de)
            seen_states.add((data, disparity))
            word, disparity = model.tmds_encode(data, c, de, disparity)
            await ctx.tick()
            assert ctx.get(dut.symbol) == word
            assert ctx.get(dut.disparity) == disparity
            assert abs(disparity) <= 10
    run(dut, tb)
    assert len({d for _, d in seen_states}) >= 7       # several disparity states met
    assert {v for v, _ in seen_states} == set(range(256))


def test_tmds_decode_inverts_encode():
    disparity = 0
    for v in list(range(256)) * 3:
        word, disparity = model.tmds_encode(v, 0, 1, disparity)
        assert model.tmds_decode(word) == ("data", v)
    for c in range(4):
        assert model.tmds_decode(model.tmds_encode(0, c, 0, 5)[0]) == ("control", c)


SMALL = VideoMode("64x24", 25.0, 64, 4, 8, 4, 24, 2, 2, 3)


@pytest.mark.slow
@pytest.mark.parametrize("mode,frames", [(SMALL, 3), (MODE_640x480_60, 1)])
def test_pattern_through_dvi_decodes_to_pattern_pixels(mode, frames):
    m = Module()
    m.submodules.timing = timing = VGATiming(mode)
    m.submodules.pattern = pattern = video.TestPattern(mode)   # (not a pytest class)
    m.submodules.dvi = dvi = DVIEncoder()
    m.d.comb += [pattern.x.eq(timing.x), pattern.y.eq(timing.y), dvi.pixel.eq(pattern.pixel),
                 dvi.de.eq(timing.active), dvi.hsync.eq(timing.hsync),
                 dvi.vsync.eq(timing.vsync)]
    errors, checked, syncs = [], 0, set()

    async def tb(ctx):
        nonlocal checked
        prev = None
        for cyc in range(frames * mode.h_total * mode.v_total + 1):
            # lanes show, one clock late, the symbols of the previous pixel
            if prev is not None:
                x, y, f, de, hs, vs = prev
                lanes = [ctx.get(dvi.lanes[i]) for i in range(3)]
                dec = [model.tmds_decode(w) for w in lanes]
                if de:
                    want = model.pattern_pixel(x, y, f, mode.h_active, mode.v_active)
                    got = (dec[2][1], dec[1][1], dec[0][1])
                    if not all(k == "data" for k, _ in dec) or got != want:
                        errors.append((x, y, f, got, want))
                    checked += 1
                else:
                    assert dec[0] == ("control", hs | (vs << 1))
                    assert dec[1] == ("control", 0) and dec[2] == ("control", 0)
                    syncs.add((hs, vs))
            f = cyc // (mode.h_total * mode.v_total)
            prev = (ctx.get(timing.x), ctx.get(timing.y), f, ctx.get(timing.active),
                    ctx.get(timing.hsync), ctx.get(timing.vsync))
            await ctx.tick()
    run(m, tb)
    assert not errors, errors[:5]
    assert checked == frames * mode.h_active * mode.v_active
    assert len(syncs) >= 3
