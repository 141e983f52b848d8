"""NanoProcessor and MAC in simulation, bit-exact against the golden model."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

from crema_hw import model
from crema_hw.gateware import MAC, NanoProcessor
from crema_hw.widths import capacity_widths
from simutil import load_slot, model_records, read_hit, run, same, slot_words, setup_and_wait


# ------------------------------------------------------------------ MAC

@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(-(1 << 17), (1 << 17) - 1),
                          st.integers(-(1 << 11), (1 << 11) - 1),
                          st.sampled_from([MAC.ZERO, MAC.SELF]), st.booleans()),
                min_size=1, max_size=12),
       st.sampled_from([1, 2]), st.booleans())
def test_mac_accumulates_exactly(ops, pipeline, retime):
    """Every operation's accumulator, one a clock; with ``retime`` (a register on each
    side of the multiplier) the same results two clocks later."""
    dut = MAC(18, 12, 40, pipeline=pipeline, retime=retime)
    assert dut.latency == pipeline + 1 + 2 * retime
    assert run_mac(dut, ops) == mac_reference(ops)


def mac_reference(ops):
    """The accumulator after each ``(a, b, base, sub)`` operation."""
    want, acc = [], 0
    for a, b, base, sub in ops:
        start = 0 if base == MAC.ZERO else acc
        acc = start - a * b if sub else start + a * b
        want.append(acc)
    return want


def run_mac(dut, ops):
    """Feed ``ops`` one a clock; the accumulator at each ``done``."""
    got = []

    async def tb(ctx):
        for op in ops + [None] * dut.latency:
            ctx.set(dut.valid, op is not None)
            if op is not None:
                a, b, base, sub = op
                ctx.set(dut.a, a)
                ctx.set(dut.b, b)
                ctx.set(dut.base, base)
                ctx.set(dut.sub, sub)
            await ctx.tick()
            if ctx.get(dut.done):
                got.append(ctx.get(dut.acc))
    run(dut, tb)
    return got


@settings(max_examples=200, deadline=None)
@given(st.data(), st.sampled_from([(25, 30), (18, 18), (36, 12), (40, 19), (49, 17), (64, 34),
                                   (72, 25)]), st.booleans(),
       st.sampled_from([1, 2]), st.booleans())
def test_split_product_mac_accumulates_exactly(data, widths, signed_operands, pipeline,
                                               retime):
    """Partial products of at most 18 x 18 bits, registered and summed: the same results
    as one product, one clock later (three with ``retime``); operands at their extremes
    included. Widths up to the 16-bit shadow pass's (a 64-bit direction times a 34-bit
    edge term: four by two pieces)."""
    wa, wb = widths
    dut = MAC(wa, wb, wa + wb + 8, signed_operands=signed_operands, pipeline=pipeline,
              split_product=True, retime=retime)
    assert dut.latency == pipeline + 2 + 2 * retime

    def operand(w):
        lo, hi = (-(1 << (w - 1)), (1 << (w - 1)) - 1) if signed_operands else (0, (1 << w) - 1)
        return st.one_of(st.sampled_from([lo, hi, 0, -1 if signed_operands else 1]),
                         st.integers(lo, hi))
    ops = data.draw(st.lists(st.tuples(operand(wa), operand(wb),
                                       st.sampled_from([MAC.ZERO, MAC.SELF]), st.booleans()),
                             min_size=1, max_size=8))
    assert run_mac(dut, ops) == mac_reference(ops)


def test_split_product_pieces_fit_one_multiplier_each():
    for width in range(1, 80):
        for is_signed in (False, True):
            pieces = MAC.pieces(width, is_signed)
            assert sum(w for _, w, _ in pieces) == width
            assert all(w <= 17 for _, w, s in pieces if not s)
            assert all(w <= 18 for _, w, s in pieces if s)
            assert [s for _, _, s in pieces] == [False] * (len(pieces) - 1) + [is_signed]


def test_mac_cascade_and_limb_shifts():
    macs = [MAC(8, 8, 24, signed_operands=False, shifts=(0, 8)) for _ in range(2)]
    from amaranth import Module
    top = Module()
    top.submodules.m0, top.submodules.m1 = macs
    top.d.comb += macs[1].chain.eq(macs[0].sum)

    async def tb(ctx):
        ctx.set(macs[0].a, 200); ctx.set(macs[0].b, 3); ctx.set(macs[0].valid, 1)
        ctx.set(macs[0].shift, 1)                        # 200*3 << 8
        ctx.set(macs[1].a, 7); ctx.set(macs[1].b, 9); ctx.set(macs[1].valid, 1)
        ctx.set(macs[1].base, MAC.CHAIN); ctx.set(macs[1].sub, 1)
        await ctx.tick()
        ctx.set(macs[0].valid, 0); ctx.set(macs[1].valid, 0)
        await ctx.tick()
        assert ctx.get(macs[1].acc) == (600 << 8) - 63
    run(top, tb)


def test_mac_rejects_bad_parameters():
    with pytest.raises(ValueError, match="pipeline"):
        MAC(8, 8, 20, pipeline=3)
    with pytest.raises(ValueError, match="a_width"):
        MAC(0, 8, 20)


# ------------------------------------------------------------------ NanoProcessor

def simulate_np(widths, slots, ids, eyes_and_rays, macs=1):
    """Run one NP through several (slot, eye, rays) frames; return records and latencies."""
    dut = NanoProcessor(widths, macs=macs)
    out = []

    async def tb(ctx):
        for (slot, sid), (eye, rays) in zip(zip(slots, ids), eyes_and_rays):
            fold = model.slot_folds(np.asarray([slot]))[0]
            await load_slot(ctx, dut, slot_words(slot, sid, fold))
            assert await setup_and_wait(ctx, dut, eye) == dut.setup_cycles
            K = dut.clocks_per_ray
            got, starts = [], []
            for cyc in range(len(rays) * K + dut.latency + 1):
                r = cyc // K
                start = cyc % K == 0 and r < len(rays)
                ctx.set(dut.start, start)
                if start:
                    starts.append(cyc)
                    for c in range(3):
                        ctx.set(dut.d[c], int(rays[r][c]))
                if ctx.get(dut.out_stb):
                    got.append((cyc, read_hit(ctx, dut.out)))
                await ctx.tick()
            assert [g[0] - s for g, s in zip(got, starts)] == [dut.latency] * len(rays)
            out.append([g[1] for g in got])
    run(dut, tb)
    return out


def check_np(widths, frames, macs=1):
    """frames: list of (slot (4,3), ids (2,), eye (3,), rays (R,3))."""
    got = simulate_np(widths, [f[0] for f in frames], [f[1] for f in frames],
                      [(f[2], f[3]) for f in frames], macs)
    for (slot, sid, eye, rays), g in zip(frames, got):
        want = model_records(model.trace(np.asarray([slot]), np.asarray([sid]),
                                         np.asarray(eye), np.asarray(rays)))
        assert len(g) == len(want)
        for k, (gh, wm) in enumerate(zip(g, want)):
            assert same(gh, wm), (k, gh, wm)
    return got


WIDE = capacity_widths(12, 12, 8)


def aimed_rays(slot, eye, rng, n=12):
    """Rays through the triangles' centroids, vertices, shared-edge points, and random."""
    a, b, c, d = (np.asarray(v) for v in slot)
    eye = np.asarray(eye)
    targets = [3 * (a + b + c) - 9 * eye, 3 * (c + b + d) - 9 * eye, (b + c) - 2 * eye,
               a - eye, b - eye, c - eye, d - eye, (a + b) - 2 * eye]
    rays = [t for t in targets]
    rays += list(rng.integers(-2047, 2048, (max(0, n - len(rays)), 3)))
    rays = np.array(rays, np.int64)
    # keep within the capacity direction range by halving (keeps the direction)
    while np.abs(rays).max() > 2047:
        big = np.abs(rays).max(axis=1) > 2047
        rays[big] //= 2
    return rays


@pytest.mark.parametrize("macs", [1, 3])
def test_np_matches_model_on_aimed_and_random_rays(macs):
    rng = np.random.default_rng(macs)
    frames = []
    for _ in range(3):
        slot = rng.integers(-2047, 2048, (4, 3))
        eye = rng.integers(-2047, 2048, 3)
        frames.append((slot, (5, 2), eye, aimed_rays(slot, eye, rng)))
    got = check_np(WIDE, frames, macs)
    assert sum(r[0] for g in got for r in g) > 5     # plenty of hits were tested


coord = st.integers(-2047, 2047)
pt = st.tuples(coord, coord, coord)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.tuples(pt, pt, pt, pt), pt, st.sampled_from([(0, 1), (1, 0), (3, -1)]),
       st.integers(0, 2**32 - 1), st.sampled_from([1, 3]))
def test_np_matches_model_random(slot, eye, sid, seed, macs):
    rng = np.random.default_rng(seed)
    check_np(WIDE, [(np.array(slot), sid, np.array(eye),
                     aimed_rays(np.array(slot), eye, rng, n=10))], macs)


def test_np_directed_cases():
    """Shared edge, shared vertex, parallel ray, degenerate slot, coplanar pair, reload."""
    flat = np.array([[0, 0, 0], [400, 0, 0], [0, 400, 0], [400, 400, 0]])
    roof = np.array([[0, 0, 0], [400, 0, 0], [0, 400, 0], [400, 400, 300]])
    degenerate = np.array([[0, 0, 0], [100, 100, 100], [200, 200, 200], [300, 300, 300]])
    eye = np.array([100, 50, 900])
    rays = np.array([
        np.array([400, 400, 0]) - 2 * eye,                # through the shared edge midpoint
        [0, 400, 0] - eye,                               # through shared vertex C
        [1, 0, 0], [3, 1, 0],                            # parallel to the flat pair's plane
        [0, 0, -1], [150, 150, -900],                    # straight down, into the pair
    ])
    parallel_eye = np.array([-300, 100, 0])              # in the plane z = 0
    frames = [(flat, (4, 2), eye, rays), (roof, (4, 2), eye, rays),
              (roof, (2, 4), eye, rays), (flat, (1, 7), parallel_eye, rays[2:4]),
              (degenerate, (0, 1), eye, rays), (flat, (0, -1), np.array([50, 20, -700]), rays)]
    got = check_np(WIDE, frames)
    assert got[0][0][0] and got[0][0][3] == 2        # shared edge: hit, lower id
    assert not any(r[0] for r in got[3])             # parallel: no hit
    assert not any(r[0] for r in got[4])             # degenerate: no hit


def test_np_extreme_magnitudes_at_capacity_widths():
    w = capacity_widths(10, 10, 4)
    m = (1 << 9) - 1
    slot = np.array([[-m - 1, -m - 1, -m - 1], [m, -m - 1, m], [-m - 1, m, m], [m, m, -m - 1]])
    eye = np.array([m, m, m])
    dm = (1 << 9) - 1
    rays = np.array([[-dm, -dm, -dm], [-dm - 1, -dm - 1, -dm], [-dm, -1, -dm - 1],
                     [-1, -dm - 1, -5], [-dm, -dm, -dm - 1]])
    check_np(w, [(slot, (3, 1), eye, rays), (slot, (1, 3), -eye - 1, -rays - 1)])


def test_np_parameters():
    with pytest.raises(ValueError, match="1 or 3"):
        NanoProcessor(WIDE, macs=2)
    assert NanoProcessor(WIDE, macs=1).clocks_per_ray == 15
    assert NanoProcessor(WIDE, macs=3).clocks_per_ray == 5


@pytest.mark.parametrize("macs", [1, 3])
def test_np_at_the_scenes_own_widths_reaches_every_top_bit(tmp_path, macs):
    """A scene's own derived widths (not capacity widths), and for each datapath width the
    slot and the direction that attain it (the widths are exact: every bound is reached at
    a corner of the image's direction box): the simulated processor then holds values that
    need every bit of ``e``, ``a``, ``s``, ``b`` and ``d``, and agrees with the model."""
    from conftest import star_mesh, write_scene
    from crema_hw.scene import load_scene, quantise
    from crema_hw.widths import derive_widths, direction_box, signed_width
    qs = quantise(load_scene(write_scene(tmp_path, star_mesh(8), width=32, height=16,
                                         coord_bits=9, dir_bits=9)))
    w = derive_widths(qs)
    lo, hi = direction_box(qs)
    corners = np.array([[(lo, hi)[(k >> c) & 1][c] for c in range(3)] for k in range(8)],
                       np.int64)
    e, a = model.frame_setup(qs.slots, qs.eye)

    def forms(slots_e, d):
        """Every value the s and b registers hold: the five edge volumes and the partial
        and final sums of both denominators, (rays, slots, 9)."""
        sv = model.edge_volumes(slots_e, d)
        b = model.denominators(sv)
        return np.concatenate([sv, (sv[..., 0] + sv[..., 1])[..., None],
                               (sv[..., 3] - sv[..., 1])[..., None], b], axis=-1)
    f = forms(e, corners)
    slot_s = int(np.abs(f[..., :5]).max(axis=(0, 2)).argmax())
    slot_b = int(np.abs(f[..., 5:]).max(axis=(0, 2)).argmax())
    slot_e = int(np.abs(e).reshape(len(qs.slots), -1).max(-1).argmax())
    slot_a = int(np.abs(a).max(-1).argmax())
    slots = sorted({slot_s, slot_b, slot_e, slot_a})
    all_rays = model.ray_directions(qs.rays)
    rng = np.random.default_rng(macs)
    frames = []
    for k in slots:
        rays = list(corners) + [all_rays[i] for i in rng.choice(len(all_rays), 8,
                                                               replace=False)]
        # and image rays that pass through the slot (the model says they hit it)
        one = model.trace(qs.slots[k:k + 1], qs.slot_ids[k:k + 1], qs.eye, all_rays)
        rays += [all_rays[i] for i in np.flatnonzero(one.valid)[:4]]
        frames.append((qs.slots[k], qs.slot_ids[k], qs.eye, np.array(rays, np.int64)))
    got = check_np(w, frames, macs)
    hits = sum(r[0] for g in got for r in g)
    want_hits = sum(int(model.trace(fr[0][None], np.asarray(fr[1])[None], fr[2],
                                    fr[3]).valid.sum()) for fr in frames)
    assert hits == want_hits >= 4                         # and hits were tested
    tested = np.array(slots)
    held = forms(e[tested], corners)
    for name, v, width in (("e", e[tested], w.e), ("a", a[tested], w.a),
                           ("s", held[..., :5], w.s), ("b", held, w.b), ("d", corners, w.d)):
        assert signed_width(v.min(), v.max()) == width, name   # every bit is exercised
