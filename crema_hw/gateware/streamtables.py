"""The streaming engine's memories, each a component with its own ports: the cull table
(which clusters a tile streams) and the slot tables (the vertices as loaded, and the
per-frame edge terms and metadata the setup computes from them, for the eye and, with
shadows, for the light)."""

from amaranth import Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .banks import BankedMemory
from .records import vec3
from .setup import SLOT_STRIDE, SlotSetup, meta_layout
from .streamtiming import E4_STRIDE, E_COLUMN_STRIDE
from .unitbus import clocks_per_slot

__all__ = ["CullTable", "SlotTables"]


class CullTable(wiring.Component):
    """The cull memory: one row of ``n_clusters`` bits per tile (and, with shadows, per
    cluster: which clusters can shadow a point of it), cluster ``c`` in bit ``c``.

    Its initial rows are the design's; the load bus may overwrite them, a row of
    ``row_words`` 32-bit words at a time (the ROM's order: word 0 first, cluster 0 in bit 0
    of a row's first word), the row written when its last word arrives.

    Parameters
    ----------
    rows : list of int
        The initial rows.
    n_clusters, row_words : int

    Members
    -------
    cull_en : In(1), cull_addr : In(range(words)), data : In(signed(32))
        A cull word from the load bus (``cull_addr`` 0 starts the table).
    addr : In(range(len(rows)))
        The row to read.
    row : Out(n_clusters)
        The row at ``addr`` :data:`~crema_hw.gateware.streamtiming.CULL_LATENCY` clocks
        earlier: the block RAM's read and a register behind it.
    """

    def __init__(self, rows, n_clusters, row_words):
        if row_words != -(-n_clusters // 32):
            raise ValueError(f"{n_clusters} clusters take {-(-n_clusters // 32)} words a "
                             f"row, not {row_words}")
        self.rows = list(rows)
        self.n_clusters = n_clusters
        self.row_words = row_words
        super().__init__({
            "cull_en": In(1), "cull_addr": In(range(max(2, len(self.rows) * row_words))),
            "data": In(signed(32)),
            "addr": In(range(len(self.rows))), "row": Out(n_clusters),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.cull = cull = Memory(shape=self.n_clusters, depth=len(self.rows),
                                          init=self.rows)
        c_rd = cull.read_port()
        c_wr = cull.write_port()
        m.d.comb += c_rd.addr.eq(self.addr)
        m.d.sync += self.row.eq(c_rd.data)
        wpr = self.row_words
        low = [Signal(32, name=f"cull_low{k}") for k in range(wpr - 1)]
        part = Signal(range(wpr))
        row = Signal.like(c_wr.addr)
        with m.If(self.cull_en):
            first = self.cull_addr == 0
            p = Mux(first, 0, part)
            r = Mux(first, 0, row)
            for k in range(wpr - 1):
                with m.If(p == k):
                    m.d.sync += low[k].eq(self.data)
            with m.If(p == wpr - 1):
                m.d.comb += [c_wr.en.eq(1), c_wr.addr.eq(r),
                             c_wr.data.eq(Cat(*low, self.data))]
                m.d.sync += [part.eq(0), row.eq(r + 1)]
            with m.Else():
                m.d.sync += [part.eq(p + 1), row.eq(r)]
        return m


class SlotTables(wiring.Component):
    """The slot records as loaded (a vertex memory, ``slot * 16 + word``) and the tables the
    per-frame setup (:class:`SlotSetup`) computes from them: every slot's edge terms (eq. 1)
    and metadata (eq. 2's numerators, ids, folds), for the eye and then, with ``tables`` 2,
    for the light in a second half. The tables are banked block RAM read through
    registered multiplexers (:data:`~crema_hw.gateware.streamtiming.TABLE_LATENCY`).

    With one MAC a unit the edge terms are one column, ``slot * 16 + 3 k + c``; with three
    or four, one column per component (edge ``k`` of a slot at ``slot * 8 + k``), and with
    four edge 4 also in a fourth column (component ``c`` at ``slot * 4 + c``), so that a
    read gives what the units' MACs take in one clock.

    Parameters
    ----------
    widths : Widths
        The units' datapath widths (:func:`~crema_hw.gateware.unitbus.unit_widths`).
    n_slots, tables : int
    vert_width : int
        The vertex memory's word.
    macs : int
        MACs a ray unit (1, 3 or 4).

    Members
    -------
    en, slot, word, data : In
        A slot word from the load bus.
    setup : In(1), eye, light : In(vec3(signed(coord)))
        Start the setup for the eye (then, with two tables, the light).
    busy : Out(1)
        The setup runs (or is about to).
    rd_slot : In(range(tables * n_slots)), rd_step : In(range(clocks a slot))
        Edge-term read: the slot (the light's at ``n_slots`` on) and its word (one MAC:
        ``3 k + c``; three or four: the edge, or with four the slot's clock).
    e : Out, e4 : Out (four MACs)
        The words read, :data:`~crema_hw.gateware.streamtiming.TABLE_LATENCY` clocks later.
    meta_addr : In(range(tables * n_slots)), meta : Out(meta_layout)
        Metadata read, as the edge terms.
    """

    def __init__(self, widths, n_slots, *, tables=1, vert_width, macs=1):
        if tables not in (1, 2):
            raise ValueError(f"tables must be 1 (the eye's) or 2 (and the light's), not "
                             f"{tables!r}")
        if macs != 1 and tables != 1:
            raise ValueError(f"units of {macs} MACs cast no shadows: one pair of tables")
        self.widths = widths
        self.n_slots = n_slots
        self.tables = tables
        self.vert_width = vert_width
        self.macs = macs
        e = signed(widths.e)
        super().__init__({
            "en": In(1), "slot": In(range(max(2, n_slots))), "word": In(range(SLOT_STRIDE)),
            "data": In(signed(32)), "setup": In(1),
            "eye": In(vec3(signed(widths.coord))), "light": In(vec3(signed(widths.coord))),
            "busy": Out(1),
            "rd_slot": In(range(tables * n_slots)), "rd_step": In(range(clocks_per_slot(macs))),
            "e": Out(e if macs == 1 else vec3(e)), **({"e4": Out(e)} if macs == 4 else {}),
            "meta_addr": In(range(tables * n_slots)), "meta": Out(meta_layout(widths)),
        })

    @property
    def setup_cycles(self):
        """Clocks of the per-frame setup: :attr:`SlotSetup.setup_cycles` per table, and one
        clock between the eye's and the light's."""
        return self.tables * SlotSetup.cycles_for(self.n_slots) + (self.tables - 1)

    def elaborate(self, platform):
        m = Module()
        uw, S, T = self.widths, self.n_slots, self.tables
        m.submodules.vert = vert = Memory(shape=signed(self.vert_width),
                                          depth=S * SLOT_STRIDE, init=[])
        v_wr = vert.write_port()
        v_rd = vert.read_port()
        # the setup's last write lands WRITE_LATENCY clocks after it, long before a tile's
        # first read (a swap with rays, MASK, LATCH and PICK come after ``busy`` falls)
        if self.macs == 1:
            m.submodules.etab = etab = BankedMemory(signed(uw.e), T * S * SLOT_STRIDE)
            e_wr = etab.write
        else:
            cols = []
            for c in range(3):
                mem = BankedMemory(signed(uw.e), S * E_COLUMN_STRIDE)
                m.submodules[f"etab{c}"] = mem
                cols.append(mem)
            if self.macs == 4:
                m.submodules.etab4 = e4_col = BankedMemory(signed(uw.e), S * E4_STRIDE)
        m.submodules.mtab = mtab = BankedMemory(meta_layout(uw), T * S)
        mt_wr = mtab.write
        mt_rd = mtab.read[0]

        # the load: slot words into the vertex memory, registered
        ld_en = Signal()
        ld_addr = Signal.like(v_wr.addr)
        ld_data = Signal.like(v_wr.data)
        m.d.sync += [ld_en.eq(self.en), ld_addr.eq(self.slot * SLOT_STRIDE + self.word),
                     ld_data.eq(self.data)]
        m.d.comb += [v_wr.en.eq(ld_en), v_wr.addr.eq(ld_addr), v_wr.data.eq(ld_data)]

        # the setup: the eye's tables, then (two tables) the light's in the second half
        m.submodules.setup = su = SlotSetup(uw, S, self.vert_width)
        half = Signal()
        second = Signal()
        start2 = Signal()       # registered: su.busy already depends on su.start
        if T == 2:
            m.d.sync += start2.eq(second & ~su.busy & ~self.setup & ~start2)
            with m.If(self.setup):
                m.d.sync += [half.eq(0), second.eq(1)]
            with m.Elif(start2):
                m.d.sync += [half.eq(1), second.eq(0)]
        if self.macs == 1:
            m.d.comb += [e_wr.addr.eq(su.e_addr + Mux(half, S * SLOT_STRIDE, 0)),
                         e_wr.data.eq(su.e_data), e_wr.en.eq(su.e_en)]
        else:
            # the setup's address slot * 16 + 3 k + c: column c, slot * 8 + k
            assert SLOT_STRIDE == 16 and E_COLUMN_STRIDE == 8
            e_k = Signal(3)
            e_c = Signal(2)
            with m.Switch(su.e_addr[:4]):
                for kk in range(5):
                    for cc in range(3):
                        with m.Case(3 * kk + cc):
                            m.d.comb += [e_k.eq(kk), e_c.eq(cc)]
            for c in range(3):
                m.d.comb += [cols[c].write.addr.eq(Cat(e_k, su.e_addr[4:])),
                             cols[c].write.data.eq(su.e_data),
                             cols[c].write.en.eq(su.e_en & (e_c == c))]
            if self.macs == 4:
                assert E4_STRIDE == 4
                m.d.comb += [e4_col.write.addr.eq(Cat(e_c, su.e_addr[4:])),
                             e4_col.write.data.eq(su.e_data),
                             e4_col.write.en.eq(su.e_en & (e_k == 4))]
        m.d.comb += [su.start.eq(self.setup | start2),
                     su.eye.eq(Mux(half | start2, self.light, self.eye)),
                     v_rd.addr.eq(su.vert_addr), su.vert_data.eq(v_rd.data),
                     mt_wr.addr.eq(su.meta_addr + Mux(half, S, 0)),
                     mt_wr.data.eq(su.meta_data), mt_wr.en.eq(su.meta_en),
                     self.busy.eq(su.busy | self.setup | second)]

        # the reads
        if self.macs == 1:
            m.d.comb += [etab.read[0].addr.eq(self.rd_slot * SLOT_STRIDE + self.rd_step),
                         self.e.eq(etab.read[0].data)]
        else:
            # the edge: 0..4 (0..3 with four MACs, a bit narrower)
            edge_addr = self.rd_step if self.macs == 3 else Cat(self.rd_step, Const(0, 1))
            for col in cols:
                m.d.comb += col.read[0].addr.eq(Cat(edge_addr, self.rd_slot))
            m.d.comb += self.e.eq(Cat(*[col.read[0].data for col in cols]))
            if self.macs == 4:
                m.d.comb += [e4_col.read[0].addr.eq(Cat(edge_addr[:2], self.rd_slot)),
                             self.e4.eq(e4_col.read[0].data)]
        m.d.comb += [mt_rd.addr.eq(self.meta_addr), self.meta.eq(mt_rd.data)]
        return m
