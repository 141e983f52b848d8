"""A SPI NOR flash for the Amaranth simulator: the ULX3S's configuration flash as a scene
image source (for :class:`crema_hw.gateware.spiflash.SPIFlashReader`) and the serial
link's staging area (for :class:`crema_hw.gateware.flashwriter.SPIFlashWriter`). It stores
bytes, answers Read (0x03) and Fast Read (0x0B) in SPI mode 0, takes Write Enable (0x06),
Read Status (0x05), Sector Erase (0x20) and Page Program (0x02), and fails the simulation
on any broken rule of the bus: clock too fast for the command or its halves too short,
chip select high too briefly between commands, a clock edge too soon after chip select,
the clock high when chip select falls, an unknown command; and of the writes: an erase or
a program without Write Enable, any command but Read Status while the flash is busy, a
program past its page or a command cut off inside a byte.

The limits are those of the 128 Mbit parts fitted to the ULX3S (Winbond W25Q128JV, ISSI
IS25LP128; their datasheets): Read at up to 50 MHz, Fast Read at up to 104 MHz with 8
dummy clocks, clock high and low each at least 45 % of the shortest period, chip select
high at least 10 ns between reads, at least 5 ns from chip select to the first rising
edge; data out valid at most 7 ns after a falling edge (``output_delay`` sync clocks here)
and held until the next falling edge.
"""

from dataclasses import dataclass

from crema_hw.gateware.flashwriter import PAGE_BYTES, erase_twin, program_twin

__all__ = ["SPIFlashModel", "SPIFlashViolation", "FlashTiming"]


class SPIFlashViolation(AssertionError):
    """A rule of the SPI bus broken by the design under test."""


@dataclass(frozen=True)
class FlashTiming:
    """The bus limits checked, in ns and MHz (defaults: the ULX3S's flash)."""
    read_mhz: float = 50.0           # Read (0x03)
    fast_read_mhz: float = 104.0     # Fast Read (0x0B)
    half_share: float = 0.45         # clock high and low, each, of the shortest period
    cs_high_ns: float = 10.0         # chip select deselect time between commands
    cs_setup_ns: float = 5.0         # chip select low to the first rising edge


class SPIFlashModel:
    """Serves reads of ``image`` (bytes) on the pins ``cs`` (high: selected), ``sck``,
    ``copi`` and ``cipo`` of a design clocked every ``clock_ns``.

    Members
    -------
    image : bytearray
    reads : list of (command, address, bytes_sent)
        Every read served, in order.
    writes : list of (command, address, bytes)
        Every erase and program done, in order.
    violations : list of str
        Every broken rule (also raised as :class:`SPIFlashViolation` at once unless
        ``strict=False``).
    """

    COMMANDS = {0x03: 0, 0x0B: 8}        # read command: dummy clocks
    WRITES = {0x06, 0x05, 0x20, 0x02}     # Write Enable, Read Status, Sector Erase, Program

    def __init__(self, image, *, clock_ns, output_delay=1, timing=FlashTiming(),
                 strict=True, erase_clocks=200, program_clocks=50):
        if clock_ns <= 0:
            raise ValueError(f"clock_ns must be positive, not {clock_ns!r}")
        if output_delay < 0:
            raise ValueError(f"output_delay must be 0 or more clocks, not {output_delay!r}")
        self.image = bytearray(image)
        self.erase_clocks, self.program_clocks = erase_clocks, program_clocks
        self.writes = []
        self.clock_ns = clock_ns
        self.output_delay = output_delay
        self.timing = timing
        self.strict = strict
        self.reads = []
        self.violations = []

    def _fail(self, what):
        self.violations.append(what)
        if self.strict:
            raise SPIFlashViolation(what)

    def _limit_mhz(self, command):
        return self.timing.read_mhz if command == 0x03 else self.timing.fast_read_mhz

    def _finish(self, command, rising, address, data, wel, t):
        """A command's chip select released after ``rising`` clocks: the latch and the
        busy time it leaves, ``(wel, busy_until)``."""
        if command not in (0x06, 0x20, 0x02):
            return wel, None
        if rising % 8:
            self._fail(f"clock {t}: command {command:#04x} cut off after {rising} bits")
            return wel, None
        if command == 0x06:
            return True, None
        if not wel:
            self._fail(f"clock {t}: command {command:#04x} without Write Enable")
            return wel, None
        if command == 0x20:
            if rising != 32:
                self._fail(f"clock {t}: sector erase of {rising} bits, not 32")
                return False, None
            erase_twin(self.image, address)
            self.writes.append((command, address, 0))
            return False, t + self.erase_clocks
        if len(data) > PAGE_BYTES - address % PAGE_BYTES or not data:
            self._fail(f"clock {t}: program of {len(data)} bytes at {address:#x} "
                       f"leaves its page")
        program_twin(self.image, address, data)
        self.writes.append((command, address, len(data)))
        return False, t + self.program_clocks

    def process(self, cs, sck, copi, cipo):
        """The background testbench that plays the flash on these signals."""
        async def serve(ctx):
            t = 0                       # clocks since the start
            prev_cs = prev_sck = 0
            cs_rose = None              # clock chip select was released
            cs_fell = None
            last_rise = last_fall = None
            rising = 0                  # rising edges since chip select fell
            header = 0
            command = address = None
            pending = []                # (clock due, bit): the output's delay
            sent = 0
            wel, busy_until, data, byte = False, 0, [], 0
            while True:
                await ctx.tick()
                t += 1
                c, s, d = ctx.get(cs), ctx.get(sck), ctx.get(copi)
                while pending and pending[0][0] <= t:
                    ctx.set(cipo, pending.pop(0)[1])
                if c and not prev_cs:                      # selected
                    if s:
                        self._fail(f"clock {t}: sck high as chip select falls (mode 0)")
                    if cs_rose is not None and (t - cs_rose) * self.clock_ns < \
                            self.timing.cs_high_ns:
                        self._fail(f"clock {t}: chip select high for only "
                                   f"{(t - cs_rose) * self.clock_ns:g} ns")
                    cs_fell, rising, header, command, address = t, 0, 0, None, 0
                    last_rise = last_fall = None
                    sent = 0
                elif prev_cs and not c:                    # released
                    cs_rose = t
                    if command in self.COMMANDS:
                        self.reads.append((command, address, sent))
                    wel, until = self._finish(command, rising, address, data, wel, t)
                    busy_until = until if until is not None else busy_until
                    data = []
                    pending.clear()
                if c and s and not prev_sck:               # rising edge: sample copi
                    if rising == 0 and (t - cs_fell) * self.clock_ns < \
                            self.timing.cs_setup_ns:
                        self._fail(f"clock {t}: first rising edge "
                                   f"{(t - cs_fell) * self.clock_ns:g} ns after chip select")
                    if last_rise is not None and command is not None:
                        period = (t - last_rise) * self.clock_ns
                        if period < 1e3 / self._limit_mhz(command):
                            self._fail(f"clock {t}: sck period {period:g} ns is too short "
                                       f"for command {command:#04x}")
                    if last_fall is not None and command is not None:
                        low = (t - last_fall) * self.clock_ns
                        if low < self.timing.half_share * 1e3 / self._limit_mhz(command):
                            self._fail(f"clock {t}: sck low for only {low:g} ns")
                    last_rise = t
                    if rising < 8:
                        header = header << 1 | d
                        if rising == 7:
                            if header not in self.COMMANDS and header not in self.WRITES:
                                self._fail(f"clock {t}: unknown command {header:#04x}")
                                command = None
                            else:
                                command = header
                                if t < busy_until and command != 0x05:
                                    self._fail(f"clock {t}: command {command:#04x} while "
                                               f"the flash is busy")
                    elif command in (0x06, 0x05):
                        pass
                    elif rising < 32 and command is not None:
                        address = address << 1 | d
                    elif command == 0x02:
                        byte = byte << 1 | d
                        if rising % 8 == 7:
                            data.append(byte & 0xFF)
                    rising += 1
                if c and prev_sck and not s:               # falling edge: drive cipo
                    if last_rise is not None and command is not None:
                        high = (t - last_rise) * self.clock_ns
                        if high < self.timing.half_share * 1e3 / self._limit_mhz(command):
                            self._fail(f"clock {t}: sck high for only {high:g} ns")
                    last_fall = t
                    if command == 0x05 and rising >= 8:   # the status, again and again
                        status = (t < busy_until) | wel << 1
                        pending.append((t + self.output_delay,
                                        status >> (7 - (rising - 8) % 8) & 1))
                        if self.output_delay == 0:
                            ctx.set(cipo, pending.pop()[1])
                    elif command in self.COMMANDS:
                        data_bit = rising - 32 - self.COMMANDS[command]
                        if data_bit >= 0:
                            byte = self.image[(address + data_bit // 8) % len(self.image)]
                            bit = byte >> (7 - data_bit % 8) & 1
                            pending.append((t + self.output_delay, bit))
                            sent = data_bit // 8 + 1
                            if self.output_delay == 0:
                                ctx.set(cipo, pending.pop()[1])
                prev_cs, prev_sck = c, s
        return serve
