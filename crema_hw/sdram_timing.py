"""The SDRAM part's timing and geometry, shared by the controller
(:class:`crema_hw.gateware.sdram.SDRAMController`) and the behavioural model that checks
it (:class:`sim.sdram.SDRAMModel`): the datasheet's figures in ns, turned into whole clocks
of the controller's clock."""

import math
from dataclasses import dataclass

__all__ = ["SDRAMTiming", "AS4C32M16SB_7", "ULX3S_SDRAM"]


@dataclass(frozen=True)
class SDRAMTiming:
    """A single-data-rate SDRAM: its geometry, timing (ns) and CAS latencies.

    Members
    -------
    name : str
    row_bits, col_bits, bank_bits, data_bits : int
        Geometry: ``2**bank_bits`` banks of ``2**row_bits`` rows of ``2**col_bits`` words.
    t_rc, t_rfc, t_rcd, t_rp, t_rrd, t_mrd, t_ras, t_wr : float
        Row cycle, refresh cycle, activate to read/write, precharge, activate to activate
        (other bank), mode register set, activate to precharge (min), write recovery (ns).
    t_ras_max : float
        Longest a row may stay open (ns).
    t_refi : float
        Average refresh interval (ns): ``2**row_bits`` refreshes every ``2**row_bits``
        ``t_refi``.
    power_up : float
        Power-up wait with the clock running and NOPs before the first command (ns).
    cl_min_tck : dict
        CAS latency: the shortest clock period (ns) it allows.
    t_ac, t_oh : float
        Read data: valid at most ``t_ac`` after the clock edge, held at least ``t_oh``
        after the next (ns).
    t_is, t_ih : float
        Command, address and write data: set up ``t_is`` before the part's clock edge and
        held ``t_ih`` after it (ns).
    """
    name: str
    row_bits: int
    col_bits: int
    bank_bits: int
    data_bits: int
    t_rc: float
    t_rfc: float
    t_rcd: float
    t_rp: float
    t_rrd: float
    t_mrd: float
    t_ras: float
    t_ras_max: float
    t_wr: float
    t_refi: float
    power_up: float
    cl_min_tck: dict
    t_ac: float = 6.0
    t_oh: float = 2.5
    t_is: float = 1.5
    t_ih: float = 0.8

    def clocks(self, ns, clock_mhz):
        """Whole clocks of ``clock_mhz`` covering ``ns`` (at least one)."""
        return max(1, math.ceil(ns * clock_mhz / 1e3 - 1e-9))

    def cas_latency(self, clock_mhz):
        """The smallest CAS latency the part allows at ``clock_mhz``; ValueError if none."""
        tck = 1e3 / clock_mhz
        for cl in sorted(self.cl_min_tck):
            if tck >= self.cl_min_tck[cl] - 1e-9:
                return cl
        raise ValueError(f"{self.name} runs at most "
                         f"{1e3 / min(self.cl_min_tck.values()):.0f} MHz, not {clock_mhz}")

    @property
    def words(self):
        """Words the part holds."""
        return 1 << (self.row_bits + self.col_bits + self.bank_bits)


#: The ULX3S's 32 MB SDRAM (Alliance Memory AS4C32M16SB, speed grade -7; its datasheet's
#: AC table; tAC is its CL2 figure, the longer): 4 banks x 8,192 rows x 1,024 columns x
#: 16 bits.
AS4C32M16SB_7 = SDRAMTiming(
    name="AS4C32M16SB-7", row_bits=13, col_bits=10, bank_bits=2, data_bits=16,
    t_rc=63.0, t_rfc=63.0, t_rcd=21.0, t_rp=21.0, t_rrd=14.0, t_mrd=14.0, t_ras=42.0,
    t_ras_max=120_000.0, t_wr=14.0, t_refi=7_800.0, power_up=200_000.0,
    cl_min_tck={2: 10.0, 3: 7.0}, t_ac=6.0, t_oh=2.5, t_is=1.5, t_ih=0.8)

#: The ULX3S's SDRAM as this project drives it: the geometry of its 32 MB (256 Mbit) parts,
#: 4 banks x 8,192 rows x 512 columns x 16 bits (on a 64 MB part it uses half the
#: columns), with the AS4C32M16SB-7's timing above (check your board's part against it).
ULX3S_SDRAM = SDRAMTiming(**{**AS4C32M16SB_7.__dict__, "name": "ULX3S 32 MB (AS4C32M16SB-7 timing)",
                             "col_bits": 9})
