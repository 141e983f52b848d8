"""The ULX3S's SDRAM on the board: the part's clock from the PLL, shifted in phase, and
the controller's pins through the I/O cells' registers.

The phase and the read path's clocks are planned on paper (:func:`plan_sdram_io`) from
the part's input and output timing (:class:`~crema_hw.sdram_timing.SDRAMTiming`) and
the FPGA's (:class:`BoardIO`); no board was measured. In the plan the controller's
clock edges are at ``k T``; every command, address and write-data bit leaves an output
register of the I/O cell at an edge and reaches the part's pin ``out`` ns later; the
part's clock edges are at ``k T + phase + clock`` ns; read data reaches the input
register ``into`` ns after it leaves the part's pin.
"""

from dataclasses import dataclass

from amaranth import Elaboratable, Module
from amaranth.lib import io

__all__ = ["BoardIO", "ULX3S_IO", "SDRAMIOPlan", "plan_sdram_io", "SDRAMPins"]


@dataclass(frozen=True)
class BoardIO:
    """Delays of the FPGA's I/O and the board's traces (ns, ``(shortest, longest)``).

    Members
    -------
    out : (float, float)
        From a controller clock edge to an output register's bit at the part's pin.
    clock : (float, float)
        From the PLL output's edge to the part's clock pin.
    into : (float, float)
        From the part's data pin to the FPGA's input register.
    setup, hold : float
        The input register's setup and hold time.
    """
    out: tuple
    clock: tuple
    into: tuple
    setup: float
    hold: float


#: The ULX3S's figures as this plan assumes them: LVCMOS33 outputs at speed grade 6 with
#: the registers in the I/O cells, the PLL's clock through an output buffer, input
#: registers without input delay, and centimetres of trace. Assumed from the order of the
#: ECP5 family's I/O figures, not measured on a board: check them on yours. (With the
#: wider spreads of out (1.5, 5.5), clock (1.5, 4.0), into (0.5, 2.0) and a 2.7 ns hold,
#: no phase meets every rule at 75 MHz: the read window then needs a capture clock of
#: its own.)
ULX3S_IO = BoardIO(out=(2.0, 4.5), clock=(2.0, 3.5), into=(0.5, 1.5), setup=0.0, hold=2.0)


@dataclass(frozen=True)
class SDRAMIOPlan:
    """The board's SDRAM clocking: the part's clock ``phase_steps`` VCO periods behind the
    controller's, and read data captured ``read_delay`` clocks later than the controller
    takes it against the model (:class:`~crema_hw.gateware.sdram.SDRAMController`'s
    ``read_delay``); the margins (ns) are the slack of the worst case of each rule.

    Members
    -------
    clock_mhz, vco_mhz : float
    phase_steps : int
    read_delay : int
    command_setup, command_hold, read_setup, read_hold : float
    """
    clock_mhz: float
    vco_mhz: float
    phase_steps: int
    read_delay: int
    command_setup: float
    command_hold: float
    read_setup: float
    read_hold: float

    @property
    def phase_ns(self):
        """The part's clock behind the controller's, in ns."""
        return self.phase_steps * 1e3 / self.vco_mhz

    @property
    def phase_degrees(self):
        return self.phase_ns * self.clock_mhz * 360 / 1e3

    @property
    def margin(self):
        """The smallest of the four margins (ns)."""
        return min(self.command_setup, self.command_hold, self.read_setup, self.read_hold)


def _margins(timing, board, period, phase, cl, n):
    """Command setup and hold at the part, and read setup and hold at the FPGA's input
    register sampling at edge ``n`` (the READ command sampled by the part at its edge 1,
    as the command leaving the I/O cell at edge 1)."""
    edge = (period + phase + board.clock[0], period + phase + board.clock[1])
    cmd_setup = edge[0] - (period + board.out[1]) - timing.t_is
    cmd_hold = (2 * period + board.out[0]) - edge[1] - timing.t_ih
    # data of the READ sampled at part edge 1 leaves after edge 1 + CL - 1 (t_ac) and stays
    # until t_oh after edge 1 + CL
    first = edge[1] + (cl - 1) * period + timing.t_ac + board.into[1]
    last = edge[0] + cl * period + timing.t_oh + board.into[0]
    return cmd_setup, cmd_hold, n * period - board.setup - first, last - (n * period + board.hold)


def plan_sdram_io(timing, clock_mhz, vco_mhz, *, board=ULX3S_IO):
    """The phase (in VCO periods, less than one clock) and read delay with the largest
    worst-case margin; ValueError when no phase meets every rule."""
    period = 1e3 / clock_mhz
    steps = round(vco_mhz / clock_mhz)
    cl = timing.cas_latency(clock_mhz)
    best = None
    for k in range(steps):
        phase = k * 1e3 / vco_mhz
        for n in range(cl + 1, cl + 4):
            m = _margins(timing, board, period, phase, cl, n)
            # the controller takes the input register's bit one clock after edge n; against
            # the model it takes the part's data at edge 1 + CL
            plan = SDRAMIOPlan(clock_mhz, vco_mhz, k, n - cl, *m)
            if best is None or plan.margin > best.margin:
                best = plan
    if best.margin < 0:
        raise ValueError(f"no phase of the SDRAM clock meets {timing.name}'s timing at "
                         f"{clock_mhz:g} MHz on this board (best margin "
                         f"{best.margin:.2f} ns); run it slower")
    return best


class SDRAMPins(Elaboratable):
    """The controller's pins to the ``sdram`` resource (requested with ``dir="-"``):
    every output and the data bus through the I/O cells' registers in domain ``sdram``,
    and the part's clock from ``clock`` (the PLL's shifted output). The resource's active
    low pins are inverted by their ports; the controller's are active low as the part's."""

    def __init__(self, ctrl, port, clock):
        self.ctrl, self.port, self.clock = ctrl, port, clock

    def elaborate(self, platform):
        m = Module()
        c, p = self.ctrl, self.port
        m.submodules.clk = clk = io.Buffer("o", p.clk)
        m.d.comb += clk.o.eq(self.clock)
        outs = (("clk_en", c.cke), ("cs", ~c.cs_n), ("we", ~c.we_n), ("ras", ~c.ras_n),
                ("cas", ~c.cas_n), ("ba", c.ba), ("a", c.a), ("dqm", c.dqm))
        for name, value in outs:
            m.submodules[name] = b = io.FFBuffer("o", getattr(p, name), o_domain="sdram")
            m.d.comb += b.o.eq(value)
        m.submodules.dq = dq = io.FFBuffer("io", p.dq, i_domain="sdram", o_domain="sdram")
        m.d.comb += [dq.o.eq(c.dq_o), dq.oe.eq(c.dq_oe), c.dq_i.eq(dq.i)]
        return m
