"""A SPI NOR flash as gateware, for whole-machine simulations (pysim and CXXRTL alike):
it holds a scene image at a byte address and answers Read (0x03) in SPI mode 0, every
other byte erased (``0xFF``); with a staging area it also takes the serial link's writes
there (Write Enable, Read Status, Sector Erase, Page Program, each busy for a set number
of clocks). It follows the bus in the machine's own clock, so it checks no timing;
:class:`sim.spiflash.SPIFlashModel` checks every rule of the bus against the same reader
and writer in the unit tests. It does flag a write rule broken (``violation``)."""

from amaranth import Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from crema_hw.gateware.flashwriter import (PAGE_PROGRAM, READ_STATUS, SECTOR_BYTES,
                                           SECTOR_ERASE, WRITE_ENABLE)
from crema_hw.gateware.spiflash import READ

__all__ = ["FlashChip"]


class FlashChip(wiring.Component):
    """A flash whose bytes ``base`` to ``base + 4 len(words)`` hold ``words``, little-endian
    (as ``python -m tools.rom SCENE --flash`` writes them), the rest ``0xFF``.

    On each rising edge of ``sck`` while selected it shifts in ``copi`` (the command and
    the 24-bit address, MSB first); from the falling edge after the address's last bit
    on, each falling edge puts the next data bit on ``cipo`` (each byte MSB first, the
    address counting up). Read Status answers its status byte (bit 0 busy, bit 1 the
    write-enable latch) again and again; other commands give ``0xFF`` bytes.

    Parameters
    ----------
    words : list of int
        The image's 32-bit words.
    base : int
        Byte address of the first word (a multiple of 4).
    staging : (int, int) or None
        A writable area: its byte address (a multiple of 4 KiB) and words, erased at
        the start but for the words ``staged``. Sector Erase and Page Program (after Write Enable) change it; they
        are busy ``erase_clocks`` (at least a clock a word of the sector) and
        ``program_clocks``.

    Members
    -------
    cs, sck, copi : In(1)
        Chip select (high: selected), clock and data in.
    cipo : Out(1)
    violation : Out(1)
        Sticky: an erase or program without Write Enable, or outside the staging area, a
        command other than Read Status while busy, or a program cut off inside a byte.
    """

    def __init__(self, words, base=0, *, staging=None, staged=None, erase_clocks=1024,
                 program_clocks=64):
        if base % 4 or not 0 <= base < 1 << 24:
            raise ValueError(f"base must be a 24-bit byte address, a multiple of 4, not "
                             f"{base!r}")
        self.words = [int(w) & 0xFFFFFFFF for w in words]
        if not self.words:
            raise ValueError("the flash needs at least one word of image")
        if staging is not None:
            sbase, swords = staging
            if sbase % SECTOR_BYTES or swords < 1 or sbase + 4 * swords > 1 << 24:
                raise ValueError(f"the staging area must start on a 4 KiB sector and fit "
                                 f"the flash, not {staging!r}")
            if not (sbase >= base + 4 * len(self.words) or sbase + 4 * swords <= base):
                raise ValueError("the staging area overlaps the image")
        self.base = base
        self.staging = staging
        #: The staging area's memory (``None`` without one): what a test reads back.
        # (``staged``: words already in it, the rest erased)
        staged = [int(w) & 0xFFFFFFFF for w in (staged or [])]
        if staging is not None and len(staged) > staging[1]:
            raise ValueError("the staged words do not fit the staging area")
        self.staging_memory = None if staging is None else Memory(
            shape=32, depth=staging[1],
            init=staged + [0xFFFFFFFF] * (staging[1] - len(staged)))
        self.erase_clocks = max(erase_clocks, SECTOR_BYTES // 4)
        self.program_clocks = program_clocks
        super().__init__({"cs": In(1), "sck": In(1), "copi": In(1), "cipo": Out(1),
                          "violation": Out(1)})

    def elaborate(self, platform):
        m = Module()
        n = len(self.words)
        m.submodules.image = image = Memory(shape=32, depth=n, init=self.words)
        rp = image.read_port(domain="comb")
        prev_sck = Signal()
        rising = Signal(range(33))            # rising edges of the header so far
        header = Signal(32)                   # command and address, MSB first
        cmd = Signal(8)
        addr = Signal(24)                     # the byte being sent (or programmed)
        bit = Signal(3)                       # its bit (0: the MSB)
        m.d.sync += prev_sck.eq(self.sck)
        rel = Signal(25)
        inside = Signal()
        m.d.comb += [rel.eq(addr - self.base), inside.eq((addr >= self.base) & (rel[2:] < n)),
                     rp.addr.eq(Mux(inside, rel[2:], 0))]    # (CXXRTL checks the bounds)
        byte = Signal(8)
        m.d.comb += byte.eq(Mux(inside, rp.data.word_select(rel[:2], 8), 0xFF))
        wel = Signal()
        busy = Signal(range(self.erase_clocks + self.program_clocks + 1))
        status = Cat(busy != 0, wel, 0, 0, 0, 0, 0, 0)
        rise = self.cs & self.sck & ~prev_sck
        fall = self.cs & ~self.sck & prev_sck
        if self.staging is not None:
            byte = self._staging(m, addr, byte, cmd, rising, rise, wel, busy)
        data = Signal()
        m.d.comb += data.eq(Mux(cmd == READ_STATUS, status[::-1].bit_select(bit, 1),
                                (cmd != READ) | byte[::-1].bit_select(bit, 1)))
        with m.If(~self.cs):
            m.d.sync += [rising.eq(0), self.cipo.eq(1)]
        with m.Elif(rise):                          # rising edge: take copi
            with m.If(rising < 32):
                m.d.sync += [header.eq((header << 1) | self.copi), rising.eq(rising + 1)]
                with m.If(rising == 7):
                    m.d.sync += [cmd.eq(Cat(self.copi, header[:7])), bit.eq(0)]
                    with m.If((busy != 0) & (Cat(self.copi, header[:7]) != READ_STATUS)):
                        m.d.sync += self.violation.eq(1)
                with m.If(rising == 31):
                    m.d.sync += [addr.eq((header[:23] << 1) | self.copi), bit.eq(0)]
        with m.Elif(fall & ((rising == 32) | ((cmd == READ_STATUS) & (rising >= 8)))):
            m.d.sync += [self.cipo.eq(data), bit.eq(bit + 1)]   # a data bit out
            with m.If((bit == 7) & (cmd == READ)):
                m.d.sync += addr.eq(addr + 1)
        return m

    def _staging(self, m, addr, byte_boot, cmd, rising, rise, wel, busy):
        """The writable area: its memory, the program's bytes into it, the erase's loop and
        the latch; returns the byte a Read at ``addr`` sees."""
        sbase, swords = self.staging
        m.submodules.staging = st = self.staging_memory
        rp = st.read_port(domain="comb")
        wp = st.write_port(granularity=8)
        rel = Signal(25)
        inside = Signal()
        m.d.comb += [rel.eq(addr - sbase), inside.eq((addr >= sbase) & (rel[2:] < swords)),
                     rp.addr.eq(Mux(inside, rel[2:], 0))]
        byte = Signal(8)
        m.d.comb += byte.eq(Mux(inside, rp.data.word_select(rel[:2], 8), byte_boot))
        prev_cs = Signal()
        m.d.sync += prev_cs.eq(self.cs)
        pbyte = Signal(8)                     # a program's byte coming in
        pbit = Signal(3)
        nbits_ok = Signal()                   # the program so far ends on a byte
        erase_at = Signal(range(swords + SECTOR_BYTES // 4 + 1))
        erase_left = Signal(range(SECTOR_BYTES // 4 + 1))
        with m.If(busy != 0):
            m.d.sync += busy.eq(busy - 1)
        with m.If(rise & (rising == 32) & (cmd == PAGE_PROGRAM)):
            nb = Cat(self.copi, pbyte[:7])
            m.d.sync += [pbyte.eq(nb), pbit.eq(pbit + 1), nbits_ok.eq(pbit == 7)]
            with m.If(pbit == 7):
                with m.If(~wel | ~inside):
                    m.d.sync += self.violation.eq(1)
                with m.Else():
                    lane = rel[:2]
                    m.d.comb += [wp.addr.eq(rel[2:]), wp.data.eq((nb & byte).replicate(4)),
                                 wp.en.eq(1 << lane)]
                m.d.sync += addr.eq(Cat((addr[:8] + 1)[:8], addr[8:]))   # wraps in the page
        with m.If(self.cs & ~prev_cs):
            m.d.sync += [pbit.eq(0), nbits_ok.eq(1)]
        with m.If(~self.cs & prev_cs):             # released: the command takes effect
            with m.If(cmd == WRITE_ENABLE):
                m.d.sync += wel.eq(1)
            with m.Elif(cmd == PAGE_PROGRAM):
                m.d.sync += [wel.eq(0), busy.eq(self.program_clocks)]
                with m.If(~nbits_ok | ~wel):
                    m.d.sync += self.violation.eq(1)
            with m.Elif(cmd == SECTOR_ERASE):
                m.d.sync += wel.eq(0)
                with m.If(~wel | ~inside | (rising != 32)):
                    m.d.sync += self.violation.eq(1)
                with m.Else():
                    m.d.sync += [busy.eq(self.erase_clocks), erase_at.eq(rel[12:] << 10),
                                 erase_left.eq(SECTOR_BYTES // 4)]
            m.d.sync += cmd.eq(0)
        with m.If(erase_left != 0):                # a word of the sector a clock
            m.d.sync += [erase_left.eq(erase_left - 1), erase_at.eq(erase_at + 1)]
            with m.If(erase_at < swords):
                m.d.comb += [wp.addr.eq(erase_at), wp.data.eq(0xFFFFFFFF), wp.en.eq(0b1111)]
        return byte
