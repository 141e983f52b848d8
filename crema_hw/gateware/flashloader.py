"""The loader of a design whose scene image sits in the ULX3S's SPI configuration flash,
beside the bitstream, instead of in block RAM: one pass over the image fills the grid's
or the engine's slot tables and a small colour table, and checks the image as it goes."""

import functools
import operator

from amaranth import Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..romformat import HEADER_WORDS
from ..spec import CRC32_RESIDUE, EMPTY_SLOT, SLOT_WORDS
from .loader import (CAMERA_FIELDS, ImageCheck, camera_registers, header_index, setup_states,
                     take_header_field)
from .records import (CameraSignature, ColourReadSignature, SceneLoadSignature,
                      ShadingSignature, vec3)
from .spiflash import READ, SPIFlashReader

__all__ = ["FlashSceneLoader", "FlashPinsSignature", "FLASH_SCENE_OFFSET", "flash_half_period",
           "READ_MHZ"]

#: Byte address of the scene image in the configuration flash: 2 MiB, past the largest
#: ECP5 bitstream the ULX3S takes (the LFE5U-85F's, about 2.3 MB uncompressed, is written
#: compressed; 1 MiB holds every compressed one of this project's builds, and 2 MiB
#: leaves room for the uncompressed 45F's 1.1 MB). The W25Q128JV holds 16 MiB.
FLASH_SCENE_OFFSET = 0x200000

#: Highest flash clock of Read Data (0x03) on the ULX3S's flash parts (W25Q128JV and
#: IS25LP128: 50 MHz; ``sim.spiflash.FlashTiming``).
READ_MHZ = 50.0


def flash_half_period(sync_mhz, limit_mhz=READ_MHZ):
    """Sync clocks of each half of the flash clock so that it stays within ``limit_mhz``
    (:class:`~crema_hw.gateware.spiflash.SPIFlashReader` runs at ``sync / 2 half``)."""
    if sync_mhz <= 0:
        raise ValueError(f"the clock must be positive, not {sync_mhz!r}")
    half = 1
    while sync_mhz / (2 * half) > limit_mhz:
        half += 1
    return half


class FlashPinsSignature(wiring.Signature):
    """A SPI flash's pins as the reader drives them (``Out`` is the reader's side).

    Members
    -------
    cs : Out(1)
        Chip select, high while selected (the pin is active low).
    sck, copi : Out(1)
        Clock (on the ECP5 through ``USRMCLK``) and data to the flash.
    cipo : In(1)
        Data from the flash.
    """

    def __init__(self):
        super().__init__({"cs": Out(1), "sck": Out(1), "copi": Out(1), "cipo": In(1)})


class FlashSceneLoader(wiring.Component):
    """Loads the grid (or the streaming engine's slot tables) from a scene image in SPI
    flash, in one pass over the image, one word as the flash gives it.

    The image is the one :func:`crema_hw.rom.encode` makes for the design (the same
    format as a block-RAM ROM, ``python -m tools.rom SCENE --flash``), read from
    :data:`FLASH_SCENE_OFFSET` by a :class:`SPIFlashReader`. As its words arrive: the
    header's camera and shading fields go into registers, slot words onto the load bus
    (a slot past the image's count as the empty record), cull-table words onto the load
    bus, and the triangle and dark tables into a colour memory on the chip, which serves
    the shader's reads; every word goes through the CRC-32. After the last word the
    image is judged as :class:`~crema_hw.gateware.loader.SceneLoader` judges a ROM
    (magic and version, the design's format tag, the CRC; twin:
    :func:`crema_hw.rom.rom_error`): a refused image raises ``error`` (the machine paints
    the error screen and traces nothing), a good one gets the grid's ``setup`` and
    ``done``. A blank or foreign flash is refused the same way.

    The slot tables keep what was loaded, so a later ``start`` (the camera moved) runs
    only the per-frame setup for the moved eye and light (:attr:`setup_cycles`), not
    another pass over the flash; after a refusal ``start`` reads the flash again.

    An image uploaded over the serial link sits at ``staging``
    (:class:`~crema_hw.gateware.linkport.LinkPort`): ``check`` passes over it judging
    it and changing nothing else (``checked`` pulses, ``check_good`` says the verdict),
    and ``replace`` loads it as the boot image is loaded.

    Parameters
    ----------
    depth : int
        Words of the image.
    n_slots, coord_width : int
        Slots the grid has; width of the eye on the grid.
    tag : int
        The design's format tag (a ROM with another is refused).
    colour_table, colours : int
        Word address of the triangle table and the entries kept on the chip (every id the
        slots can name).
    dark_table : int or None
        With shadows, the word address of the dark table (``colours`` entries).
    id_width, m_width, o_width, cull_words :
        As :class:`~crema_hw.gateware.loader.SceneLoader`'s.
    half_period : int
        Sync clocks of each half of the flash clock (:func:`flash_half_period`).
    offset : int
        Byte address of the image in the flash.

    Members
    -------
    start, eye_offset, light_offset, shadows_on, done, error, load, camera, shading,
    colours :
        As :class:`~crema_hw.gateware.loader.SceneLoader`'s.
    flash : Out(FlashPinsSignature)
        The flash's pins.
    check : In(1), checked : Out(1), check_good : Out(1)
        Judge the image at ``staging`` (taken while idle, held until ``checked``).
    replace : In(1)
        Load the image at ``staging`` (while idle; ``done`` falls until it is loaded).
    reading : Out(1)
        The flash is being read.
    """

    def __init__(self, depth, n_slots, coord_width, *, tag, colour_table, colours,
                 dark_table=None, id_width=16, m_width=64, o_width=64, cull_words=0,
                 half_period=1, offset=FLASH_SCENE_OFFSET, staging=None):
        if n_slots < 1:
            raise ValueError(f"the grid needs at least one slot, not {n_slots!r}")
        if not 0 <= tag < 1 << 32:
            raise ValueError(f"the format tag must be a 32-bit word, not {tag!r}")
        end = colour_table + colours if dark_table is None else dark_table + colours
        if colours < 1 or end > depth - 1:
            raise ValueError(f"{colours} colour entries from word {colour_table} do not fit "
                             f"an image of {depth} words")
        if offset < 0 or offset + 4 * depth > 1 << 24:
            raise ValueError(f"an image of {depth} words at byte {offset:#x} does not fit "
                             f"the flash's 24-bit addresses")
        self.depth = depth
        self.n_slots = n_slots
        self.coord_width = coord_width
        self.tag = tag
        self.colour_table = colour_table
        self.n_colours = colours
        self.dark_table = dark_table
        self.cull_words = cull_words
        self.offset = offset
        self.staging = offset if staging is None else staging
        if self.staging < 0 or self.staging + 4 * depth > 1 << 24:
            raise ValueError(f"a staged image of {depth} words at byte {self.staging:#x} "
                             f"does not fit the flash's 24-bit addresses")
        self.reader = SPIFlashReader(half_period=half_period, command=READ,
                                     count_width=max(1, depth.bit_length()))
        super().__init__({
            "start": In(1), "eye_offset": In(vec3(signed(coord_width))),
            "light_offset": In(vec3(signed(coord_width))), "shadows_on": In(1),
            "done": Out(1), "error": Out(2),
            "load": Out(SceneLoadSignature(n_slots, coord_width, cull_words)),
            "camera": Out(CameraSignature()),
            "shading": Out(ShadingSignature(m_width, o_width)),
            "colours": In(ColourReadSignature(id_width)),
            "flash": Out(FlashPinsSignature()),
            "check": In(1), "checked": Out(1), "check_good": Out(1), "replace": In(1),
            "reading": Out(1),
        })

    @property
    def cull_table(self):
        """Word address of the cull table (after the header and the slot records)."""
        return HEADER_WORDS + self.n_slots * SLOT_WORDS

    @property
    def triangle_capacity(self):
        """Triangle ids the colour memory holds."""
        return self.n_colours

    @property
    def colour_words(self):
        """Words of the colour memory: the triangle table, and the dark table behind it."""
        return self.n_colours * (1 if self.dark_table is None else 2)

    @property
    def colour_latency(self):
        """Clocks from the shader's colour address to its word: the address register and
        the colour memory's read."""
        return 2

    @property
    def load_cycles(self):
        """Cycles from the first ``start`` to the grid's ``setup`` pulse: the flash's run
        of every word (:meth:`SPIFlashReader.run_clocks`), the last word's count, the
        judgement and the setup pulse's register."""
        return self.reader.run_clocks(self.depth) + 3

    @property
    def setup_start_cycles(self):
        """Cycles from a later ``start`` (the image loaded) to the ``setup`` pulse."""
        return 1

    def elaborate(self, platform):
        m = Module()
        m.submodules.reader = rd = self.reader
        load = self.load
        m.d.comb += [self.flash.cs.eq(rd.cs), self.flash.sck.eq(rd.sck),
                     self.flash.copi.eq(rd.copi), rd.cipo.eq(self.flash.cipo),
                     self.reading.eq(rd.busy)]
        quiet = Signal()                            # a check pass: judge, change nothing
        word = rd.word
        index = Signal(range(self.depth + 1))       # words received
        loaded = Signal()                           # a good image is in the tables

        eye_rom, light_rom, header = camera_registers(m, self)

        # ------------------------------------------------ each word as the flash gives it
        check = ImageCheck(self.tag)
        rom_slots = Signal(32)
        slot = Signal(range(self.n_slots + 1))
        sword = Signal(range(SLOT_WORDS))
        cull_i = Signal(range(max(2, self.cull_words + 1)))
        col = Memory(shape=32, depth=self.colour_words, init=[])
        m.submodules.colour_table = col
        col_w = col.write_port()
        col_i = Signal(range(self.colour_words + 1))
        empty_neg = Signal()
        m.d.comb += empty_neg.eq(functools.reduce(
            operator.or_, [sword == i for i, v in enumerate(EMPTY_SLOT) if v == -1]))
        assert set(EMPTY_SLOT) <= {0, -1}
        m.d.sync += [load.en.eq(0), load.cull_en.eq(0)]
        colour_end = self.colour_table + self.n_colours
        with m.If(rd.valid):
            check.take(m, index, word, also=[index.eq(index + 1)])
        with m.If(rd.valid & ~quiet):
            with m.If(index < HEADER_WORDS):
                with m.Switch(index):
                    with m.Case(header_index("n_slots")):
                        m.d.sync += rom_slots.eq(word)
                    for field, target, c in CAMERA_FIELDS:
                        with m.Case(header_index(field)):
                            take_header_field(m, target, c, word, eye_rom, light_rom, header)
            with m.Elif(index < self.cull_table):
                # a slot word onto the load bus (a slot the image does not hold: empty)
                m.d.sync += [load.en.eq(1), load.slot.eq(slot), load.word.eq(sword)]
                with m.If(slot < rom_slots):
                    m.d.sync += load.data.eq(word)
                with m.Elif(empty_neg):
                    m.d.sync += load.data.eq(-1)
                with m.Else():
                    m.d.sync += load.data.eq(0)
                with m.If(sword == SLOT_WORDS - 1):
                    m.d.sync += [sword.eq(0), slot.eq(slot + 1)]
                with m.Else():
                    m.d.sync += sword.eq(sword + 1)
            if self.cull_words:
                with m.Elif(index < self.cull_table + self.cull_words):
                    m.d.sync += [load.cull_en.eq(1), load.cull_addr.eq(cull_i),
                                 load.data.eq(word), cull_i.eq(cull_i + 1)]
            regions = [(self.colour_table, colour_end)]
            if self.dark_table is not None:
                regions.append((self.dark_table, self.dark_table + self.n_colours))
            with m.Elif(functools.reduce(operator.or_, [(index >= lo) & (index < hi)
                                                        for lo, hi in regions])):
                m.d.comb += [col_w.en.eq(1), col_w.addr.eq(col_i), col_w.data.eq(word)]
                m.d.sync += col_i.eq(col_i + 1)

        m.d.sync += self.checked.eq(0)

        def read(address, state):
            m.d.comb += [rd.start.eq(1), rd.address.eq(address), rd.count.eq(self.depth)]
            m.d.sync += [index.eq(0), slot.eq(0), sword.eq(0), cull_i.eq(0), col_i.eq(0),
                         *check.restart()]
            m.next = state
        want = Signal()                             # a start that came during a check
        with m.FSM():
            with m.State("IDLE"):
                m.d.sync += [quiet.eq(0), want.eq(0)]
                with m.If(self.start | want):
                    m.d.sync += self.done.eq(0)
                    with m.If(loaded):
                        m.d.sync += load.setup.eq(1)
                        m.next = "SETUP"
                    with m.Else():
                        m.d.sync += self.error.eq(0)
                        read(self.offset, "READ")
                with m.Elif(self.replace):
                    m.d.sync += [self.done.eq(0), self.error.eq(0), loaded.eq(0)]
                    read(self.staging, "READ")
                with m.Elif(self.check & ~self.checked):
                    m.d.sync += quiet.eq(1)
                    read(self.staging, "CHECK")
            with m.State("CHECK"):
                with m.If(self.start):
                    m.d.sync += [want.eq(1), self.done.eq(0)]
                with m.If(index == self.depth):
                    m.d.sync += [self.checked.eq(1), quiet.eq(0),
                                 self.check_good.eq(check.format_ok & check.tag_ok
                                                    & (check.crc == CRC32_RESIDUE))]
                    m.next = "IDLE"
            with m.State("READ"):
                with m.If(index == self.depth):
                    check.judge(m, self.error, "IDLE",
                                ([loaded.eq(1), load.setup.eq(1)], "SETUP"))
            setup_states(m, load, self.done)

        # the shader's reads of the colour memory: its address registered, then the read
        c = self.colours
        rp = col.read_port()
        index_r = Signal(range(max(2, self.colour_words)))
        in_range = c.addr < self.n_colours
        base = Mux(c.dark, self.n_colours, 0) if self.dark_table is not None else 0
        m.d.sync += index_r.eq(base + Mux(in_range, c.addr, 0))
        m.d.comb += [rp.addr.eq(index_r), c.data.eq(rp.data)]
        return m
