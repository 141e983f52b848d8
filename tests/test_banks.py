"""Banked memories (crema_hw.gateware.banks) against their golden twin, a list of words:
a write lands ``write_latency`` clocks after the port, a read returns ``words[addr]``
``read_latency`` clocks after its address, on every port, whatever the depth and bank."""

import pytest
from amaranth import Value, signed
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.banks import (EBR_MODES, READ_LATENCY, WRITE_LATENCY, BankedMemory,
                                     bank_fan_in, bank_words_for, ebr_blocks)
from crema_hw.gateware.setup import meta_layout
from crema_hw.widths import capacity_widths
from simutil import run


def simulate(mem, ops):
    """Drive ``ops`` (per clock: ``(write or None, [read address per port])``, a write
    being ``(addr, value)``) and return, per clock, the words the ports show
    ``read_latency`` clocks after that clock's addresses; the twin is updated as the
    memory is (a write is visible to reads issued ``write_latency`` clocks later)."""
    got = []

    async def tb(ctx):
        n = len(ops)
        for t in range(n + mem.read_latency):
            wr, reads = ops[t] if t < n else (None, [0] * mem.n_ports)
            ctx.set(mem.write.en, wr is not None)
            if wr is not None:
                ctx.set(mem.write.addr, wr[0])
                ctx.set(Value.cast(mem.write.data), wr[1])
            for p, a in enumerate(reads):
                ctx.set(mem.read[p].addr, a)
            await ctx.tick()
            if t + 1 >= mem.read_latency:
                got.append([ctx.get(Value.cast(mem.read[p].data)) for p in range(mem.n_ports)])
    run(mem, tb)
    return got[:len(ops)]


def twin(depth, ops):
    """The golden twin: a list of words; a read issued at clock ``t`` sees the writes
    issued up to clock ``t - write_latency`` (the bank writes ``write_latency`` clocks
    after the port; the read's address is registered once before the block RAM, which
    gives the old word when read in the clock of a write)."""
    words = [0] * depth
    out = []
    for t, (_, reads) in enumerate(ops):
        if t - WRITE_LATENCY >= 0:
            wr = ops[t - WRITE_LATENCY][0]
            if wr is not None:
                words[wr[0]] = wr[1]
        out.append([words[a] for a in reads])
    return out


@settings(max_examples=25, deadline=None)
@given(st.data(), st.integers(1, 200), st.sampled_from([1, 2, 8, 16, 64]), st.integers(1, 2),
       st.booleans())
def test_reads_see_the_writes_after_the_latencies(data, depth, bank_words, ports, is_signed):
    width = 7
    lo, hi = (-(1 << width - 1), (1 << width - 1) - 1) if is_signed else (0, (1 << width) - 1)
    mem = BankedMemory(signed(width) if is_signed else width, depth, ports=ports,
                       bank_words=bank_words)
    addr = st.integers(0, depth - 1)
    op = st.tuples(st.one_of(st.none(), st.tuples(addr, st.integers(lo, hi))),
                   st.lists(addr, min_size=ports, max_size=ports))
    ops = data.draw(st.lists(op, min_size=1, max_size=40))
    assert simulate(mem, ops) == twin(depth, ops)


@pytest.mark.parametrize("depth, bank_words", [(1, 1024), (16, 16), (17, 16), (64, 4),
                                               (65, 4), (100, 8)])
def test_bank_edges(depth, bank_words):
    """Directed: one word, exactly one bank, one word past it, a bank count that is a
    power of the fan-in and one past it, a short last bank; every bank's first and last
    words written, then read back in both orders (the same clock as a write elsewhere)."""
    mem = BankedMemory(16, depth, bank_words=bank_words)
    edges = sorted({a for b in range(mem.n_banks)
                    for a in (b * bank_words, min(depth, (b + 1) * bank_words) - 1)})
    ops = [((a, 0xA5A5 ^ (a * 77 & 0xFFFF)), [0]) for a in edges]
    ops += [(None, [0])] * WRITE_LATENCY
    ops += [(None, [a]) for a in edges + edges[::-1]]
    ops += [((edges[0], 1), [edges[-1]]), (None, [edges[0]])]
    assert simulate(mem, ops) == twin(depth, ops)


def test_a_layout_word():
    """A ``lib.data`` layout as the word (the streaming engine's slot metadata)."""
    layout = meta_layout(capacity_widths(8, 8, 8))
    mem = BankedMemory(layout, 5, bank_words=2)
    value = (1 << layout.size) - 3
    ops = [((3, value), [0]), (None, [0]), (None, [3])]
    assert simulate(mem, ops)[-1] == [value]


def test_derived_facts():
    mem = BankedMemory(25, 36864)
    assert mem.read_latency == READ_LATENCY and mem.write_latency == WRITE_LATENCY
    # 25 bits are cheapest in the 2048 x 9 mode: 18 banks of 3 blocks
    assert mem.bank_words == 2048 and mem.n_banks == 18
    assert ebr_blocks(36864, 25) == 3 * 18
    assert mem.fan_in == bank_fan_in(18) == 8
    assert bank_fan_in(1) == 1 and bank_fan_in(2) == 2 and bank_fan_in(16) == 4
    # banking costs no block RAM: banks of bank_words_for hold the memory in ebr_blocks
    for depth in (1, 100, 1024, 1025, 5000, 64000):
        for width in (1, 9, 18, 25, 36, 80):
            bw = bank_words_for(depth, width)
            mode = dict(EBR_MODES)[bw]
            assert -(-depth // bw) * -(-width // mode) == ebr_blocks(depth, width)


@pytest.mark.parametrize("kwargs, match", [
    (dict(shape=8, depth=0), "at least one word"),
    (dict(shape=8, depth=4, ports=0), "at least one read port"),
    (dict(shape=8, depth=4, bank_words=3), "power of two"),
])
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BankedMemory(**kwargs)
