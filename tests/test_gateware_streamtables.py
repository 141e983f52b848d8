"""The streaming engine's memories as components of their own (crema_hw.gateware.streamtables)
against their golden twins: the cull table's rows (initial and loaded), and the slot tables'
edge terms after the per-frame setup against crema_hw.model.nano.frame_setup (eq. 1's
``E_XY = X' x Y'``), for one-, three- and four-MAC layouts, eye and light."""

import numpy as np
import pytest
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.setup import SlotSetup
from crema_hw.gateware.streamtables import CullTable, SlotTables
from crema_hw.gateware.streamtiming import CULL_LATENCY, TABLE_LATENCY
from crema_hw.model.nano import frame_setup
from crema_hw.spec import SLOT_FOLD, SLOT_ID1, SLOT_ID2, SLOT_WORDS
from crema_hw.widths import Widths


def _run(dut, bench, deadline=200_000):
    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run_until(deadline * 1e-6)


@pytest.mark.slow
@settings(max_examples=3)
@given(n_clusters=st.integers(1, 70), data=st.data())
def test_cull_table_reads_its_rows_and_takes_new_ones_from_the_load_bus(n_clusters, data):
    words = -(-n_clusters // 32)
    n_rows = data.draw(st.integers(1, 6))
    row = st.integers(0, (1 << n_clusters) - 1)
    init = data.draw(st.lists(row, min_size=n_rows, max_size=n_rows))
    new = data.draw(st.lists(row, min_size=n_rows, max_size=n_rows))
    dut = CullTable(init, n_clusters, words)
    got = {}

    async def bench(ctx):
        async def read_all(into):
            for r in range(n_rows):
                ctx.set(dut.addr, r)
                for _ in range(CULL_LATENCY):
                    await ctx.tick()
                into.append(ctx.get(dut.row))
        got["init"] = []
        await read_all(got["init"])
        # the ROM's order: row by row, word 0 first, cluster 0 in bit 0 of word 0
        for addr, w in enumerate(w for r in new for w in
                                 ((r >> (32 * k)) & 0xFFFFFFFF for k in range(words))):
            ctx.set(dut.cull_en, 1)
            ctx.set(dut.cull_addr, addr)
            ctx.set(dut.data, w - (1 << 32) if w >> 31 else w)
            await ctx.tick()
        ctx.set(dut.cull_en, 0)
        got["new"] = []
        await read_all(got["new"])
    _run(dut, bench)
    assert got["init"] == init and got["new"] == new


def _widths(coord):
    e = 2 * coord + 3
    return Widths(coord=coord, xp=coord + 1, e_prod=2 * coord + 2, e=e, a_acc=3 * coord + 5,
                  a=3 * coord + 5, d=coord, s_prod=e + coord, s_acc=e + coord + 2,
                  s=e + coord + 2, b=e + coord + 2, cmp=64, id=6)


@pytest.mark.parametrize("macs,tables", [(1, 1), pytest.param(1, 2, marks=pytest.mark.slow),
                                         pytest.param(3, 1, marks=pytest.mark.slow),
                                         pytest.param(4, 1, marks=pytest.mark.slow)])
def test_slot_tables_hold_the_edge_terms_of_the_eye_and_the_light(macs, tables):
    rng = np.random.default_rng(macs * 10 + tables)
    coord, n_slots = 8, 2
    w = _widths(coord)
    slots = rng.integers(-100, 100, (n_slots, 4, 3))
    eye, light = rng.integers(-100, 100, 3), rng.integers(-100, 100, 3)
    dut = SlotTables(w, n_slots, tables=tables, vert_width=coord + 1, macs=macs)
    got = {}

    async def bench(ctx):
        for s in range(n_slots):
            words = list(slots[s].reshape(-1)) + [0] * (SLOT_WORDS - 12)
            words[SLOT_ID1], words[SLOT_ID2], words[SLOT_FOLD] = 2 * s, 2 * s + 1, 0
            for k, v in enumerate(words):
                ctx.set(dut.en, 1)
                ctx.set(dut.slot, s)
                ctx.set(dut.word, k)
                ctx.set(dut.data, int(v))
                await ctx.tick()
        ctx.set(dut.en, 0)
        await ctx.tick()
        ctx.set(dut.eye, [int(v) for v in eye])
        ctx.set(dut.light, [int(v) for v in light])
        ctx.set(dut.setup, 1)
        await ctx.tick()
        ctx.set(dut.setup, 0)
        await ctx.tick()
        n = 0
        while ctx.get(dut.busy):
            await ctx.tick()
            n += 1
        assert n <= dut.setup_cycles + 4
        for t in range(tables):
            for s in range(n_slots):
                for step in range(15 if macs == 1 else (5 if macs == 3 else 4)):
                    ctx.set(dut.rd_slot, t * n_slots + s)
                    ctx.set(dut.rd_step, step)
                    for _ in range(TABLE_LATENCY):
                        await ctx.tick()
                    got[t, s, step] = (ctx.get(dut.e), ctx.get(dut.e4) if macs == 4 else None)
    _run(dut, bench)
    for t, p in enumerate((eye, light)[:tables]):
        e, _ = frame_setup(slots, p)                      # (S, 5, 3)
        for s in range(n_slots):
            if macs == 1:
                flat = [got[t, s, 3 * k + c][0] for k in range(5) for c in range(3)]
                assert flat == list(e[s].reshape(-1))
            else:
                for k in range(4 if macs == 4 else 5):
                    assert list(got[t, s, k][0]) == list(e[s, k])
                if macs == 4:
                    assert [got[t, s, c][1] for c in range(3)] == list(e[s, 4])
    assert SlotSetup.cycles_for(n_slots) > 0
