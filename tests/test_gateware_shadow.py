"""The shadow pass's own gateware: ShadowCompare (eq. 3 against the hit point, strict)
against the model's compare, with the directed cases of a shadow test: exact ties (the
receiving triangle at t' = 1/b), one unit either side, the widest operands, no hit."""

import numpy as np
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.selector import ShadowCompare
from crema_hw.model.shadow import _less_product
from simutil import run

A_W, B_W, C_W = 31, 26, 60


def _model(a, b, c, valid):
    hi = np.array([c >> 31]); lo = np.array([c & ((1 << 31) - 1)])
    return bool(valid) and bool(_less_product(np.array([a]), np.array([b]), (hi, lo))[0])


def _run(cases):
    dut = ShadowCompare(A_W, B_W, C_W, cycles=15)
    got = []

    async def tb(ctx):
        for a, b, c, v in cases:
            ctx.set(dut.a, a)
            ctx.set(dut.b, b)
            ctx.set(dut.c, c)
            ctx.set(dut.valid, v)
            ctx.set(dut.tick, 1)
            await ctx.tick()
            ctx.set(dut.tick, 0)
            for _ in range(dut.latency - 1):
                assert not ctx.get(dut.decided)
                await ctx.tick()
            assert ctx.get(dut.decided)
            got.append(bool(ctx.get(dut.closer)))
            for _ in range(15 - dut.latency):
                await ctx.tick()
    run(dut, tb)
    return got


def test_directed_ties_and_extremes():
    amax, bmax, cmax = (1 << A_W) - 1, (1 << B_W) - 1, (1 << C_W) - 1
    cases = []
    for a, b in [(1, 1), (amax, bmax), (amax, 1), (1, bmax), (12345, 6789), (0, 5)]:
        p = a * b
        for c in (p - 1, p, p + 1):
            if 0 <= c <= cmax:
                cases.append((a, b, c, 1))
    cases += [(1, 1, cmax, 0), (amax, bmax, cmax, 1), (0, 0, 0, 1)]
    got = _run(cases)
    want = [_model(*c) for c in cases]
    assert got == want
    # the tie (the receiving triangle itself) never shadows; one unit beyond does
    assert not got[1] and got[2]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, (1 << A_W) - 1), st.integers(1, (1 << B_W) - 1),
                          st.integers(-3, 3), st.booleans()), min_size=1, max_size=6))
def test_random_against_the_model(cases):
    full = []
    for a, b, delta, v in cases:
        c = min(max(a * b + delta * (1 + (a * b) // 7), 0), (1 << C_W) - 1)
        full.append((a, b, c, int(v)))
    assert _run(full) == [_model(*c) for c in full]
