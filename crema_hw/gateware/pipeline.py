"""Registers that carry a value beside a pipeline, and a register slice for a stream."""

from amaranth import Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["delay_line", "StreamRegister"]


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


class StreamRegister(wiring.Component):
    """A register slice of a stream: ``o`` carries what ``i`` took, in order, one clock
    later, and neither ``o.valid`` nor ``i.ready`` depends on the other side in the same
    clock (both are flip-flops), so no combinational path crosses the slice. A second
    register holds the one payload taken while ``o`` was stalled, so the slice passes one
    payload every clock while ``o.ready`` stays high.

    Golden twin: the identity on the sequence of payloads.

    Parameters
    ----------
    shape : shape-castable
        The payload's shape.

    Members
    -------
    i : In(stream.Signature(shape))
    o : Out(stream.Signature(shape))
    """

    #: Clocks from a payload taken on ``i`` to it on ``o`` (with ``o`` ready).
    latency = 1

    def __init__(self, shape):
        super().__init__({"i": In(stream.Signature(shape)), "o": Out(stream.Signature(shape))})

    def elaborate(self, platform):
        m = Module()
        i, o = self.i, self.o
        held = Signal.like(i.payload)
        held_v = Signal()
        m.d.comb += i.ready.eq(~held_v)
        with m.If(o.ready | ~o.valid):
            with m.If(held_v):
                m.d.sync += [o.payload.eq(held), o.valid.eq(1), held_v.eq(0)]
            with m.Else():
                m.d.sync += [o.payload.eq(i.payload), o.valid.eq(i.valid)]
        with m.Elif(i.valid & ~held_v):
            m.d.sync += [held.eq(i.payload), held_v.eq(1)]
        return m
