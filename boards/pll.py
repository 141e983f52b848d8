"""ECP5 EHXPLLL: divider search and an Amaranth wrapper.

The relations (as Project Trellis' ``ecppll`` uses them, feedback from CLKOP):
``f_pfd = f_in / CLKI_DIV``, ``f_CLKOP = f_pfd * CLKFB_DIV``, ``f_vco = f_CLKOP * CLKOP_DIV``
with 400 <= f_vco <= 800 MHz and f_pfd >= 3.125 MHz, and every secondary output
``f_vco / CLKOSn_DIV``. The search prefers exact frequencies.
"""

from dataclasses import dataclass

from amaranth import Elaboratable, Instance, Module, Signal, ClockSignal

from crema_hw.flow import AUX_CLOCK_MARK

__all__ = ["PLLPlan", "plan_pll", "ECP5PLL"]

VCO_MIN, VCO_MAX, PFD_MIN = 400.0, 800.0, 3.125


@dataclass(frozen=True)
class PLLPlan:
    """Divider settings: primary output first, then up to three secondaries."""
    f_in: float
    clki_div: int
    clkfb_div: int
    clkop_div: int
    secondary_divs: tuple

    @property
    def f_vco(self):
        return self.f_in / self.clki_div * self.clkfb_div * self.clkop_div

    @property
    def outputs(self):
        """Achieved output frequencies (MHz), primary first."""
        return (self.f_vco / self.clkop_div,) + tuple(self.f_vco / d for d in self.secondary_divs)


def plan_pll(f_in, outputs, *, tolerance=0.0):
    """Find dividers giving ``outputs`` (MHz, primary first) from ``f_in``.

    The primary output is exact; secondaries within ``tolerance`` (relative), and a slower
    rather than a faster clock when not exact. Raises ValueError if none is found.
    """
    if not 1 <= len(outputs) <= 4:
        raise ValueError("an EHXPLLL has one primary and up to three secondary outputs")
    best = None
    for clki in range(1, 129):
        pfd = f_in / clki
        if pfd < PFD_MIN:
            break
        for fb in range(1, 81):
            fop = pfd * fb
            if abs(fop - outputs[0]) > 1e-9 * outputs[0]:
                continue
            for opdiv in range(1, 129):
                vco = fop * opdiv
                if vco < VCO_MIN or vco > VCO_MAX:
                    continue
                divs, err = [], 0.0
                for f in outputs[1:]:
                    import math
                    d = max(1, min(128, math.ceil(vco / f - 1e-9)))   # never faster than asked
                    got = vco / d
                    e = abs(got - f) / f
                    if e > tolerance + 1e-12:
                        break
                    divs.append(d)
                    err = max(err, e)
                else:
                    key = (err, -vco)
                    if best is None or key < best[0]:
                        best = (key, PLLPlan(f_in, clki, fb, opdiv, tuple(divs)))
    if best is None:
        raise ValueError(f"no EHXPLLL setting gives {outputs} MHz from {f_in} MHz "
                         f"within {tolerance:.1%}")
    return best[1]


class ECP5PLL(Elaboratable):
    """An EHXPLLL instance driving up to four clock domains.

    ``domains`` lists clock domain names, primary first; ``plan`` their dividers. The
    parent defines the domains (:meth:`clock_domains` makes them) and this module drives
    their clocks. ``locked`` is exposed for LEDs.

    Two ways to hold a domain until the PLL locks:

    * a **gated** domain (``gated``, the ray tracer's large ``sync`` domain by default) has
      no reset at all. Its clock passes through a DCCA (a global clock buffer) whose clock
      enable rises only after lock, so its flip-flops see no edge before then and start from
      the values the bitstream configured. The enable comes from a two-stage synchroniser of
      ``locked`` and one falling-edge stage, clocked by a second, always-running DCCA on the
      same PLL output: it changes while the clock is low, so the first edge through the
      gate is a whole one. That clock's net carries ``crema_hw.flow.AUX_CLOCK_MARK`` in its
      name, so the timing reports leave it out. This keeps a high-fan-out reset net off the fabric without
      routing a fabric signal into a DCCA's clock input (router2 sometimes cannot).
    * every other domain's reset is held by a :class:`~amaranth.lib.cdc.ResetSynchronizer`
      until lock (small domains: the video's).

    Members
    -------
    locked : Signal
        The PLL's lock output.
    """

    _OUTS = ("CLKOP", "CLKOS", "CLKOS2", "CLKOS3")

    def __init__(self, clk_in, plan, domains, *, gated=("sync",)):
        if len(domains) != 1 + len(plan.secondary_divs):
            raise ValueError("one domain per PLL output")
        unknown = set(gated) - set(domains)
        if unknown:
            raise ValueError(f"gated domain(s) {sorted(unknown)} are not PLL outputs")
        self.clk_in = clk_in
        self.plan = plan
        self.domain_names = tuple(domains)
        self.gated = tuple(gated)
        self.locked = Signal()

    def clock_domains(self):
        """The clock domains this PLL drives, for the parent to add to its module (gated
        domains are reset-less)."""
        from amaranth import ClockDomain
        return [ClockDomain(name, reset_less=name in self.gated) for name in self.domain_names]

    def elaborate(self, platform):
        from amaranth import ClockDomain
        from amaranth.lib.cdc import FFSynchronizer, ResetSynchronizer
        m = Module()
        p = self.plan
        freqs = p.outputs
        outs = [Signal(name=f"pll_{n}") for n in self.domain_names]
        params = dict(
            p_PLLRST_ENA="DISABLED", p_INTFB_WAKE="DISABLED", p_STDBY_ENABLE="DISABLED",
            p_DPHASE_SOURCE="DISABLED", p_OUTDIVIDER_MUXA="DIVA", p_OUTDIVIDER_MUXB="DIVB",
            p_OUTDIVIDER_MUXC="DIVC", p_OUTDIVIDER_MUXD="DIVD",
            p_CLKI_DIV=p.clki_div, p_CLKFB_DIV=p.clkfb_div, p_FEEDBK_PATH="CLKOP",
            p_CLKOP_ENABLE="ENABLED", p_CLKOP_DIV=p.clkop_div,
            p_CLKOP_CPHASE=p.clkop_div // 2, p_CLKOP_FPHASE=0,
            i_RST=0, i_STDBY=0, i_CLKI=self.clk_in, i_CLKFB=outs[0],
            i_PHASESEL0=0, i_PHASESEL1=0, i_PHASEDIR=1, i_PHASESTEP=1, i_PHASELOADREG=1,
            i_PLLWAKESYNC=0, i_ENCLKOP=0, o_LOCK=self.locked, o_CLKOP=outs[0],
            a_FREQUENCY_PIN_CLKI=f"{p.f_in:g}", a_FREQUENCY_PIN_CLKOP=f"{freqs[0]:g}",
            a_ICP_CURRENT="12", a_LPF_RESISTOR="8", a_MFG_ENABLE_FILTEROPAMP="1",
            a_MFG_GMCREF_SEL="2",
        )
        for i, div in enumerate(p.secondary_divs):
            name = self._OUTS[i + 1]
            params[f"p_{name}_ENABLE"] = "ENABLED"
            params[f"p_{name}_DIV"] = div
            params[f"p_{name}_CPHASE"] = p.clkop_div // 2
            params[f"p_{name}_FPHASE"] = 0
            params[f"o_{name}"] = outs[i + 1]
            params[f"a_FREQUENCY_PIN_{name}"] = f"{freqs[i + 1]:.4f}".rstrip("0").rstrip(".")
        m.submodules.pll = Instance("EHXPLLL", **params)
        for name, clk, f in zip(self.domain_names, outs, freqs):
            if name not in self.gated:
                m.d.comb += ClockSignal(name).eq(clk)
                if platform is not None:
                    platform.add_clock_constraint(clk, f * 1e6)
                m.submodules[f"rst_{name}"] = ResetSynchronizer(~self.locked, domain=name)
                continue
            free, gated, enable = (Signal(name=f"{name}{AUX_CLOCK_MARK}"),
                                   Signal(name=f"{name}_gated"), Signal(name=f"{name}_enable"))
            m.submodules[f"{name}_free_dcc"] = Instance("DCCA", i_CLKI=clk, i_CE=1,
                                                        o_CLKO=free)
            m.submodules[f"{name}_gate_dcc"] = Instance("DCCA", i_CLKI=clk, i_CE=enable,
                                                        o_CLKO=gated)
            rise, fall = f"{name}{AUX_CLOCK_MARK}", f"{name}{AUX_CLOCK_MARK}_fall"
            m.domains += [ClockDomain(rise, local=True, reset_less=True),
                          ClockDomain(fall, local=True, reset_less=True, clk_edge="neg")]
            m.d.comb += [ClockSignal(rise).eq(free), ClockSignal(fall).eq(free),
                         ClockSignal(name).eq(gated)]
            locked = Signal(name=f"{name}_locked")
            m.submodules[f"{name}_lock_sync"] = FFSynchronizer(self.locked, locked,
                                                               o_domain=rise)
            m.d[fall] += enable.eq(locked)
            if platform is not None:
                platform.add_clock_constraint(free, f * 1e6)
                platform.add_clock_constraint(gated, f * 1e6)
        return m
