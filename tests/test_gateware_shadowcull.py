"""The shadow cull (ShadowCull) against its golden twin, crema_hw.model.shadowcull."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.shadowcull import ShadowCull
from crema_hw.model.shadowcull import tile_shadow_masks
from crema_hw.widths import ShadowWidths

from simutil import run

CW = 8          # coordinate width of the cases (signed)
OFFSET = 9      # quotient bits: |X - L| < 2^9 covers every box below


def _shadow(offset=OFFSET):
    # only ``offset`` matters to the shadow cull
    return ShadowWidths(light=None, ds_term=1, compare=1, pl=1, offset=offset)


def run_cull(tiles, boxes, light, units, probe_delay=2):
    """Each tile is ``units`` records ``(hit, lo)``; ``boxes = (lo, hi, used)``. Returns
    each tile's ``(hit, mask, clocks)``: ``clocks`` maps what came (``decided``, each
    ``found`` cluster, ``swept``) to its clock after ``start``."""
    c_lo, c_hi, used = boxes
    n = len(c_lo)
    dut = ShadowCull(n, CW, _shadow(), units, probe_delay)
    words = []
    for lo, hi, u in zip(c_lo, c_hi, used):
        v = 0
        for i, x in enumerate(list(lo) + list(hi)):
            v |= (int(x) & ((1 << CW) - 1)) << (i * CW)
        words.append(v | (int(u) << (6 * CW)))
    out = []

    async def memory(ctx):          # the box port: one clock from address to data
        async for _, _, addr in ctx.tick().sample(dut.box_addr):
            ctx.set(dut.box, words[addr] if addr < len(words) else 0)

    async def tb(ctx):
        for c in range(3):
            ctx.set(dut.light[c], int(light[c]))
        for recs in tiles:
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            clock = 1
            seen, mask, hit = {}, np.zeros(n, bool), None
            queue = [None] * probe_delay + list(recs)
            while True:
                if queue:           # unit 0's record first, one a clock
                    rec = queue.pop(0)
                    ctx.set(dut.probe.hit, int(rec is not None and rec[0]))
                    if rec is not None:
                        for c in range(3):
                            ctx.set(dut.probe.lo[c], int(rec[1][c]))
                if ctx.get(dut.decided):
                    seen["decided"], hit = clock, bool(ctx.get(dut.hit))
                if ctx.get(dut.found):
                    seen[int(ctx.get(dut.index))] = clock
                    mask[ctx.get(dut.index)] = True
                    assert ctx.get(dut.found_mask) == 1 << ctx.get(dut.index)
                else:
                    assert ctx.get(dut.found_mask) == 0
                if ctx.get(dut.swept):
                    seen["swept"] = clock
                if "swept" in seen or (hit is False and not queue):
                    break
                await ctx.tick()
                clock += 1
                assert clock < 10 * n + 100
            ctx.set(dut.probe.hit, 0)
            out.append((hit, mask, seen))
            for _ in range(3):
                await ctx.tick()
    run(dut, tb, memory)
    return dut, out


def twin(tiles, boxes, light, units):
    lo = np.array([[r[1] for r in t] for t in tiles], np.int64).reshape(-1, 3)
    valid = np.array([[r[0] for r in t] for t in tiles], bool).reshape(-1)
    from crema_hw.model.shadowcull import tile_offsets
    h_lo, h_hi, hit = tile_offsets(lo, valid, units)
    return tile_shadow_masks(boxes, light, h_lo, h_hi, hit), hit


def check(tiles, boxes, light, units):
    dut, got = run_cull(tiles, boxes, light, units)
    want, hit = twin(tiles, boxes, light, units)
    for t, (g_hit, g_mask, seen) in enumerate(got):
        assert g_hit == hit[t] and seen["decided"] == dut.decide_clocks
        if hit[t]:
            assert np.array_equal(g_mask, want[t]), (t, g_mask, want[t])
            for i in np.flatnonzero(want[t]):
                assert seen[int(i)] == dut.found_clock(int(i))
            assert seen["swept"] == dut.found_clock(len(want[t]) - 1)
        else:
            assert not g_mask.any() and "swept" not in seen
    return want


coord = st.integers(-(1 << (CW - 1)) + 1, (1 << (CW - 1)) - 1)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord, coord, coord, st.booleans()),
                min_size=1, max_size=9),
       st.tuples(coord, coord, coord),
       st.lists(st.lists(st.tuples(st.booleans(), st.tuples(*[st.integers(-60, 60)] * 3)),
                         min_size=2, max_size=2), min_size=1, max_size=3))
def test_shadow_cull_equals_its_twin_on_random_boxes(raw, light, tiles):
    """Random cluster boxes (some unused, some flat), lights and hit boxes (in any octant
    of the light, straddling it, tiles without hits): the gateware's keep bits are the
    twin's exact hull test, each at :meth:`ShadowCull.found_clock`."""
    lo = np.array([[min(r[i], r[i + 3]) for i in range(3)] for r in raw], np.int64)
    hi = np.array([[max(r[i], r[i + 3]) for i in range(3)] for r in raw], np.int64)
    used = np.array([r[6] for r in raw], bool)
    light = np.array(light, np.int64)
    recs = [[(h, tuple(int(light[c] + o[c]) - int(light[c]) for c in range(3)))
             for h, o in t] for t in tiles]
    check(recs, (lo, hi, used), light, 2)


def test_shadow_cull_directed_cases():
    """Directed: a blocker touching the segment from the light to the hit box is kept and
    one unit away it is left out; a hit box with a face on the light's plane (``k = 0``);
    a tile whose hit box holds the light keeps every box it meets."""
    light = np.array([0, 0, 100])
    # hit boxes [0, 1] x [0, 1] x [0, 1] and [9, 10] x ..., relative to the light z - 100:
    # between z = 50 and 60 the hull reaches x = 10 * 50 / 99 (about 5.05)
    recs = [[(True, (0, 0, -100)), (True, (9, 0, -100))], [(False, (5, 5, 5))] * 2]
    lo = np.array([[5, 0, 50], [6, 0, 50], [-3, -3, 10], [0, 0, 0]], np.int64)
    hi = np.array([[8, 1, 60], [8, 1, 60], [-1, -1, 20], [0, 0, 0]], np.int64)
    used = np.array([True, True, True, True])
    want = check(recs, (lo, hi, used), light, 2)
    assert list(want[0]) == [True, False, False, True] and not want[1].any()
    # the light inside the hit box: everything between
    recs = [[(True, (-2, -2, -2)), (True, (1, 1, 1))]]
    check(recs, (lo, hi, used), light, 2)
    # hit boxes beside the light on each axis (k = 0 on that axis)
    for axis in range(3):
        o = [3, 3, 3]
        o[axis] = 0
        check([[(True, tuple(o)), (True, tuple(-x for x in o))]], (lo, hi, used), light, 2)


def test_shadow_cull_parameters_are_checked():
    with pytest.raises(ValueError):
        ShadowCull(0, CW, _shadow(), 2, 2)
    with pytest.raises(ValueError):
        ShadowCull(4, CW, _shadow(), 0, 2)
