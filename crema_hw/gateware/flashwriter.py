"""Writes to a SPI NOR flash (the ULX3S's configuration flash): a 4 KiB sector erased, or a
page programmed, each followed by polling the flash's status until the write is done
(golden twin: :func:`program_twin`). The serial link stages an uploaded scene image this
way (:mod:`crema_hw.gateware.linkport`)."""

from amaranth import C, Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["SPIFlashWriter", "program_twin", "erase_twin", "WRITE_ENABLE", "READ_STATUS",
           "SECTOR_ERASE", "PAGE_PROGRAM", "SECTOR_BYTES", "PAGE_BYTES"]

#: Write Enable: sets the write-enable latch that an erase or a program needs.
WRITE_ENABLE = 0x06
#: Read Status Register 1: bit 0 is "busy" (write in progress), bit 1 the latch.
READ_STATUS = 0x05
#: Sector Erase: a 24-bit address; the 4 KiB sector holding it becomes all ``0xFF``.
SECTOR_ERASE = 0x20
#: Page Program: a 24-bit address, then 1 to 256 bytes, ANDed into the page (wrapping
#: inside the 256-byte page).
PAGE_PROGRAM = 0x02
SECTOR_BYTES = 4096
PAGE_BYTES = 256


def erase_twin(image, address):
    """Twin of an erase: the sector of ``image`` (a bytearray) holding ``address``."""
    lo = address - address % SECTOR_BYTES
    image[lo:lo + SECTOR_BYTES] = b"\xff" * min(SECTOR_BYTES, len(image) - lo)


def program_twin(image, address, data):
    """Twin of a program: ``data`` ANDed into ``image`` from ``address`` on, wrapping inside
    its page (as the parts do)."""
    page = address - address % PAGE_BYTES
    for i, b in enumerate(data):
        a = page + (address + i) % PAGE_BYTES
        image[a] &= b


class SPIFlashWriter(wiring.Component):
    """Erases a sector or programs a page: Write Enable, the command with its address (and
    the page's bytes), then Read Status until the busy bit clears; each command in its own
    chip select, released for at least one flash clock between them.

    The bus is the one :class:`~crema_hw.gateware.spiflash.SPIFlashReader` drives (SPI
    mode 0, a bit out while ``sck`` is low, ``cipo`` sampled as ``sck`` falls, ``f_sync / (2
    half_period)``), so the two can share the pins one at a time.

    Parameters
    ----------
    half_period : int
        Sync clocks of each half of the flash clock, 1 or more.

    Members
    -------
    start : In(1)
        Starts an operation (ignored while ``busy``).
    program : In(1)
        At ``start``: program ``length`` bytes (else erase the sector of ``address``).
    address : In(24), length : In(9)
        Byte address; bytes to program, 1 to 256, all in the address's page.
    index : Out(8), data : In(8)
        The page byte the writer takes next, and that byte a clock later (a memory's
        read port).
    busy : Out(1), done : Out(1)
        From ``start`` until the flash is no longer busy; ``done`` pulses at the end.
    cs, sck, copi : Out(1), cipo : In(1)
        The flash's pins (``cs`` high: selected).
    """

    def __init__(self, *, half_period=1):
        if not (isinstance(half_period, int) and half_period >= 1):
            raise ValueError(f"half_period must be a whole number of clocks, 1 or more, not "
                             f"{half_period!r}")
        self.half_period = half_period
        super().__init__({"start": In(1), "program": In(1), "address": In(24),
                          "length": In(9), "index": Out(8), "data": In(8),
                          "busy": Out(1), "done": Out(1),
                          "cs": Out(1), "sck": Out(1), "copi": Out(1), "cipo": In(1)})

    @property
    def gap_clocks(self):
        """Sync clocks chip select stays released between two commands: a flash clock."""
        return 2 * self.half_period

    def command_clocks(self, nbytes):
        """Sync clocks a command of ``nbytes`` bytes holds chip select."""
        return 8 * nbytes * 2 * self.half_period

    def elaborate(self, platform):
        m = Module()
        hp = self.half_period
        phase = Signal(range(hp))
        high = Signal()
        edge = phase == hp - 1
        with m.If(self.cs):
            m.d.sync += phase.eq(phase + 1)
            with m.If(edge):
                m.d.sync += [phase.eq(0), high.eq(~high)]
        fall = self.cs & edge & high          # sck falls after this clock
        sr = Signal(8)                        # the byte going out, MSB first
        rx = Signal(8)
        bit = Signal(3)
        count = Signal(range(4 + 257))        # bytes of this command done
        gap = Signal(range(self.gap_clocks + 1))
        program = Signal()
        address = Signal(24)
        length = Signal(9)
        m.d.comb += [self.sck.eq(high & self.cs), self.copi.eq(sr[7])]
        rx_next = Cat(self.cipo, rx[:7])
        byte_done = fall & (bit == 7)
        with m.If(fall):
            m.d.sync += [rx.eq(rx_next), bit.eq(bit + 1), sr.eq(sr << 1)]
        with m.If(byte_done):
            m.d.sync += count.eq(count + 1)
        m.d.comb += self.index.eq(Mux(count >= 3, count - 3, 0))
        m.d.sync += self.done.eq(0)

        def select(first_byte, state):
            m.d.sync += [self.cs.eq(1), phase.eq(0), high.eq(0), bit.eq(0), count.eq(0),
                         sr.eq(first_byte)]
            m.next = state

        def release(state):
            m.d.sync += [self.cs.eq(0), gap.eq(self.gap_clocks)]
            m.next = state

        with m.FSM(name="flashwriter"):
            with m.State("IDLE"):
                with m.If(self.start):
                    m.d.sync += [self.busy.eq(1), program.eq(self.program),
                                 address.eq(self.address), length.eq(self.length)]
                    select(C(WRITE_ENABLE, 8), "ENABLE")
            with m.State("ENABLE"):
                with m.If(byte_done):
                    release("GAP_COMMAND")
            with m.State("GAP_COMMAND"):
                m.d.sync += gap.eq(gap - 1)
                with m.If(gap == 1):
                    select(Mux(program, PAGE_PROGRAM, SECTOR_ERASE), "COMMAND")
            with m.State("COMMAND"):
                with m.If(byte_done):
                    last = Mux(program, 3 + length, 3)
                    with m.If(count == last):
                        release("GAP_POLL")
                    with m.Else():
                        m.d.sync += sr.eq(Mux(count == 0, address[16:24],
                                          Mux(count == 1, address[8:16],
                                          Mux(count == 2, address[0:8], self.data))))
            with m.State("GAP_POLL"):
                m.d.sync += gap.eq(gap - 1)
                with m.If(gap == 1):
                    select(C(READ_STATUS, 8), "POLL")
            with m.State("POLL"):
                with m.If(byte_done):
                    m.d.sync += sr.eq(0)
                    with m.If((count != 0) & ~rx_next[0]):     # a status byte: not busy
                        release("GAP_DONE")
            with m.State("GAP_DONE"):
                m.d.sync += gap.eq(gap - 1)
                with m.If(gap == 1):
                    m.d.sync += [self.busy.eq(0), self.done.eq(1)]
                    m.next = "IDLE"
        return m
