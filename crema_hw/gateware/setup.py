"""The streaming engine's setup unit: the per-frame slot tables (eq. 1's edge terms and
eq. 2's numerators for the current eye), one slot after another, into block RAM."""

from types import SimpleNamespace

from amaranth import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..spec import SLOT_COORD_WORDS, SLOT_FOLD, SLOT_ID1, SLOT_ID2, SLOT_WORDS
from ..widths import Widths
from .mac import MAC
from .nano import LUT_RAM_DEPTH, setup_program
from .pipeline import delay_line
from .records import vec3

__all__ = ["SlotSetup", "meta_layout", "SLOT_STRIDE"]

#: Words per slot in the engine's vertex and edge-term memories (the slot record's 15
#: words, or the 15 edge-term components, rounded up to a power of two).
SLOT_STRIDE = 16
assert SLOT_WORDS <= SLOT_STRIDE


def meta_layout(widths):
    """The per-slot entry of the slot table besides the edge terms: what the hit rule and
    the pair choice need once per slot (twin: :func:`crema_hw.model.frame_setup`'s ``a``
    with the slot's ids and fold).

    Members
    -------
    a1, a2 : unsigned ``widths.a``, magnitudes of eq. 2's numerators
    a1_pos, a1_neg, a2_pos, a2_neg : their signs
    id1, id2 : unsigned ``widths.id``, triangle ids
    has1, has2 : the triangles exist (id >= 0)
    fold_pos, fold_neg : sign of the slot's fold
    """
    w = widths
    return data.StructLayout({
        "a1": unsigned(w.a), "a2": unsigned(w.a), "a1_pos": 1, "a1_neg": 1, "a2_pos": 1,
        "a2_neg": 1, "id1": unsigned(w.id), "id2": unsigned(w.id), "has1": 1, "has2": 1,
        "fold_pos": 1, "fold_neg": 1,
    })


class SlotSetup(wiring.Component):
    """Per-frame setup of every slot of the streaming engine on one :class:`MAC`.

    For each slot in turn: read its record from the vertex memory, form ``X' = X - P``,
    run :func:`~crema_hw.gateware.nano.setup_program` (the five edge terms
    ``E_XY = X' x Y'`` of eq. 1 and the numerators ``a1 = E_AB . C'``, ``a2 = E_BD . C'``
    of eq. 2, the same program as a nano processor's), and write the fifteen edge-term
    components and the slot's :func:`meta_layout` entry into the slot tables.
    :attr:`cycles_per_slot` clocks per slot.

    Golden twin: :func:`crema_hw.model.frame_setup`.

    Members
    -------
    start : In(1)
        Begin the setup of all slots for ``eye``.
    busy : Out(1)
    eye : In(vec3(signed(widths.coord)))
    vert_addr : Out, vert_data : In
        Read port of the vertex memory (synchronous, one clock).
    e_addr, e_data, e_en : Out
        Write port of the edge-term table (``slot * SLOT_STRIDE + 3 k + c``).
    meta_addr, meta_data, meta_en : Out
        Write port of the slot metadata table.
    """


    def __init__(self, widths, n_slots, vert_width):
        if not isinstance(widths, Widths):
            raise TypeError("widths must be a crema_hw.widths.Widths")
        if n_slots < 1:
            raise ValueError(f"n_slots must be at least 1, not {n_slots!r}")
        self.widths = widths
        self.n_slots = n_slots
        w = widths
        depth = n_slots * SLOT_STRIDE
        super().__init__({
            "start": In(1), "busy": Out(1), "eye": In(vec3(signed(w.coord))),
            "vert_addr": Out(range(depth)), "vert_data": In(signed(vert_width)),
            "e_addr": Out(range(depth)), "e_data": Out(signed(w.e)), "e_en": Out(1),
            "meta_addr": Out(range(n_slots)), "meta_data": Out(meta_layout(w)),
            "meta_en": Out(1),
        })

    # the per-slot schedule: read 15 words (each in the setup's register two clocks
    # after its address), the 36 MAC steps, the MAC's latency, and the metadata write
    MAC_PIPELINE = 2
    READ_STEPS = SLOT_WORDS
    #: Clocks from a vertex word's address to its ``X - P`` in LUT RAM.
    READ_LATENCY = 2
    PROGRAM_START = SLOT_WORDS + READ_LATENCY
    #: Clocks from a program step's decode (from the step counter) to its operands' LUT
    #: RAM reads and the MAC: the decoded addresses and controls are registered, so the
    #: counter's decoder and the LUT RAMs' read path are in different clocks.
    ISSUE_LATENCY = 1

    mac_latency = MAC.latency_for(MAC_PIPELINE)

    #: Clocks per slot: reads, program, its issue register, the MAC's latency, the
    #: metadata write.
    cycles_per_slot = PROGRAM_START + len(setup_program()) + ISSUE_LATENCY + mac_latency + 1

    @classmethod
    def cycles_for(cls, n_slots):
        """Clocks from ``start`` until ``busy`` falls, for ``n_slots`` slots."""
        return n_slots * cls.cycles_per_slot + 1

    @property
    def setup_cycles(self):
        """Clocks from ``start`` until ``busy`` falls."""
        return self.cycles_for(self.n_slots)

    def elaborate(self, platform):
        m = Module()
        w = self.widths
        prog = setup_program()
        lat = self.mac_latency
        per_slot = self.cycles_per_slot
        mac = MAC(max(w.xp, w.e), w.xp, max(w.e, w.a_acc, w.e_prod), pipeline=self.MAC_PIPELINE)
        m.submodules.mac = mac

        run = Signal()
        slot = Signal(range(self.n_slots))
        step = Signal(range(per_slot))
        with m.If(self.start):
            m.d.sync += [run.eq(1), slot.eq(0), step.eq(0)]
        with m.Elif(run):
            with m.If(step == per_slot - 1):
                m.d.sync += step.eq(0)
                with m.If(slot == self.n_slots - 1):
                    m.d.sync += run.eq(0)
                with m.Else():
                    m.d.sync += slot.eq(slot + 1)
            with m.Else():
                m.d.sync += step.eq(step + 1)
        m.d.comb += self.busy.eq(run | self.start)

        # phase 1: the slot record, X' = X - P into LUT RAM, ids and fold into registers
        m.d.comb += self.vert_addr.eq(slot * SLOT_STRIDE + Mux(step < self.READ_STEPS, step, 0))
        # the word one clock after its address (the block RAM), then in registers up to
        # READ_LATENCY (the RAM's slow output stays off the subtractor's path)
        word_no = Signal(range(SLOT_STRIDE))
        reading = Signal()
        m.d.comb += [word_no.eq(step), reading.eq(run & (step < self.READ_STEPS))]
        rd_word = delay_line(m, word_no, self.READ_LATENCY, name="rd_word")[-1]
        rd_valid = delay_line(m, reading, self.READ_LATENCY, name="rd_valid")[-1]
        vert = delay_line(m, self.vert_data, self.READ_LATENCY - 1, name="vert")[-1]
        m.submodules.xp = xp_mem = Memory(shape=signed(w.xp), depth=LUT_RAM_DEPTH, init=[])
        xp_wr = xp_mem.write_port()
        xa_rd = xp_mem.read_port(domain="comb")
        xb_rd = xp_mem.read_port(domain="comb")
        eye_c = Signal(signed(w.coord))
        with m.Switch(rd_word):
            for n in range(SLOT_COORD_WORDS):
                with m.Case(n):
                    m.d.comb += eye_c.eq(self.eye[n % 3])
        m.d.comb += [xp_wr.addr.eq(rd_word), xp_wr.data.eq(vert - eye_c),
                     xp_wr.en.eq(rd_valid & (rd_word < SLOT_COORD_WORDS))]
        meta = Signal(meta_layout(w))
        with m.If(rd_valid):
            with m.Switch(rd_word):
                with m.Case(SLOT_ID1):
                    m.d.sync += [meta.id1.eq(vert), meta.has1.eq(vert >= 0)]
                with m.Case(SLOT_ID2):
                    m.d.sync += [meta.id2.eq(vert), meta.has2.eq(vert >= 0)]
                with m.Case(SLOT_FOLD):
                    m.d.sync += [meta.fold_pos.eq(vert > 0),
                                 meta.fold_neg.eq(vert < 0)]

        # phase 2: the setup program on the MAC; E is kept in LUT RAM for the a-products
        m.submodules.e = e_mem = Memory(shape=signed(w.e), depth=LUT_RAM_DEPTH, init=[])
        e_wr = e_mem.write_port()
        e_rd = e_mem.read_port(domain="comb")
        dest_codes = {None: 0}
        for op in prog:
            if op[4] is not None and op[4] not in dest_codes:
                dest_codes[op[4]] = len(dest_codes)
        # the step's operation decoded into registers (ISSUE_LATENCY), then issued: the
        # operands' LUT RAM reads and the MAC's controls the next clock
        issue_dest = Signal(range(len(dest_codes)))
        iss = SimpleNamespace(
            a_is_e=Signal(name="iss_a_is_e"), e_addr=Signal.like(e_rd.addr, name="iss_e_addr"),
            xa_addr=Signal.like(xa_rd.addr, name="iss_xa_addr"),
            xb_addr=Signal.like(xb_rd.addr, name="iss_xb_addr"),
            base=Signal.like(mac.base, name="iss_base"), sub=Signal(name="iss_sub"),
            valid=Signal(name="iss_valid"), dest=Signal.like(issue_dest, name="iss_dest"))
        m.d.sync += [iss.valid.eq(0), iss.dest.eq(0)]
        with m.If(run):
            with m.Switch(step):
                for n, (aop, bop, base, sub, dest) in enumerate(prog):
                    with m.Case(self.PROGRAM_START + n):
                        if aop[0] == "e":
                            m.d.sync += [iss.a_is_e.eq(1), iss.e_addr.eq(3 * aop[1] + aop[2])]
                        else:
                            m.d.sync += [iss.a_is_e.eq(0), iss.xa_addr.eq(3 * aop[1] + aop[2])]
                        m.d.sync += [iss.xb_addr.eq(3 * bop[1] + bop[2]), iss.base.eq(base),
                                     iss.sub.eq(sub), iss.valid.eq(1),
                                     iss.dest.eq(dest_codes[dest])]
        m.d.comb += [e_rd.addr.eq(iss.e_addr), xa_rd.addr.eq(iss.xa_addr),
                     xb_rd.addr.eq(iss.xb_addr), mac.base.eq(iss.base), mac.sub.eq(iss.sub),
                     mac.valid.eq(iss.valid),
                     mac.a.eq(Mux(iss.a_is_e, e_rd.data, xa_rd.data)), mac.b.eq(xb_rd.data)]
        dests = delay_line(m, iss.dest, lat, name="dest")
        res = mac.acc
        m.d.comb += [e_wr.data.eq(res), self.e_data.eq(res)]
        with m.Switch(dests[-1]):
            for dest, code in dest_codes.items():
                if dest is None:
                    continue
                with m.Case(code):
                    if dest[0] == "e":
                        k, c = dest[1], dest[2]
                        m.d.comb += [e_wr.addr.eq(3 * k + c), e_wr.en.eq(1),
                                     self.e_addr.eq(slot * SLOT_STRIDE + 3 * k + c),
                                     self.e_en.eq(1)]
                    else:
                        n = dest[1]
                        mag, pos, neg = ((meta.a1, meta.a1_pos, meta.a1_neg) if n == 0 else
                                         (meta.a2, meta.a2_pos, meta.a2_neg))
                        m.d.sync += [mag.eq(Mux(res < 0, -res, res)), pos.eq(res > 0),
                                     neg.eq(res < 0)]
        m.d.comb += [self.meta_addr.eq(slot), self.meta_data.eq(meta),
                     self.meta_en.eq(run & (step == per_slot - 1))]
        return m
