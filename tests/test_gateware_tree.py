"""Selector, SelectorTree and Grid in simulation, bit-exact against the golden model."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crema_hw import model
from crema_hw.gateware import Grid, SelectorTree
from crema_hw.gateware.selector import plan_limbs
from crema_hw.scene import load_scene, quantise
from crema_hw.widths import GridConfig, derive_widths
from simutil import load_slots_and_setup, model_records, read_hit, run, same
from conftest import star_mesh, write_scene

AW, BW, IW = 33, 35, 7
rec = st.one_of(st.just((False, 0, 0, 0, False)),
                st.tuples(st.just(True), st.integers(1, (1 << AW) - 1),
                          st.integers(1, (1 << BW) - 1), st.integers(0, (1 << IW) - 1),
                          st.booleans()))


def model_select(left, right, compare_bits=None):
    to = lambda r: model.Hit(np.array([r[0]]), np.array([r[1]]), np.array([r[2]]),
                             np.array([r[3] if r[0] else -1]), np.array([r[4]]))
    return model_records(model.selector(to(left), to(right), compare_bits))[0]


def run_tree(n, leaves_per_round, cycles, compare_bits=None):
    dut = SelectorTree(n, AW, BW, IW, cycles=cycles, compare_bits=compare_bits)
    return run_selecting(dut, leaves_per_round, cycles)


def run_selecting(dut, leaves_per_round, cycles):
    """Rounds of leaves into a SelectorTree (or a Selector: its ``left`` and ``right``),
    one round every ``cycles`` clocks; each round's result ``latency`` clocks later."""
    out = []

    async def tb(ctx):
        rounds = len(leaves_per_round)
        for cyc in range((rounds + getattr(dut, "stages", 1) + 1) * cycles):
            r = cyc // cycles
            tick = cyc % cycles == 0
            ctx.set(dut.tick, tick)
            if tick and r < rounds:
                ports = dut.leaves if hasattr(dut, "leaves") else (dut.left, dut.right)
                for i, leaf in enumerate(leaves_per_round[r]):
                    for f, v in zip(("valid", "a", "b", "id", "back"), leaf):
                        ctx.set(getattr(ports[i], f), v)
            # the result of round r shows `latency` cycles after its tick
            rr = (cyc - dut.latency) / cycles
            if rr == int(rr) and 0 <= rr < rounds:
                out.append(read_hit(ctx, dut.out))
            await ctx.tick()
    run(dut, tb)
    return out


def tree_model(leaves, compare_bits=None):
    arr = lambda k: np.array([[l[k] for l in leaves]])
    h = model.Hit(arr(0).astype(bool), arr(1), arr(2),
                  np.where(arr(0).astype(bool), arr(3), -1), arr(4).astype(bool))
    return model_records(model.tree_reduce(h, compare_bits))[0]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(rec, rec), min_size=1, max_size=4),
       st.sampled_from([None, 17, 8]), st.sampled_from([15, 5]))
def test_selector_is_eq3(pairs, compare_bits, cycles):
    got = run_tree(2, [list(p) for p in pairs], cycles, compare_bits)
    for (l, r), g in zip(pairs, got):
        assert same(g, model_select(l, r, compare_bits))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(rec, rec), min_size=1, max_size=4))
def test_retimed_selector_is_eq3_two_clocks_later(pairs):
    """The three-MAC unit's compare: a register on each side of its multiplier, the same
    limbs, two clocks more, within the fifteen."""
    from crema_hw.gateware import Selector
    plain = Selector(AW, BW, IW, cycles=15)
    dut = Selector(AW, BW, IW, cycles=15, retime=True)
    assert dut.latency == plain.latency + 2 <= 15
    assert dut.latency == Selector.latency_for(AW, BW, 15, retime=True)
    assert (dut.na, dut.nb) == (plain.na, plain.nb)
    got = run_selecting(dut, [list(p) for p in pairs], 15)
    for (l, r), g in zip(pairs, got):
        assert same(g, model_select(l, r))


def test_selector_exact_ties_and_invalid_inputs():
    same_t = [(True, 6, 4, 9, False), (True, 3, 2, 4, True)]      # t = 1.5 both: id 4 wins
    cases = [same_t, same_t[::-1], [(False, 0, 0, 0, 0), (True, 5, 7, 3, 0)],
             [(True, 5, 7, 3, 0), (False, 0, 0, 0, 0)], [(False, 0, 0, 1, 0)] * 2,
             [(True, (1 << AW) - 1, 1, 1, 0), (True, 1, (1 << BW) - 1, 2, 0)]]
    got = run_tree(2, cases, 15)
    assert got[0][3] == 4 and got[1][3] == 4
    assert got[2][3] == 3 and got[3][3] == 3 and not got[4][0]
    assert got[5][3] == 2
    for c, g in zip(cases, got):
        assert same(g, model_select(*c))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(rec, rec), min_size=1, max_size=4))
def test_serial_selector_is_eq3(pairs):
    """The four-MAC unit's compare, shift and add in LUTs: the same records as the model's
    selector, one compare every :attr:`latency` clocks, its output fed to nothing."""
    from crema_hw.gateware.selector import SerialSelector
    dut = SerialSelector(AW, BW, IW)
    assert dut.latency == SerialSelector.latency_for(AW, BW) == BW + 3
    got = run_selecting(dut, [list(p) for p in pairs], dut.latency)
    for (l, r), g in zip(pairs, got):
        assert same(g, model_select(l, r))


def test_serial_selector_ties_extremes_and_invalid_inputs():
    """Exact ties (the lower id wins, either side), the largest and smallest operands
    (the difference of the products at its extremes, and one that is zero only in the
    bits shifted out), and invalid inputs."""
    from crema_hw.gateware.selector import SerialSelector
    top_a, top_b = (1 << AW) - 1, (1 << BW) - 1
    same_t = [(True, 6, 4, 9, False), (True, 3, 2, 4, True)]
    cases = [same_t, same_t[::-1],
             [(True, top_a, 1, 1, 0), (True, 1, top_b, 2, 0)],
             [(True, 1, top_b, 2, 0), (True, top_a, 1, 1, 0)],
             [(True, top_a, top_b, 5, 0), (True, top_a, top_b, 3, 1)],
             [(True, top_a, top_b, 3, 0), (True, top_a, top_b - 1, 5, 1)],
             # a_l b_r - a_r b_l = 1 (only the lowest bit differs)
             [(True, 2, 3, 1, 0), (True, 1, 1, 0, 0)], [(True, 1, 1, 0, 0), (True, 2, 3, 1, 0)],
             [(False, 0, 0, 0, 0), (True, 5, 7, 3, 0)], [(True, 5, 7, 3, 0), (False, 0, 0, 0, 0)],
             [(False, 0, 0, 1, 0)] * 2]
    dut = SerialSelector(AW, BW, IW)
    got = run_selecting(dut, cases, dut.latency)
    assert got[0][3] == 4 and got[1][3] == 4 and got[4][3] == 3 and not got[-1][0]
    for c, g in zip(cases, got):
        assert same(g, model_select(*c)), (c, g)
    with pytest.raises(ValueError, match="b_width must be a positive integer"):
        SerialSelector(AW, 0, IW)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6, 7])
def test_tree_any_slot_count_full_throughput(n):
    rng = np.random.default_rng(n)
    rounds = []
    for _ in range(5):
        leaves = []
        for i in range(n):
            if rng.random() < 0.3:
                leaves.append((False, 0, 0, 0, False))
            else:
                leaves.append((True, int(rng.integers(1, 1 << 20)), int(rng.integers(1, 1 << 20)),
                               int(rng.integers(0, 100)), bool(rng.integers(0, 2))))
        if n > 1:   # an exact tie between two leaves
            leaves[-1] = (True, leaves[0][1] * 2, leaves[0][2] * 2, 1, False) if leaves[0][0] \
                else leaves[-1]
        rounds.append(leaves)
    got = run_tree(n, rounds, 5)
    assert len(got) == len(rounds)
    for leaves, g in zip(rounds, got):
        assert same(g, tree_model(leaves)), (leaves, g)


def test_plan_limbs_fits_the_macro_cycle():
    assert plan_limbs(33, 35, 5) == (1, 1, 35, 35, 2)
    assert plan_limbs(33, 35, 6) == (1, 1, 35, 35, 3)
    na, nb, la, lb, lat = plan_limbs(33, 35, 15)
    assert (na, nb, la, lat) == (2, 2, 18, 3)          # one MULT18X18D, Horner's order
    assert 2 * na * nb + lat + 1 <= 15 and la * na >= 33 and lb * nb >= 35
    with pytest.raises(ValueError, match="clocks per ray"):
        plan_limbs(33, 35, 4)


# ------------------------------------------------------------------ Grid

def run_grid(qs, widths, frames, *, macs=1, compare_bits=None, gaps=0):
    """frames: list of (slots, ids, eye, rays). Loads, sets up and streams each frame."""
    n = qs.n_slots if qs is not None else len(frames[0][0])
    dut = Grid(GridConfig(n, widths, 12, 12), macs=macs, compare_bits=compare_bits,
               tag_width=12)
    results = []

    async def tb(ctx):
        for slots, ids, eye, rays in frames:
            assert await load_slots_and_setup(ctx, dut, slots, ids, eye) == dut.setup_cycles
            got, k, cyc, accepted = [], 0, 0, {}
            wait = 0
            while len(got) < len(rays):
                want_send = k < len(rays) and wait == 0
                ctx.set(dut.rays.valid, want_send)
                if want_send:
                    for c in range(3):
                        ctx.set(dut.rays.payload.d[c], int(rays[k][c]))
                    ctx.set(dut.rays.payload.tag, k)
                if ctx.get(dut.hits.valid):
                    tag = ctx.get(dut.hits.payload.tag)
                    got.append((tag, read_hit(ctx, dut.hits.payload.hit), cyc - accepted[tag]))
                if want_send and ctx.get(dut.rays.ready):
                    accepted[k] = cyc
                    k += 1
                    wait = gaps
                elif ctx.get(dut.rays.ready) and wait:
                    wait -= 1
                await ctx.tick()
                cyc += 1
                assert cyc < 100_000
            ctx.set(dut.rays.valid, 0)
            for _ in range(dut.latency + dut.clocks_per_ray):   # drain: nothing spurious
                assert not ctx.get(dut.hits.valid)
                await ctx.tick()
            results.append(got)
    run(dut, tb)
    return dut, results


def check_grid(qs, widths, frames, **kw):
    dut, results = run_grid(qs, widths, frames, **kw)
    for (slots, ids, eye, rays), got in zip(frames, results):
        want = model_records(model.trace(slots, ids, eye, rays, mirror_tree=True,
                                         compare_bits=kw.get("compare_bits")))
        assert [g[0] for g in got] == list(range(len(rays)))        # in order, all present
        assert {g[2] for g in got} == {dut.latency}                 # fixed latency
        for (tag, hw, _), wm in zip(got, want):
            assert same(hw, wm), (tag, hw, wm)
    return dut, results


def widest(*ws):
    return type(ws[0])(**{k: max(getattr(w, k) for w in ws) for k in ws[0].as_dict()})


@pytest.mark.slow
def test_grid_torus_scene_bit_exact_with_reload(torus_scene):
    import dataclasses
    fs, qs = torus_scene
    d = model.ray_directions(qs.rays)
    rays = d[np.r_[0:8, 4100:4124:3, 6000:6020:2, 9000:9030:4]]
    # second frame: the camera moved (new eye), the nano processors redo their setup;
    # the design's widths cover both eyes
    eye2 = qs.eye + np.array([40, -25, 10])
    w = widest(derive_widths(qs), derive_widths(dataclasses.replace(qs, eye=eye2)))
    dut, res = check_grid(qs, w, [(qs.slots, qs.slot_ids, qs.eye, rays),
                                  (qs.slots, qs.slot_ids, eye2, rays)])
    assert dut.clocks_per_ray == 15
    assert sum(r[1][0] for r in res[0]) >= 10


@pytest.mark.parametrize("macs,compare_bits", [(3, None), pytest.param(1, 12, marks=pytest.mark.slow)])
def test_grid_knobs(tmp_path, macs, compare_bits):
    fs = load_scene(write_scene(tmp_path, star_mesh(3, subdivisions=0), width=16, height=8))
    qs = quantise(fs)                                   # 20 triangles -> 10 slots
    w = derive_widths(qs)
    rays = model.ray_directions(qs.rays)[::3]
    dut, _ = check_grid(qs, w, [(qs.slots, qs.slot_ids, qs.eye, rays)], macs=macs,
                        compare_bits=compare_bits, gaps=1)
    assert dut.clocks_per_ray == (5 if macs == 3 else 15)


def test_grid_odd_slot_count_and_new_scene(tmp_path):
    fs = load_scene(write_scene(tmp_path, star_mesh(4, subdivisions=0), width=12, height=8))
    qs = quantise(fs, n_slots=11)
    w = derive_widths(qs)
    rays = model.ray_directions(qs.rays)[::2]
    fs2 = load_scene(write_scene(tmp_path, star_mesh(9, subdivisions=0), width=12, height=8,
                                 name="other"))
    qs2 = quantise(fs2, n_slots=11)
    w2 = derive_widths(qs2)
    wide = widest(w, w2)
    check_grid(qs, wide, [(qs.slots, qs.slot_ids, qs.eye, rays),
                          (qs2.slots, qs2.slot_ids, qs2.eye,
                           model.ray_directions(qs2.rays)[::2])])


#: A 16-bit scene's eq. 3 operands (the widest the campaign reaches: a 48-bit numerator,
#: a 49-bit denominator, 95-bit products).
WIDE_AW, WIDE_BW = 48, 49


def _wide_records(draw_n):
    top_a, top_b = (1 << WIDE_AW) - 1, (1 << WIDE_BW) - 1
    value = st.tuples(st.just(True), st.one_of(st.integers(1, top_a), st.just(top_a)),
                      st.one_of(st.integers(1, top_b), st.just(top_b)),
                      st.integers(0, (1 << IW) - 1), st.booleans())
    return st.lists(st.tuples(value, value), min_size=1, max_size=draw_n)


@settings(max_examples=40, deadline=None)
@given(_wide_records(3), st.sampled_from([15, 5]), st.booleans())
def test_selectors_are_eq3_at_16_bit_widths(pairs, cycles, serial):
    """The limb steps of the widest compares: the selector (15 or 5 clocks, as one and
    three MACs give it) and the serial one at a 16-bit scene's widths, against the model;
    a tie at the top of the range included."""
    from crema_hw.gateware.selector import Selector, SerialSelector
    top = (True, (1 << WIDE_AW) - 1, (1 << WIDE_BW) - 1, 3, False)
    pairs = list(pairs) + [(top, top[:3] + (1, True))]
    if serial:
        dut = SerialSelector(WIDE_AW, WIDE_BW, IW)
        cycles = dut.latency
    else:
        dut = Selector(WIDE_AW, WIDE_BW, IW, cycles=cycles)
    got = run_selecting(dut, [list(p) for p in pairs], cycles)
    assert len(got) == len(pairs)
    for (l, r), g in zip(pairs, got):
        assert same(g, model_select(l, r))
    assert got[-1][3] == 1                        # the exact tie: the lower id
