"""ECP5 EHXPLLL: divider search and an Amaranth wrapper.

The relations (as Project Trellis' ``ecppll`` uses them, feedback from CLKOP):
``f_pfd = f_in / CLKI_DIV``, ``f_CLKOP = f_pfd * CLKFB_DIV``, ``f_vco = f_CLKOP * CLKOP_DIV``
with 400 <= f_vco <= 800 MHz and f_pfd >= 3.125 MHz, and every secondary output
``f_vco / CLKOSn_DIV``. The search prefers exact frequencies.
"""

from dataclasses import dataclass

from amaranth import Elaboratable, Instance, Module, Signal, ClockSignal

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
    their clocks; each domain's reset is held until the PLL reports lock; the resets of
    ``global_resets`` (the ray tracer's large ``sync`` domain) reach their flip-flops through
    a DCCA (a global network). ``locked`` is exposed for LEDs. ``phases`` shifts outputs
    by whole VCO periods (name: periods, behind the primary); the outputs named in
    ``pins`` drive no domain, only a pin: :attr:`pin_clocks` holds their signals.
    """

    _OUTS = ("CLKOP", "CLKOS", "CLKOS2", "CLKOS3")

    def __init__(self, clk_in, plan, domains, *, global_resets=("sync",), phases=None,
                 pins=()):
        if len(domains) != 1 + len(plan.secondary_divs):
            raise ValueError("one domain per PLL output")
        phases = dict(phases or {})
        if domains[0] in phases or any(n not in domains or not 0 <= k < 128
                                       for n, k in phases.items()):
            raise ValueError(f"phases shift secondary outputs by 0 to 127 VCO periods, not "
                             f"{phases!r}")
        self.phases = phases
        self.pin_names = tuple(pins)
        self.pin_clocks = {name: Signal(name=f"pll_{name}") for name in self.pin_names}
        self.clk_in = clk_in
        self.plan = plan
        self.domain_names = tuple(domains)
        self.global_resets = tuple(global_resets)
        self.locked = Signal()

    def clock_domains(self):
        """The clock domains this PLL drives, for the parent to add to its module."""
        from amaranth import ClockDomain
        return [ClockDomain(name) for name in self.domain_names if name not in self.pin_names]

    def elaborate(self, platform):
        from amaranth import ClockDomain, ResetSignal
        from amaranth.lib.cdc import ResetSynchronizer
        m = Module()
        p = self.plan
        freqs = p.outputs
        outs = [self.pin_clocks[n] if n in self.pin_clocks else Signal(name=f"pll_{n}")
                for n in self.domain_names]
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
            params[f"p_{name}_CPHASE"] = (p.clkop_div // 2
                                          + self.phases.get(self.domain_names[i + 1], 0))
            params[f"p_{name}_FPHASE"] = 0
            params[f"o_{name}"] = outs[i + 1]
            params[f"a_FREQUENCY_PIN_{name}"] = f"{freqs[i + 1]:.4f}".rstrip("0").rstrip(".")
        m.submodules.pll = Instance("EHXPLLL", **params)
        for name, clk, f in zip(self.domain_names, outs, freqs):
            if name in self.pin_names:      # (no flip-flop of the design runs on it)
                continue
            if platform is not None:
                platform.add_clock_constraint(clk, f * 1e6)
            m.d.comb += ClockSignal(name).eq(clk)
            if name not in self.global_resets:
                m.submodules[f"rst_{name}"] = ResetSynchronizer(~self.locked, domain=name)
                continue
            # the synchronised reset reaches the domain's flip-flops through a DCCA, so it
            # rides a global network instead of fabric routing (nextpnr promotes clocks
            # only; the ray tracer's reset reaches thousands of flip-flops)
            local = f"{name}_rs"
            m.domains += ClockDomain(local, local=True)
            m.d.comb += ClockSignal(local).eq(clk)
            m.submodules[f"rst_{name}"] = ResetSynchronizer(~self.locked, domain=local)
            rst = Signal(name=f"rst_{name}_global")
            m.submodules[f"rst_{name}_dcc"] = Instance("DCCA", i_CLKI=ResetSignal(local),
                                                       i_CE=1, o_CLKO=rst)
            m.d.comb += ResetSignal(name).eq(rst)
        return m
