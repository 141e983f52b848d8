"""Registers that carry a value beside a pipeline."""

from amaranth import Signal

__all__ = ["delay_line"]


def delay_line(m, value, n, *, name, en=None):
    """``n`` registers in a row behind ``value`` in the ``sync`` domain: element ``i`` of
    the returned list holds ``value`` as it was ``i + 1`` clocks ago (``i + 1`` clocks with
    ``en`` high, when ``en`` is given), so ``[-1]`` is ``value`` delayed ``n`` clocks. The
    flags, tags and operands that must arrive together with a pipelined result travel in
    these. ``n = 0`` gives an empty list."""
    if n < 0:
        raise ValueError(f"a delay line has at least 0 stages, not {n}")
    stages = [Signal.like(value, name=f"{name}{i}") for i in range(n)]
    feed = [value] + stages[:-1]
    moves = [s.eq(d) for s, d in zip(stages, feed)]
    if en is None:
        m.d.sync += moves
    else:
        with m.If(en):
            m.d.sync += moves
    return stages
