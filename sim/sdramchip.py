"""An SDRAM part in gateware, for the simulators that run whole frames (CXXRTL): it stores
words and answers the commands of :class:`~crema_hw.gateware.sdram.SDRAMController` at
its CAS latency. It checks no timing rule; the behavioural :class:`sim.sdram.SDRAMModel`
does, in the Amaranth simulator."""

from amaranth import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from crema_hw.gateware.raygen import tag_width

__all__ = ["SDRAMChip"]


class SDRAMChip(wiring.Component):
    """The first ``depth`` words of a part of the controller's geometry (``ctrl``: its
    column, bank and row bits, burst length and CAS latency), in the controller's clock.

    ACTIVE opens the bank's row; READ and WRITE take the burst's first column from ``a``
    (auto precharge ignored: the row is reopened by the next ACTIVE). A READ's word ``k``
    is on ``dq_i`` in the clock before the controller's edge ``CL + k + delay`` after the
    command (``delay``: the board's input path, the controller's ``read_delay``); a WRITE
    takes a word a clock from ``dq_o``, the
    bytes whose ``dqm`` bit is clear. A word address is the controller's: column, bank,
    then row.

    Members
    -------
    cs_n, ras_n, cas_n, we_n, ba, a, dqm, dq_o : In
        The controller's pins.
    dq_i : Out(16)
    """

    def __init__(self, ctrl, depth, *, delay=0):
        t = ctrl.timing
        if not (isinstance(delay, int) and delay >= 0):
            raise ValueError(f"delay must be 0 or more clocks, not {delay!r}")
        self.delay = delay
        if depth < 1 or depth > t.words:
            raise ValueError(f"an SDRAM chip of 1 to {t.words} words, not {depth}")
        self.ctrl, self.depth = ctrl, depth
        self.col_bits, self.bank_bits = t.col_bits, t.bank_bits
        self.burst_length, self.cas_latency = ctrl.burst_length, ctrl.cas_latency
        super().__init__({
            "cs_n": In(1), "ras_n": In(1), "cas_n": In(1), "we_n": In(1),
            "ba": In(t.bank_bits), "a": In(len(ctrl.a)), "dqm": In(t.data_bits // 8),
            "dq_o": In(t.data_bits), "dq_i": Out(t.data_bits)})

    def elaborate(self, platform):
        m = Module()
        cb, bb, bl = self.col_bits, self.bank_bits, self.burst_length
        aw = tag_width(self.depth)
        m.submodules.mem = mem = Memory(shape=len(self.dq_i), depth=self.depth, init=[])
        wr = mem.write_port(granularity=8)
        rd = mem.read_port(transparent_for=(wr,))
        rows = [Signal(len(self.a), name=f"row{b}") for b in range(1 << bb)]
        active = ~self.cs_n & ~self.ras_n & self.cas_n & self.we_n
        read = ~self.cs_n & self.ras_n & ~self.cas_n & self.we_n
        write = ~self.cs_n & self.ras_n & ~self.cas_n & ~self.we_n
        with m.If(active):
            for b, row in enumerate(rows):
                with m.If(self.ba == b):
                    m.d.sync += row.eq(self.a)
        open_row = Signal(len(self.a))
        for b, row in enumerate(rows):
            with m.If(self.ba == b):
                m.d.comb += open_row.eq(row)
        start = Signal(aw + cb + bb + len(self.a))
        m.d.comb += start.eq(self.a[:cb] | (self.ba << cb) | (open_row << (cb + bb)))
        # the burst under way: its next word's address and words left, read or write
        addr, left, writing = Signal(aw), Signal(range(bl + 1)), Signal()
        here = Signal(aw)
        beat = Signal()
        with m.If(read | write):
            m.d.comb += [here.eq(start), beat.eq(1)]
            m.d.sync += [addr.eq(start + 1), left.eq(bl - 1), writing.eq(write)]
        with m.Elif(left != 0):
            m.d.comb += [here.eq(addr), beat.eq(1)]
            m.d.sync += [addr.eq(addr + 1), left.eq(left - 1)]
        is_write = Signal()
        m.d.comb += is_write.eq(write | (~read & writing))
        m.d.comb += [rd.addr.eq(here), wr.addr.eq(here), wr.data.eq(self.dq_o)]
        with m.If(beat & is_write):
            m.d.comb += wr.en.eq(~self.dqm)
        # read data: the memory's word one clock after the beat, then CL - 1 clocks more
        # and the board's path
        data = rd.data
        for k in range(self.cas_latency - 1 + self.delay):
            stage = Signal.like(self.dq_i, name=f"cl{k}")
            m.d.sync += stage.eq(data)
            data = stage
        m.d.comb += self.dq_i.eq(data)
        return m
