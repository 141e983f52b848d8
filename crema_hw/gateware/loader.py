"""Scene ROM in block RAM and the loader that feeds the nano-processor grid."""

from amaranth import Module, Signal, signed, unsigned, Mux
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..rom import HEADER_FIELDS, HEADER_WORDS, SLOT_WORDS
from .records import vec3

__all__ = ["SceneLoader", "header_index"]


#: Header fields the loader copies to its outputs: (ROM field, output, component or word).
CAMERA_FIELDS = ([(f"eye_{a}", "eye", i) for i, a in enumerate("xyz")]
                 + [(f"{v}_{a}", v, i) for v in ("d0", "du", "dv") for i, a in enumerate("xyz")]
                 + [("shading", "shading", None), ("background", "background", None),
                    ("depth_m_lo", "depth_m", 0), ("depth_m_hi", "depth_m", 1),
                    ("depth_o_lo", "depth_o", 0), ("depth_o_hi", "depth_o", 1),
                    ("depth_g", "depth_g", None)])


def header_index(name):
    """Word index of a header field in the scene ROM."""
    for i, (n, _) in enumerate(HEADER_FIELDS):
        if n == name:
            return i
    raise KeyError(name)


class SceneLoader(wiring.Component):
    """Holds the scene ROM image (``crema_hw.rom``) in block RAM and loads the grid.

    On ``start`` it reads the camera from the header (eye, D0, DU, DV), streams every slot
    record onto the grid's load bus, pulses the grid's ``setup`` and waits for it, then
    raises ``done``. ``eye_offset`` moves the eye from the ROM's position (camera control):
    changing it and pulsing ``start`` again re-runs setup. The ROM's contents can be
    replaced in a finished bitstream (``python -m tools.rom --swap``).

    Parameters
    ----------
    words : list of int
        The ROM image, 32-bit words (``crema_hw.rom.encode``).
    n_slots : int
        Slots the grid has (the ROM may hold fewer; the rest are loaded as empty).
    coord_width : int
        Width of the eye on the grid.

    Members
    -------
    start : In(1)
    eye_offset : In(vec3(signed(coord_width)))
    done : Out(1)
    eye : Out(vec3(signed(coord_width)))
    d0, du, dv : Out(vec3(signed(32)))
    load_en, load_slot, load_word, load_data : Out
        To the grid.
    setup : Out(1)
    grid_busy : In(1)
    """

    def __init__(self, words, n_slots, coord_width):
        self.words = list(words)
        self.n_slots = n_slots
        self.coord_width = coord_width
        self.depth = len(self.words)
        self.rom = Memory(shape=32, depth=self.depth, init=self.words)
        self._rd = self.rom.read_port()
        #: A second read port of the ROM for the shader's triangle table.
        self.aux = self.rom.read_port()
        super().__init__({
            "start": In(1), "eye_offset": In(vec3(signed(coord_width))), "done": Out(1),
            "eye": Out(vec3(signed(coord_width))),
            "d0": Out(vec3(signed(32))), "du": Out(vec3(signed(32))),
            "dv": Out(vec3(signed(32))),
            "load_en": Out(1), "load_slot": Out(range(max(2, n_slots))),
            "load_word": Out(range(SLOT_WORDS)), "load_data": Out(signed(32)),
            "setup": Out(1), "grid_busy": In(1),
            "shading": Out(1), "background": Out(16), "depth_m": Out(64),
            "depth_o": Out(64), "depth_g": Out(6),
        })

    @property
    def load_cycles(self):
        """Cycles from ``start`` to the grid's ``setup`` pulse: the slot count, the camera
        and shading fields, one cycle per slot word, and two to finish the last read."""
        return 2 + len(CAMERA_FIELDS) + self.n_slots * SLOT_WORDS + 2

    def elaborate(self, platform):
        m = Module()
        m.submodules.rom = self.rom
        rd = self._rd
        rom_slots = Signal(32)
        cam_fields = CAMERA_FIELDS
        eye_rom = [Signal(signed(32), name=f"eye_rom{c}") for c in range(3)]
        for c in range(3):
            m.d.comb += self.eye[c].eq(eye_rom[c] + self.eye_offset[c])
        idx = Signal(range(len(cam_fields) + 2))
        slot = Signal(range(self.n_slots + 1))
        word = Signal(range(SLOT_WORDS))
        addr = Signal(range(HEADER_WORDS + (self.n_slots + 1) * SLOT_WORDS))
        pend = Signal()         # a read issued last cycle: its data is on rd.data now
        pend_slot = Signal.like(slot)
        pend_word = Signal.like(word)
        pend_real = Signal()    # the slot exists in the ROM (else: load an empty slot)
        with m.FSM():
            with m.State("IDLE"):
                with m.If(self.start):
                    m.d.sync += [idx.eq(0), self.done.eq(0)]
                    m.d.comb += rd.addr.eq(header_index("n_slots"))
                    m.next = "COUNT"
            with m.State("COUNT"):
                m.d.sync += rom_slots.eq(rd.data)
                m.d.comb += rd.addr.eq(header_index(cam_fields[0][0]))
                m.next = "CAMERA"
            with m.State("CAMERA"):
                # rd.data holds field idx; issue the read of field idx+1
                with m.Switch(idx):
                    for i, (field, target, c) in enumerate(cam_fields):
                        with m.Case(i):
                            if target == "eye":
                                m.d.sync += eye_rom[c].eq(rd.data)
                            elif c is None:
                                m.d.sync += getattr(self, target).eq(rd.data)
                            elif target in ("depth_m", "depth_o"):
                                m.d.sync += getattr(self, target)[32 * c:32 * c + 32].eq(rd.data)
                            else:
                                m.d.sync += getattr(self, target)[c].eq(rd.data)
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
                    m.next = "SETUP"
            with m.State("SETUP"):
                m.d.comb += self.setup.eq(1)
                m.next = "WAIT"
            with m.State("WAIT"):
                with m.If(~self.grid_busy):
                    m.d.sync += self.done.eq(1)
                    m.next = "IDLE"
        # the load bus carries the word read in the previous cycle
        empty = Signal(signed(32))
        m.d.comb += empty.eq(-1)
        with m.If(pend):
            m.d.comb += [self.load_en.eq(1), self.load_slot.eq(pend_slot),
                         self.load_word.eq(pend_word)]
            with m.If(pend_real):
                m.d.comb += self.load_data.eq(rd.data)
            with m.Elif((pend_word == 12) | (pend_word == 13)):
                m.d.comb += self.load_data.eq(-1)       # no triangle
            with m.Else():
                m.d.comb += self.load_data.eq(0)
        return m
