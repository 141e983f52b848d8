"""Scene ROM in block RAM and the loader that feeds the nano-processor grid."""

import functools
import operator

from amaranth import Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..rom import (HEADER_FIELDS, HEADER_WORDS, MAGIC, VERSION, WHITEN_MAX_WORDS,
                   WHITEN_RUN_BITS, whiten, whitening_terms)
from ..spec import (CRC32_RESIDUE, EMPTY_SLOT, ROM_BAD_FORMAT, ROM_CORRUPT, ROM_OTHER_DESIGN,
                    SLOT_WORDS, crc32_masks)
from .records import (CameraSignature, ColourReadSignature, SceneLoadSignature,
                      ShadingSignature, vec3)

__all__ = ["SceneLoader", "header_index"]


#: Header fields the loader copies to its outputs: (ROM field, output, component or word).
CAMERA_FIELDS = ([(f"eye_{a}", "eye", i) for i, a in enumerate("xyz")]
                 + [(f"{v}_{a}", v, i) for v in ("d0", "du", "dv") for i, a in enumerate("xyz")]
                 + [("shading", "shading", None), ("background", "background", None),
                    ("depth_m_lo", "depth_m", 0), ("depth_m_hi", "depth_m", 1),
                    ("depth_o_lo", "depth_o", 0), ("depth_o_hi", "depth_o", 1),
                    ("depth_g", "depth_g", None), ("shadows", "shadows", None)]
                 + [(f"light_{a}", "light", i) for i, a in enumerate("xyz")])


def header_index(name):
    """Word index of a header field in the scene ROM."""
    for i, (n, _) in enumerate(HEADER_FIELDS):
        if n == name:
            return i
    raise KeyError(name)


def whitening_value(addr):
    """The ROM's whitening word at word address ``addr`` (an Amaranth value), as
    :func:`crema_hw.rom.whitening` (its golden twin) defines it: per bit, two parities, one
    product and a rotated bilinear term of the address's bits inside its 512-word run
    (``x``) and the run's number (``r``); two or three LUT levels, no multiplier."""
    n = WHITEN_RUN_BITS
    x = addr[:n]
    if len(x) < n:                  # a ROM of less than a block: the upper bits are 0
        x = Cat(x, Const(0, n - len(x)))
    r = addr[n:]
    bits = []
    for bit in range(32):
        xm, rm, (p, q), rot = whitening_terms(bit)
        terms = [(x & xm).xor(), x[p] & x[q]]
        if len(r):
            terms.append((r & (rm & ((1 << len(r)) - 1))).xor())
            terms += [r[s] & x[(s + rot) % n] for s in range(len(r))]
        v = terms[0]
        for t in terms[1:]:
            v = v ^ t
        bits.append(v)
    return Cat(*bits)


class SceneLoader(wiring.Component):
    """Holds the scene ROM image (``crema_hw.rom``) in block RAM and loads the grid.

    On ``start`` it first checks the whole image (:attr:`check_cycles`): the magic and
    format version, the format tag of the design it was made for, and the CRC-32 of every
    word (twin: :func:`crema_hw.rom.rom_error`); a ROM that fails is refused with
    ``error``. Then it reads the camera from the header (eye, D0, DU, DV) and the shading
    constants, streams every slot record onto the grid's load bus, pulses the grid's
    ``setup`` and waits for it, then raises ``done``. ``eye_offset`` moves the eye from the
    ROM's position (camera control): changing it and pulsing ``start`` again re-runs setup.
    A second read port serves the shader's triangle-colour table. The block RAMs hold the
    image whitened (:func:`crema_hw.rom.whiten`), and both ports XOR the whitening of the
    address read (:func:`whitening_value`) off the word, so that the ROM's contents can be
    replaced in a finished bitstream whatever their size (``python -m tools.rom --swap``).

    Parameters
    ----------
    words : list of int
        The ROM image, 32-bit words (``crema_hw.rom.encode``).
    n_slots : int
        Slots the grid has (the ROM may hold fewer; the rest are loaded as empty,
        :data:`crema_hw.spec.EMPTY_SLOT`).
    coord_width : int
        Width of the eye on the grid.
    tag : int
        The design's format tag (``crema_hw.rom.design_tag``); a ROM with another tag is
        refused.
    id_width : int
        Width of the triangle ids the shader asks colours for.
    m_width, o_width : int
        Widths of the depth-shading constants the shader takes.
    cull_words : int
        Words of the streaming engine's cull table, which follows the slots in the ROM and
        goes to the engine on the load bus (``cull_en``) before the setup; 0 for a grid.
    dark_table : int or None
        With shadows, the word address of the dark table (the colours in shadow), which
        ends the triangle table; the shader reads it with ``colours.dark``.

    Members
    -------
    start : In(1)
    eye_offset : In(vec3(signed(coord_width)))
    light_offset : In(vec3(signed(coord_width)))
        Moves the light from the ROM's position (like ``eye_offset``).
    shadows_on : In(1)
        Cast shadows (ANDed with the ROM's ``shadows`` flag onto ``load.shadows``).
    done : Out(1)
        The scene is loaded and set up (cleared by ``start``).
    error : Out(2)
        Why the ROM was refused (``crema_hw.spec.ROM_*``; 0 while it is good): not a
        CREMA ROM of this format version, made for another design, or corrupt (CRC-32).
        A refused ROM is not loaded and ``done`` stays low.
    load : Out(SceneLoadSignature)
        Slot records, the eye and the setup handshake, to the grid.
    camera : Out(CameraSignature)
        To the ray generator.
    shading : Out(ShadingSignature)
        To the shader.
    colours : In(ColourReadSignature)
        The shader's reads of the triangle table.
    """

    def __init__(self, words, n_slots, coord_width, *, tag, id_width=16, m_width=64,
                 o_width=64, cull_words=0, dark_table=None):
        if n_slots < 1:
            raise ValueError(f"the grid needs at least one slot, not {n_slots!r}")
        if not 0 <= tag < 1 << 32:
            raise ValueError(f"the format tag must be a 32-bit word, not {tag!r}")
        self.tag = tag
        self.cull_words = cull_words
        self.dark_table = dark_table
        self.words = list(words)
        self.n_slots = n_slots
        self.coord_width = coord_width
        self.depth = len(self.words)
        if self.depth > WHITEN_MAX_WORDS:
            raise ValueError(f"the scene ROM holds at most {WHITEN_MAX_WORDS} words, not "
                             f"{self.depth}")
        # the block RAMs hold the words whitened (crema_hw.rom.whiten), so that ecpbram can
        # find any image to swap it; every read XORs the whitening of its address off
        self.rom = Memory(shape=32, depth=self.depth, init=whiten(self.words))
        self._rd = self.rom.read_port()
        self._aux = self.rom.read_port()
        super().__init__({
            "start": In(1), "eye_offset": In(vec3(signed(coord_width))),
            "light_offset": In(vec3(signed(coord_width))), "shadows_on": In(1),
            "done": Out(1),
            "error": Out(2),
            "load": Out(SceneLoadSignature(n_slots, coord_width, cull_words)),
            "camera": Out(CameraSignature()),
            "shading": Out(ShadingSignature(m_width, o_width)),
            "colours": In(ColourReadSignature(id_width)),
        })

    @property
    def cull_table(self):
        """Word address of the cull table (after the header and the slot records)."""
        return HEADER_WORDS + self.n_slots * SLOT_WORDS

    @property
    def colour_table(self):
        """Word address of the triangle table (after the slot records and the cull
        table)."""
        return self.cull_table + self.cull_words

    @property
    def triangle_capacity(self):
        """Triangle ids the ROM has colours for (the table ends before the dark table or
        the CRC word)."""
        end = self.dark_table if self.dark_table is not None else self.depth - 1
        return end - self.colour_table

    @property
    def check_cycles(self):
        """Cycles of the ROM check: one per word, one for the CRC's input register and one
        to decide."""
        return self.depth + 2

    @property
    def load_cycles(self):
        """Cycles from ``start`` to the grid's ``setup`` pulse: the check, the slot count,
        the camera and shading fields, one cycle per slot word, and two to finish the last
        read; then one per cull-table word and two more, if there is a table."""
        cull = self.cull_words + 2 if self.cull_words else 0
        return (self.check_cycles + 1 + 2 + len(CAMERA_FIELDS) + self.n_slots * SLOT_WORDS + 2
                + cull)

    def elaborate(self, platform):
        m = Module()
        m.submodules.rom = self.rom
        rd = self._rd
        # the word on rd.data was read at the address of the clock before: its whitening
        # comes from that address, registered beside the block RAMs' own address register
        rd_at = Signal.like(rd.addr, name="rd_at")
        rd_data = Signal(32, name="rd_data")
        m.d.sync += rd_at.eq(rd.addr)
        m.d.comb += rd_data.eq(rd.data ^ whitening_value(rd_at))
        load = self.load
        rom_slots = Signal(32)
        cam_fields = CAMERA_FIELDS
        eye_rom = [Signal(signed(32), name=f"eye_rom{c}") for c in range(3)]
        light_rom = [Signal(signed(32), name=f"light_rom{c}") for c in range(3)]
        # the moved eye and light, held inside the coordinate range (the design's eye and
        # light boxes are clipped to it, crema_hw.system.design_for_scene): an offset that
        # would carry them past it stops at its edge instead of wrapping around
        lim = (1 << (self.coord_width - 1)) - 1
        for c in range(3):
            for name, rom, off, out in (("eye", eye_rom, self.eye_offset, load.eye),
                                        ("light", light_rom, self.light_offset, load.light)):
                pos = Signal(signed(34), name=f"{name}_moved{c}")
                m.d.comb += pos.eq(rom[c] + off[c])
                # registered: the offsets change only between frames, and the first use
                # (the grid's setup) comes after the whole ROM check
                m.d.sync += out[c].eq(Mux(pos > lim, lim, Mux(pos < -lim, -lim, pos)))
        # the header's camera and shading words, as the ROM holds them (the outputs take
        # the widths their consumers need)
        header = {"d0": self.camera.d0, "du": self.camera.du, "dv": self.camera.dv,
                  "shading": Signal(1, name="shading_word"),
                  "background": Signal(16, name="background_word"),
                  "depth_m": Signal(64, name="depth_m_word"),
                  "depth_o": Signal(64, name="depth_o_word"),
                  "depth_g": Signal(6, name="depth_g_word"),
                  "shadows": Signal(1, name="shadows_word")}
        m.d.comb += load.shadows.eq(header["shadows"] & self.shadows_on)
        sh = self.shading
        m.d.comb += [sh.depth_mode.eq(header["shading"]), sh.background.eq(header["background"]),
                     sh.depth_m.eq(header["depth_m"]), sh.depth_o.eq(header["depth_o"]),
                     sh.depth_g.eq(header["depth_g"])]
        # the check of the whole image (format, tag, CRC-32)
        chk_addr = Signal(range(self.depth + 2))
        chk_index = Signal(range(self.depth + 2))
        chk_pend = Signal()
        chk_format = Signal()
        chk_tag = Signal()
        crc = Signal(32)
        crc_next = Signal(32)
        reg_mask, word_mask = crc32_masks()
        # the check takes the ROM word one clock after it leaves the block RAMs (their
        # output multiplexer and the CRC's XOR trees and compares are timed apart)
        crc_word = Signal(32)
        crc_pend = Signal()
        crc_index = Signal.like(chk_index)
        m.d.comb += crc_next.eq(Cat(
            (crc & reg_mask[i]).xor() ^ (crc_word & word_mask[i]).xor() for i in range(32)))
        idx = Signal(range(len(cam_fields) + 2))
        slot = Signal(range(self.n_slots + 1))
        word = Signal(range(SLOT_WORDS))
        addr = Signal(range(HEADER_WORDS + (self.n_slots + 1) * SLOT_WORDS))
        pend = Signal()         # a read issued last cycle: its data is on rd.data now
        pend_slot = Signal.like(slot)
        pend_word = Signal.like(word)
        pend_real = Signal()    # the slot exists in the ROM (else: load an empty slot)
        cull_i = Signal(range(self.cull_words + 2))
        cull_pend = Signal()
        cull_pend_i = Signal.like(cull_i)

        def begin():
            """On ``start``: read word 0 and check the image from the first word."""
            with m.If(self.start):
                m.d.sync += [idx.eq(0), self.done.eq(0), self.error.eq(0),
                             chk_addr.eq(1), chk_pend.eq(1), chk_index.eq(0), crc_pend.eq(0),
                             crc.eq(0xFFFFFFFF), chk_format.eq(1), chk_tag.eq(1)]
                m.d.comb += rd.addr.eq(0)
                m.next = "CHECK"
        with m.FSM():
            with m.State("IDLE"):
                begin()
            with m.State("CHECK"):
                # the whole image, one word a clock: the magic, version and format tag,
                # and the CRC-32 register (the last word is the CRC of all before it)
                m.d.comb += rd.addr.eq(Mux(chk_addr < self.depth, chk_addr, 0))
                m.d.sync += [crc_word.eq(rd_data), crc_pend.eq(chk_pend),
                             crc_index.eq(chk_index)]
                with m.If(chk_pend):
                    m.d.sync += chk_index.eq(chk_index + 1)
                with m.If(crc_pend):
                    m.d.sync += crc.eq(crc_next)
                    with m.If((crc_index == 0) & (crc_word != MAGIC)):
                        m.d.sync += chk_format.eq(0)
                    with m.If((crc_index == 1) & (crc_word != VERSION)):
                        m.d.sync += chk_format.eq(0)
                    with m.If((crc_index == header_index("format_tag"))
                              & (crc_word != self.tag)):
                        m.d.sync += chk_tag.eq(0)
                m.d.sync += [chk_pend.eq(chk_addr < self.depth),
                             chk_addr.eq(chk_addr + 1)]
                with m.If(~chk_pend & ~crc_pend):
                    with m.If(~chk_format):
                        m.d.sync += self.error.eq(ROM_BAD_FORMAT)
                        m.next = "ERROR"
                    with m.Elif(~chk_tag):
                        m.d.sync += self.error.eq(ROM_OTHER_DESIGN)
                        m.next = "ERROR"
                    with m.Elif(crc != CRC32_RESIDUE):
                        m.d.sync += self.error.eq(ROM_CORRUPT)
                        m.next = "ERROR"
                    with m.Else():
                        m.next = "HEADER"
            with m.State("ERROR"):
                # the ROM does not belong to this design: nothing is loaded or traced
                begin()
            with m.State("HEADER"):
                m.d.comb += rd.addr.eq(header_index("n_slots"))
                m.next = "COUNT"
            with m.State("COUNT"):
                m.d.sync += rom_slots.eq(rd_data)
                m.d.comb += rd.addr.eq(header_index(cam_fields[0][0]))
                m.next = "CAMERA"
            with m.State("CAMERA"):
                # rd_data holds field idx; issue the read of field idx+1
                with m.Switch(idx):
                    for i, (field, target, c) in enumerate(cam_fields):
                        with m.Case(i):
                            if target == "eye":
                                m.d.sync += eye_rom[c].eq(rd_data)
                            elif target == "light":
                                m.d.sync += light_rom[c].eq(rd_data)
                            elif c is None:
                                m.d.sync += header[target].eq(rd_data)
                            elif target in ("depth_m", "depth_o"):
                                m.d.sync += header[target][32 * c:32 * c + 32].eq(rd_data)
                            else:
                                m.d.sync += header[target][c].eq(rd_data)
                            if i + 1 < len(cam_fields):
                                m.d.comb += rd.addr.eq(header_index(cam_fields[i + 1][0]))
                m.d.sync += idx.eq(idx + 1)
                with m.If(idx == len(cam_fields) - 1):
                    m.d.sync += [slot.eq(0), word.eq(0), pend.eq(0), addr.eq(HEADER_WORDS)]
                    m.next = "SLOTS"
            with m.State("SLOTS"):
                # addr = HEADER_WORDS + slot * SLOT_WORDS + word, as a counter (no multiplier)
                m.d.comb += rd.addr.eq(Mux(addr < self.depth, addr, 0))
                m.d.sync += [pend.eq(slot < self.n_slots), pend_slot.eq(slot),
                             pend_word.eq(word), pend_real.eq(slot < rom_slots)]
                with m.If(slot < self.n_slots):
                    m.d.sync += addr.eq(addr + 1)
                    with m.If(word == SLOT_WORDS - 1):
                        m.d.sync += [word.eq(0), slot.eq(slot + 1)]
                    with m.Else():
                        m.d.sync += word.eq(word + 1)
                with m.Elif(~pend):
                    if self.cull_words:
                        m.d.sync += [cull_i.eq(0), cull_pend.eq(0)]
                        m.next = "CULL"
                    else:
                        m.next = "SETUP"
            if self.cull_words:
                with m.State("CULL"):
                    # the cull table, one word a clock onto the load bus (cull_en)
                    m.d.comb += rd.addr.eq(self.cull_table + Mux(cull_i < self.cull_words,
                                                                 cull_i, 0))
                    m.d.sync += [cull_pend.eq(cull_i < self.cull_words),
                                 cull_pend_i.eq(cull_i)]
                    with m.If(cull_i < self.cull_words):
                        m.d.sync += cull_i.eq(cull_i + 1)
                    with m.Elif(~cull_pend):
                        m.next = "SETUP"
            with m.State("SETUP"):
                m.d.comb += load.setup.eq(1)
                m.next = "WAIT"
            with m.State("WAIT"):
                with m.If(~load.busy):
                    m.d.sync += self.done.eq(1)
                    m.next = "IDLE"
        # the load bus carries the word read in the previous cycle, registered here: the
        # ROM's block RAMs spread over the die, and their read multiplexer and the
        # whitening's XOR end at these flip-flops, not in the engine's tables (the bus
        # runs once a frame: a clock of latency costs nothing, and ``setup`` still comes a
        # clock after the last word). A slot the ROM does not hold is loaded as the empty
        # record (its words are 0 or -1)
        assert set(EMPTY_SLOT) <= {0, -1}
        empty_neg = Signal()
        m.d.comb += empty_neg.eq(functools.reduce(
            operator.or_, [pend_word == i for i, v in enumerate(EMPTY_SLOT) if v == -1]))
        m.d.sync += [load.en.eq(pend), load.cull_en.eq(cull_pend)]
        with m.If(pend):
            m.d.sync += [load.slot.eq(pend_slot), load.word.eq(pend_word)]
            with m.If(pend_real):
                m.d.sync += load.data.eq(rd_data)
            with m.Elif(empty_neg):
                m.d.sync += load.data.eq(-1)
            with m.Else():
                m.d.sync += load.data.eq(0)

        with m.If(cull_pend):
            m.d.sync += [load.cull_addr.eq(cull_pend_i), load.data.eq(rd_data)]

        # the triangle table for the shader, on the second read port; the word address is
        # registered here, by the ROM, and the word after it (COLOUR_READ_LATENCY)
        col = self.colours
        cap = self.triangle_capacity
        index = Mux(col.addr < cap, col.addr, 0)
        aux_addr = Signal.like(self._aux.addr)
        if self.dark_table is None:
            m.d.sync += aux_addr.eq(self.colour_table + index)
        else:
            m.d.sync += aux_addr.eq(Mux(col.dark, self.dark_table, self.colour_table) + index)
        aux_at = Signal.like(aux_addr)
        m.d.sync += aux_at.eq(aux_addr)
        # and the word is registered after the whitening's XOR (the shader's colour choice
        # starts from flip-flops, not from block RAMs across the die)
        m.d.comb += self._aux.addr.eq(aux_addr)
        m.d.sync += col.data.eq(self._aux.data ^ whitening_value(aux_at))
        return m
