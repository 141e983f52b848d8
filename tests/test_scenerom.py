"""The scene ROM's banks and registered multiplexer (crema_hw.gateware.scenerom) against
its golden twin, the image itself: every port's word ``latency`` clocks after its
address is ``words[addr]``."""

import pytest
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.scenerom import MUX_LEVELS, READ_LATENCY, SceneROM
from crema_hw.rom import whiten
from simutil import run


def read_all(rom, streams):
    """Drive one address a clock on every port (``streams``: a list per port, equal
    lengths) and return the words each port gives ``rom.latency`` clocks later."""
    n = len(streams[0])
    got = [[] for _ in streams]

    async def tb(ctx):
        for t in range(n + rom.latency):
            for p, addrs in enumerate(streams):
                ctx.set(rom.read[p].addr, addrs[t] if t < n else 0)
            await ctx.tick()
            if t + 1 >= rom.latency:
                for p in range(len(streams)):
                    got[p].append(ctx.get(rom.read[p].data))
    run(rom, tb)
    return [g[:n] for g in got]


@settings(max_examples=25, deadline=None)
@given(st.data(), st.integers(1, 300), st.sampled_from([1, 2, 8, 16, 64]), st.integers(1, 2))
def test_every_port_reads_the_image_after_the_latency(data, depth, bank_words, ports):
    words = data.draw(st.lists(st.integers(0, (1 << 32) - 1), min_size=depth,
                               max_size=depth))
    rom = SceneROM(words, ports=ports, bank_words=bank_words)
    streams = [data.draw(st.lists(st.integers(0, depth - 1), min_size=1, max_size=30))
               for _ in range(ports)]
    n = min(len(s) for s in streams)
    streams = [s[:n] for s in streams]
    got = read_all(rom, streams)
    for p, addrs in enumerate(streams):
        assert got[p] == [words[a] for a in addrs]


@pytest.mark.parametrize("depth, bank_words", [(1, 1024), (1024, 1024), (1025, 1024),
                                               (17, 4), (64, 4), (65, 4), (3 * 512, 1024)])
def test_bank_edges_and_the_last_word(depth, bank_words):
    """Directed: a one-word ROM, an image of exactly one bank, one word past it, a short
    last bank, a bank count that is a power of the fan-in and one past it; each bank's
    first and last words, and the image's last."""
    words = [(0x9E3779B9 * (i + 1)) & 0xFFFFFFFF for i in range(depth)]
    rom = SceneROM(words, bank_words=bank_words)
    edges = sorted({a for b in range(rom.n_banks)
                    for a in (b * bank_words, min(depth, (b + 1) * bank_words) - 1)})
    addrs = edges + edges[::-1] + [depth - 1, 0, depth - 1]
    got = read_all(rom, [addrs, addrs[::-1]])
    assert got == [[words[a] for a in addrs], [words[a] for a in addrs[::-1]]]


def test_the_banks_hold_the_whitened_image_and_the_derived_facts():
    words = list(range(5000))
    rom = SceneROM(words)
    white = whiten(words)
    assert [len(b.init) for b in rom.banks] == [1024] * 4 + [904]
    assert list(rom.banks[3].init) == white[3072:4096]
    assert rom.n_banks == 5 and rom.fan_in == 4
    assert rom.latency == READ_LATENCY == 3 + MUX_LEVELS
    # the largest ROMs: about ten banks a level
    assert SceneROM([0] * 100_000).fan_in == 16
    assert SceneROM([0] * 1024).fan_in == 1


@pytest.mark.parametrize("kwargs, message", [
    ({"words": []}, "at least one word"),
    ({"words": [0], "ports": 0}, "at least one read port"),
    ({"words": [0], "bank_words": 1000}, "power of two"),
])
def test_bad_parameters_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SceneROM(**kwargs)
