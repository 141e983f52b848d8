"""The streaming geometry engine: ray units that hold their rays still while the per-frame
slot tables stream past from block RAM; its triangle count is bounded by block RAM, not by
logic."""

import numpy as np
from amaranth import Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..rom import cull_table_rows
from ..spec import SLOT_ID1, SLOT_ID2, QueueTiming
from ..widths import GridConfig
from .banks import READ_LATENCY as TABLE_LATENCY
from .banks import BankedMemory
from .pipeline import delay_line
from .fanout import fan_in_any, fan_in_depth, fan_out, fan_out_depth
from .rayunit import (CLOCKS_PER_SLOT, HIT_QUEUE_DEPTH, META_DELAY, PREP_STEPS, RayUnit,
                      bus_layout, clocks_per_slot, unit_widths)
from .records import SceneLoadSignature, hit_stream, ray_stream, vec3
from .setup import SLOT_STRIDE, SlotSetup, meta_layout

__all__ = ["StreamEngine", "MAX_CLUSTERS", "TABLE_LATENCY", "SOURCE_STAGES", "CULL_LATENCY",
           "E_COLUMN_STRIDE", "E4_STRIDE", "bus_depth", "tile_clocks", "gather_clocks", "engine_drain",
           "queue_drain", "queue_inflight", "queue_timing"]

#: Words per slot in each edge-term column of a three- or four-MAC engine (edge ``k`` at
#: ``slot * 8 + k``; five used).
E_COLUMN_STRIDE = 8

#: Words per slot in a four-MAC engine's fourth column: edge 4's component ``c`` at
#: ``slot * 4 + c`` (three used), read beside edge ``c``'s three components.
E4_STRIDE = 4

#: Clusters a cull-table row names at most (four 32-bit ROM words).
MAX_CLUSTERS = 128

#: Register stages between the stream's control and the bus's fan-out tree: the source
#: word is registered beside the control, so that the control's decisions (the swap, the
#: ray handshake) do not cross the die to the tree's first stage in the same clock.
SOURCE_STAGES = 1

#: Clocks from a cull-table address to its row: the block RAM read and a register behind
#: the memory's read multiplexer (the row then feeds ``pending`` from a flip-flop).
CULL_LATENCY = 2


def bus_depth(units, branching=4):
    """Register stages from the stream's source to every unit: :data:`SOURCE_STAGES` and
    the fan-out tree's (:func:`fan_out_depth`). Every bus signal (words, rays, swaps)
    takes the same path, so it changes no spacing the units see; it lengthens only the
    loop back from the units (:func:`gather_clocks`)."""
    return SOURCE_STAGES + fan_out_depth(units, branching)


def engine_drain(widths, shadow=None):
    """Clocks from the issue of a tile's last edge-term word until its swap (or latch):
    the word's way to the source (:data:`TABLE_LATENCY`, one clock of it counted in the
    unit's own drain) and the unit's drain (:meth:`RayUnit.drain_for`)."""
    return TABLE_LATENCY - 1 + RayUnit.drain_for(widths, shadow)


def queue_drain(widths, units, branching=4, macs=3):
    """(three or four MACs) Clocks after the clock following a tile's last word issue until its
    swap may go, when no unit is ``busy``: the word's read (:data:`TABLE_LATENCY`) and its
    way to the units (:func:`bus_depth`), the candidate (:meth:`RayUnit.candidate_delay`),
    its entry in the queue, and the units' ``busy`` back through the fan-in tree
    (:func:`fan_in_depth`). A swap then finds every compare of the tile done."""
    return (TABLE_LATENCY + bus_depth(units, branching)
            + RayUnit.candidate_delay(widths, None, macs) + 1 + fan_in_depth(units, branching))


def queue_inflight(widths, units, branching=4, macs=3):
    """(three or four MACs) Candidates that can still reach a unit's queue after it first holds
    ``hold_level`` entries: every slot started from the one whose candidate is just beyond
    the queue to the last the source starts before it sees ``hold`` (a slot's words, their
    read and way, the candidate, its entry; ``hold`` back through the fan-in tree), one a
    slot at most, slots at least :func:`clocks_per_slot` apart."""
    entry = _candidate_reach(widths, units, branching, macs) + 1
    return -(-(entry + fan_in_depth(units, branching)) // clocks_per_slot(macs))


def _candidate_reach(widths, units, branching, macs):
    """(three or four MACs) Clocks from a slot's first word issue to its candidate record: the
    slot's words, their read (:data:`TABLE_LATENCY`) and way to the units
    (:func:`bus_depth`), the candidate (:meth:`RayUnit.candidate_delay`)."""
    return (clocks_per_slot(macs) - 1 + TABLE_LATENCY + bus_depth(units, branching)
            + RayUnit.candidate_delay(widths, None, macs))


def queue_timing(widths, units, cluster, branching=4, macs=3):
    """(three or four MACs) The clocks the golden twin of the queues needs
    (:class:`crema_hw.spec.QueueTiming`) for an engine of these widths, units and clusters,
    without building it: a slot's clocks, a candidate's way from its slot's first word
    (the words, their read and way to the units, the candidate), the fan-in trees' stages,
    the hold level (the queue's depth less :func:`queue_inflight`), the compare's clocks
    and :func:`queue_drain`."""
    if macs == 1:
        raise ValueError("a one-MAC engine has no hit queues")
    return QueueTiming(
        clocks_per_slot=clocks_per_slot(macs), cluster=cluster,
        reach=_candidate_reach(widths, units, branching, macs),
        gather=fan_in_depth(units, branching),
        hold_level=HIT_QUEUE_DEPTH - queue_inflight(widths, units, branching, macs),
        compare=RayUnit.compare_latency(widths, macs),
        drain=queue_drain(widths, units, branching, macs))


def gather_clocks(units, branching=4):
    """Clocks from a tile's ``latch`` until its shadow mask is complete: the bus to the
    units (:func:`bus_depth`), the probe chain (one unit a clock), the cluster lookup of
    the hit triangle, the read of its shadow-table row (:data:`CULL_LATENCY`), and the OR
    into the mask."""
    return bus_depth(units, branching) + units + 1 + CULL_LATENCY + 1


def tile_clocks(widths, units, cluster, clusters, shadow=None, shadow_clusters=0,
                branching=4, macs=1):
    """Clocks of a tile whose cull row names ``clusters`` clusters, in stream order: the
    swap, the row's read (:data:`CULL_LATENCY`) and its latch, per cluster a pick and its slots' words, the drain, the swap; at least
    ``units + 1`` (the output chain and the next tile's rays). With shadows (``shadow``
    given) the primary pass's drain is followed by the latch, the six preparation steps
    and their settling, or the gathering of the tile's shadow mask where that is longer
    (:func:`gather_clocks`), and the shadow pass over the ``shadow_clusters`` clusters of
    that mask (none for a tile without a hit, or a frame without shadows).

    (The count with one MAC is two clocks more than a tile takes: the swap goes in the
    clock ``drain`` after the one following the last word, not two later.)

    With three or four MACs a unit (``macs=3`` or ``4``) a slot takes :func:`clocks_per_slot` clocks and the
    drain is :func:`queue_drain` (none for a tile without clusters, whose swap waits only
    for the output chain); the count is exact when no unit holds the stream and
    every compare is done by the end of the drain, and
    :func:`crema_hw.model.stream.queue_delay` adds the rest, clock for clock."""
    if macs != 1:
        # a tile without clusters: its PICK finds none, and the drain has long passed
        words = (clusters * (1 + cluster * clocks_per_slot(macs)) + queue_drain(
            widths, units, branching, macs)) if clusters else 1
        return max(1 + CULL_LATENCY + 1 + words, units + 1)
    drain = engine_drain(widths, shadow)
    body = 1 + CULL_LATENCY + 1 + clusters * (1 + cluster * CLOCKS_PER_SLOT) + 1 + drain + 1
    if shadow is not None:
        body += max(1 + PREP_STEPS + RayUnit.prep_settle(widths, shadow),
                    gather_clocks(units, branching))
        if shadow_clusters:
            body += shadow_clusters * (1 + cluster * CLOCKS_PER_SLOT) + drain
    return max(body, units + 1)


#: Bits per group of :func:`lowest_set` (its carry chains are at most this long).
LOWEST_GROUP = 16


def lowest_set(m, bits):
    """The lowest set bit of ``bits``: ``(one_hot, index)``, combinational, in log depth.

    In groups of :data:`LOWEST_GROUP` bits: each group's lowest bit isolated by a short
    carry chain (``g & ~(g - 1)``), the first non-empty group the same way over the groups'
    ``any`` bits, then each bit of the index an OR over the positions that have it (not a
    chain of one multiplexer per bit). One carry chain over the whole width did the same
    at 72 bits, but at 125 (the 4,000-triangle scene) yosys 0.70 stopped in ABC's
    reintegration (a failed width assertion); in groups it synthesises."""
    n = len(bits)
    groups = [bits[i:i + LOWEST_GROUP] for i in range(0, n, LOWEST_GROUP)]
    nonempty = Signal(len(groups), name="lowest_groups")
    m.d.comb += nonempty.eq(Cat(*[g.any() for g in groups]))
    first = Signal(len(groups), name="lowest_first")
    m.d.comb += first.eq(nonempty & ~(nonempty - 1))
    one_hot = Signal(n, name="lowest_one_hot")
    parts = []
    for k, g in enumerate(groups):
        local = Signal(len(g), name=f"lowest_in{k}")
        m.d.comb += local.eq(g & ~(g - 1))
        parts.append(local & first[k].replicate(len(g)))
    m.d.comb += one_hot.eq(Cat(*parts))
    index = Signal(range(max(2, n)), name="lowest_index")
    m.d.comb += index.eq(Cat(*[Cat(*[one_hot[i] for i in range(n) if i >> b & 1]).any()
                               for b in range(len(index))]))
    return one_hot, index


class StreamEngine(wiring.Component):
    """``units`` ray units and one slot-table stream: the outside of :class:`Grid` (scene
    load bus and per-frame setup, a ray stream in, a nearest-hit stream out in ray order).

    * **load**: the slot records go into a vertex memory (``slot * 16 + word``).
    * **setup** (``load.setup`` with ``load.eye``): a :class:`SlotSetup` computes every
      slot's edge terms and numerators for the eye into the slot tables, one slot per
      :attr:`SlotSetup.cycles_per_slot` clocks (``load.busy`` meanwhile).
    * **rays**: taken in tiles of ``units`` consecutive rays; ray ``j`` of a tile goes to
      unit ``j``. The tile number is the ray tag divided by ``units`` (tags are the pixel
      addresses), which selects the tile's row of the cull table.
    * **stream**: for the current tile, the clusters its cull-table row names, each
      ``cluster`` slots of fifteen edge-term words (one a clock) and the slot's metadata,
      reach every unit at once through a registered fan-out tree (:func:`fan_out`); no net
      drives more than a few flip-flops and there is no reduction tree.
    * **hits**: after the tile's last slot has drained, a swap puts every unit's nearest
      hit on the output chain (one result a clock, in ray order) and starts the next tile,
      whose rays were written meanwhile.

    Golden twin: :func:`crema_hw.model.stream.trace_stream` (with the cull table of
    :func:`crema_hw.model.stream.cull_masks`), equal to :func:`crema_hw.model.trace`.

    Parameters
    ----------
    config : GridConfig
        Slot count (a multiple of ``cluster``) and widths.
    units : int
        Ray units, a power of two (a tile's rays).
    cluster : int
        Slots per cluster of the cull table.
    masks : bool array (tiles, clusters) or None
        The cull table; None streams every cluster for every tile.
    tag_width : int
    shadow : ShadowWidths or None
        Cast shadows from ``load.light``: the setup fills a second pair of slot tables for
        the light, and every tile (while ``load.shadows`` is high) gets a shadow pass after
        its primary pass (:class:`RayUnit`); ``hits.payload.lit``.
    macs : int
        MACs per ray unit: 1 (a slot in fifteen clocks), 3 (in five) or 4 (in four; its
        compare in LUTs), 3 and 4 without shadows: each unit queues its hits for its compare and raises ``hold`` before its queue could
        overflow (:class:`RayUnit`); the source then starts no slot until every unit's
        ``hold`` is low, and a tile's swap waits until no unit is ``busy``.
    shadow_table : bool array (clusters, clusters) or None
        With shadows, which clusters can shadow a point of which
        (:func:`crema_hw.model.stream.shadow_table`); None: every cluster every point. Its
        rows follow the tiles' rows in the cull memory (and in the ROM). On ``latch`` the
        units' hit triangles come back on the probe chain; a triangle-to-cluster table
        (written as the slot records load) names their clusters, and the tile's shadow
        pass streams the union of those clusters' rows (none for a tile without a hit).

    Members
    -------
    load : In(SceneLoadSignature)
    rays : In(ray_stream(d, tag_width))
    hits : Out(hit_stream(a, b, id, tag_width))
    """

    def __init__(self, config, *, units, cluster, masks=None, tag_width=16, branching=4,
                 shadow=None, shadow_table=None, macs=1):
        if not isinstance(config, GridConfig):
            raise TypeError("config must be a crema_hw.widths.GridConfig")
        clocks_per_slot(macs)
        if macs != 1 and shadow is not None:
            raise ValueError(f"ray units with {macs} MACs cast no shadows (use one MAC)")
        self.macs = macs
        if units < 1 or units & (units - 1):
            raise ValueError(f"units must be a power of two, not {units!r}")
        if cluster < 1 or cluster & (cluster - 1):
            raise ValueError(f"cluster must be a power of two, not {cluster!r}")
        if config.n_slots % cluster:
            raise ValueError(f"{config.n_slots} slots are not a whole number of clusters of "
                             f"{cluster}")
        if tag_width < 1:
            raise ValueError("tag_width must be at least 1")
        self.config = config
        self.units = units
        self.cluster = cluster
        self.n_clusters = config.n_slots // cluster
        if masks is None:
            masks = np.ones((1, self.n_clusters), bool)
        masks = np.asarray(masks, bool)
        if masks.ndim != 2 or masks.shape[1] != self.n_clusters:
            raise ValueError(f"masks must have {self.n_clusters} columns, not shape "
                             f"{masks.shape}")
        if self.n_clusters > MAX_CLUSTERS:
            raise ValueError(f"{self.n_clusters} clusters; the cull table holds at most "
                             f"{MAX_CLUSTERS} (use larger clusters)")
        self.masks = masks
        self.tile_rows = masks.shape[0]
        table = None
        if shadow is not None:
            nc = self.n_clusters
            table = (np.ones((nc, nc), bool) if shadow_table is None
                     else np.asarray(shadow_table, bool))
            if table.shape != (nc, nc):
                raise ValueError(f"shadow_table must be {nc} x {nc}, not {table.shape}")
        elif shadow_table is not None:
            raise ValueError("shadow_table needs shadow widths")
        self.shadow_table = table
        self.row_words = -(-self.n_clusters // 32)
        self.cull_words = self.cull_rows * self.row_words
        self.tag_width = tag_width
        self.branching = branching
        self.shadow = shadow
        w = config.widths
        self._drain = (engine_drain(w, shadow) if macs == 1
                       else queue_drain(w, units, branching, macs))
        if macs != 1 and self.hold_level < 1:
            raise ValueError(f"{queue_inflight(w, units, branching, macs)} candidates may be on "
                             f"their way to a queue of {HIT_QUEUE_DEPTH}")
        super().__init__({
            "load": In(SceneLoadSignature(config.n_slots, w.coord, self.cull_words)),
            "rays": In(ray_stream(w.d, tag_width)),
            "hits": Out(hit_stream(w.a, w.b, w.id, tag_width)),
        })

    # ----------------------------------------------------------- derived facts
    @property
    def n_slots(self):
        return self.config.n_slots

    @property
    def cull_rows(self):
        """Rows of the cull memory: one per tile, then (shadows) one per cluster."""
        return cull_table_rows(self.tile_rows, self.n_clusters, self.shadow_table is not None)

    @property
    def gather_clocks(self):
        """Clocks from ``latch`` until the tile's shadow mask is complete."""
        return gather_clocks(self.units, self.branching)

    @property
    def clocks_per_slot(self):
        """Clocks a slot occupies the stream: its fifteen edge-term words (five with three
        MACs a unit, three components a word)."""
        return clocks_per_slot(self.macs)

    @property
    def queue_timing(self):
        """(three or four MACs) The clocks the golden twin of the queues needs
        (:func:`queue_timing`)."""
        return queue_timing(self.config.widths, self.units, self.cluster, self.branching,
                            self.macs)

    @property
    def hold_level(self):
        """(three or four MACs) Queue entries at which a unit holds the stream: the queue's depth
        less the candidates that may still arrive (:func:`queue_inflight`)."""
        return self.queue_timing.hold_level

    @property
    def bus_depth(self):
        """Register stages between the stream's source and every unit (:func:`bus_depth`)."""
        return bus_depth(self.units, self.branching)

    @property
    def drain(self):
        """Clocks from the issue of a tile's last slot word until its swap
        (:func:`engine_drain`; three or four MACs: :func:`queue_drain`, and no unit ``busy``)."""
        return self._drain

    @property
    def tables(self):
        """Pairs of slot tables: the eye's, and the light's with shadows."""
        return 1 if self.shadow is None else 2

    @property
    def setup_cycles(self):
        """Clocks of the per-frame setup (:attr:`SlotSetup.setup_cycles` per table, and one
        clock between the eye's and the light's)."""
        return self.tables * SlotSetup.cycles_for(self.n_slots) + (self.tables - 1)

    @property
    def vert_width(self):
        """Vertex memory word: a coordinate, an id (or -1) or a fold sign."""
        w = self.config.widths
        return max(w.coord, w.id + 1, 2)

    def tile_clocks(self, clusters, shadow_clusters=0):
        """Clocks of a tile whose cull row names ``clusters`` clusters and whose shadow
        mask ``shadow_clusters`` (:func:`tile_clocks`)."""
        return tile_clocks(self.config.widths, self.units, self.cluster, clusters,
                           self.shadow, shadow_clusters, self.branching, self.macs)

    def elaborate(self, platform):
        m = Module()
        w = self.config.widths
        U, C, S = self.units, self.cluster, self.n_slots
        load, rays, hits = self.load, self.rays, self.hits

        # ------------------------------------------------------- memories
        m.submodules.vert = vert = Memory(shape=signed(self.vert_width),
                                          depth=S * SLOT_STRIDE, init=[])
        v_wr = vert.write_port()
        v_rd = vert.read_port()
        uw = unit_widths(w, self.shadow)
        T = self.tables
        # the slot tables in banks, read through registered multiplexers (TABLE_LATENCY);
        # the setup's last write lands WRITE_LATENCY clocks after it, long before a tile's
        # first read (a swap with rays, MASK, LATCH and PICK come after ``busy`` falls)
        if self.macs == 1:
            m.submodules.etab = etab = BankedMemory(signed(uw.e), T * S * SLOT_STRIDE)
            e_wr = etab.write
            e_rd = etab.read[0]
        else:
            # three or four MACs: one column per component, edge k of a slot at slot * 8 +
            # k; four: edge 4 also in a fourth column, component c at slot * 4 + c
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
        table = self.masks if self.shadow_table is None else np.concatenate(
            [self.masks, self.shadow_table])
        rows = [sum(1 << int(c) for c in np.flatnonzero(row)) for row in table]
        m.submodules.cull = cull = Memory(shape=self.n_clusters, depth=len(rows), init=rows)
        c_rd = cull.read_port()
        c_wr = cull.write_port()
        # the cull table from the load bus (crema_hw.rom: rows of row_words words, cluster
        # 0 in bit 0 of a row's first word, word 0 first); a row is written when its last
        # word arrives
        wpr = self.row_words
        low = [Signal(32, name=f"cull_low{k}") for k in range(wpr - 1)]
        part = Signal(range(wpr))
        row = Signal.like(c_wr.addr)
        with m.If(load.cull_en):
            first = load.cull_addr == 0
            p = Mux(first, 0, part)
            r = Mux(first, 0, row)
            for k in range(wpr - 1):
                with m.If(p == k):
                    m.d.sync += low[k].eq(load.data)
            with m.If(p == wpr - 1):
                m.d.comb += [c_wr.en.eq(1), c_wr.addr.eq(r),
                             c_wr.data.eq(Cat(*low, load.data))]
                m.d.sync += [part.eq(0), row.eq(r + 1)]
            with m.Else():
                m.d.sync += [part.eq(p + 1), row.eq(r)]

        # ------------------------------------------------------- load and setup
        ld_en = Signal()
        ld_addr = Signal.like(v_wr.addr)
        ld_data = Signal.like(v_wr.data)
        m.d.sync += [ld_en.eq(load.en), ld_addr.eq(load.slot * SLOT_STRIDE + load.word),
                     ld_data.eq(load.data)]
        m.d.comb += [v_wr.en.eq(ld_en), v_wr.addr.eq(ld_addr), v_wr.data.eq(ld_data)]
        if self.shadow is not None:
            # which cluster holds each triangle, written as the slot records load (one
            # entry per id the id width can name, so every address is in range)
            m.submodules.t2c = t2c = Memory(shape=range(max(2, self.n_clusters)),
                                            depth=1 << w.id, init=[])
            t2c_wr = t2c.write_port()
            t2c_rd = t2c.read_port()
            cl_shift = C.bit_length() - 1
            m.d.comb += [t2c_wr.en.eq(load.en & ((load.word == SLOT_ID1) |
                                                 (load.word == SLOT_ID2)) & (load.data >= 0)),
                         t2c_wr.addr.eq(load.data), t2c_wr.data.eq(load.slot >> cl_shift)]
        m.submodules.setup = su = SlotSetup(uw, S, self.vert_width)
        # the eye's tables, then (shadows) the light's in the second half
        half = Signal()
        second = Signal()
        start2 = Signal()       # registered: su.busy already depends on su.start
        if self.shadow is not None:
            m.d.sync += start2.eq(second & ~su.busy & ~load.setup & ~start2)
            with m.If(load.setup):
                m.d.sync += [half.eq(0), second.eq(1)]
            with m.Elif(start2):
                m.d.sync += [half.eq(1), second.eq(0)]
        if self.macs == 1:
            e_conn = [e_wr.addr.eq(su.e_addr + Mux(half, S * SLOT_STRIDE, 0)),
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
            e_conn = []
        m.d.comb += [su.start.eq(load.setup | start2),
                     su.eye.eq(Mux(half | start2, load.light, load.eye)),
                     v_rd.addr.eq(su.vert_addr), su.vert_data.eq(v_rd.data),
                     *e_conn,
                     mt_wr.addr.eq(su.meta_addr + Mux(half, S, 0)),
                     mt_wr.data.eq(su.meta_data), mt_wr.en.eq(su.meta_en)]
        busy = Signal()
        m.d.comb += [busy.eq(su.busy | load.setup | second), load.busy.eq(busy)]

        # ------------------------------------------------------- the stream's source
        src = Signal(bus_layout(w, U, self.tag_width, self.shadow, self.macs))
        drain = self.drain
        nload = Signal(range(U + 1))       # rays written for the next tile
        ntile = Signal.like(c_rd.addr)
        ccount = Signal()                  # the current tile holds rays
        ctile = Signal.like(c_rd.addr)
        since_swap = Signal(range(U + 2), init=U + 1)
        since_word = Signal(range(drain + 2), init=drain + 1)
        pending = Signal(self.n_clusters)
        base = Signal(range(S))
        j = Signal(range(C))
        step = Signal(range(self.clocks_per_slot))
        k = Signal(range(5))
        c = Signal(range(3))
        issue = Signal()
        if self.macs != 1:
            edge = Signal(range(5))        # three or four MACs: the edge whose components issue
        swap = Signal()
        light_pass = Signal()              # the light's tables stream (shadow pass)
        latch = Signal()
        prep = Signal()
        pstep = Signal(range(PREP_STEPS))
        prep_settle = RayUnit.prep_settle(self.config.widths, self.shadow)
        settle = Signal(range(prep_settle + 1))
        gather = Signal(range(self.gather_clocks + 1))
        shift = (U - 1).bit_length()
        m.d.comb += c_rd.addr.eq(ctile)
        c_row = Signal.like(c_rd.data)     # the row, CULL_LATENCY clocks after its address
        m.d.sync += c_row.eq(c_rd.data)
        lowest, low = lowest_set(m, pending)

        with m.If(since_swap <= U):
            m.d.sync += since_swap.eq(since_swap + 1)
        with m.If(issue):
            m.d.sync += since_word.eq(0)
        with m.Elif(since_word <= drain):
            m.d.sync += since_word.eq(since_word + 1)

        # rays into the next tile's registers (never in a swap's clock)
        m.d.comb += rays.ready.eq((nload < U) & ~swap & ~busy)
        with m.If(rays.valid & rays.ready):
            m.d.comb += [src.ray_we.eq(1), src.ray_unit.eq(nload), src.ray_d.eq(rays.payload.d),
                         src.ray_tag.eq(rays.payload.tag)]
            m.d.sync += nload.eq(nload + 1)
            with m.If(nload == 0):
                tile = rays.payload.tag >> shift
                m.d.sync += ntile.eq(Mux(tile < self.tile_rows, tile, 0)
                                     if self.tile_rows > 1 else 0)

        can_swap = (since_swap >= U) & (since_word >= drain) & ((nload == U) | (nload == 0)) \
            & (ccount | (nload != 0)) & ~busy
        if self.macs != 1:
            # three or four MACs: the units' queues, gathered (fan_in_any): ``hold`` stops the
            # stream before its next slot, ``busy`` keeps the swap waiting
            units_hold = [Signal(name=f"unit{i}_hold") for i in range(U)]
            units_busy = [Signal(name=f"unit{i}_busy") for i in range(U)]
            hold = fan_in_any(m, units_hold, branching=self.branching, name="hold")
            units_active = fan_in_any(m, units_busy, branching=self.branching, name="active")
            can_swap = can_swap & ~units_active
        with m.FSM(name="stream"):
            with m.State("IDLE"):
                with m.If(can_swap):
                    m.d.comb += swap.eq(1)
                    m.d.sync += [ccount.eq(nload != 0), ctile.eq(ntile), nload.eq(0),
                                 since_swap.eq(0), light_pass.eq(0)]
                    with m.If(nload != 0):
                        m.next = "MASK"
            with m.State("MASK"):          # the cull row is read at ctile
                m.next = "ROW"
            with m.State("ROW"):           # ... and registered
                m.next = "LATCH"
            with m.State("LATCH"):
                m.d.sync += pending.eq(c_row)
                m.next = "PICK"
            with m.State("PICK"):
                with m.If(pending == 0):
                    m.next = "SDRAIN" if self.shadow is not None else "IDLE"
                    if self.shadow is not None:
                        with m.If(light_pass):
                            m.next = "IDLE"
                with m.Else():
                    m.d.sync += [pending.eq(pending & ~lowest),
                                 base.eq(low << (C.bit_length() - 1)),
                                 j.eq(0), step.eq(0), k.eq(0), c.eq(0)]
                    m.next = "STREAM"
            with m.State("STREAM"):
                if self.macs == 1:
                    m.d.comb += issue.eq(1)
                    m.d.sync += step.eq(step + 1)
                    with m.If(c == 2):
                        m.d.sync += [c.eq(0), k.eq(k + 1)]
                    with m.Else():
                        m.d.sync += c.eq(c + 1)
                    with m.If(step == CLOCKS_PER_SLOT - 1):
                        m.d.sync += [step.eq(0), k.eq(0), c.eq(0), j.eq(j + 1)]
                        with m.If(j == C - 1):
                            m.next = "PICK"
                else:
                    # edge ``step`` of the slot, its three components a word; a slot starts
                    # only while no unit holds the stream
                    with m.If((step != 0) | ~hold):
                        m.d.comb += [issue.eq(1), edge.eq(step)]
                        m.d.sync += step.eq(step + 1)
                        with m.If(step == self.clocks_per_slot - 1):
                            m.d.sync += [step.eq(0), j.eq(j + 1)]
                            with m.If(j == C - 1):
                                m.next = "PICK"
            if self.shadow is not None:
                with m.State("SDRAIN"):    # the primary pass's last decision
                    with m.If(since_word >= drain):
                        m.d.comb += latch.eq(1)
                        m.d.sync += [pstep.eq(0), gather.eq(0)]
                        m.next = "PREP"
                with m.State("PREP"):      # Ds = a D + b (P - L), two steps a component
                    m.d.comb += prep.eq(1)
                    m.d.sync += pstep.eq(pstep + 1)
                    with m.If(pstep == PREP_STEPS - 1):
                        m.d.sync += settle.eq(0)
                        m.next = "SETTLE"
                with m.State("SETTLE"):    # Ds settles; the shadow mask gathers
                    with m.If(settle < prep_settle - 1):
                        m.d.sync += settle.eq(settle + 1)
                    with m.If((settle >= prep_settle - 1)
                              & (gather >= self.gather_clocks - 2)):
                        with m.If(load.shadows):
                            m.d.sync += light_pass.eq(1)
                            m.next = "PICK"
                        with m.Else():
                            m.next = "IDLE"
        # ``since_word`` is reset by the last word, so IDLE's swap waits for the drain
        if self.shadow is not None:
            with m.If(gather < self.gather_clocks):
                m.d.sync += gather.eq(gather + 1)

        # edge-term words: issued this clock, at the source TABLE_LATENCY clocks later, with
        # their k and c, which travel beside the read
        slot = Signal(range(T * S))
        if self.macs == 1:
            m.d.comb += [slot.eq(base + j + Mux(light_pass, S, 0)),
                         e_rd.addr.eq(slot * SLOT_STRIDE + step)]
        else:
            m.d.comb += slot.eq(base + j)
            # the edge: step, 0..4 (0..3 with four MACs, a bit narrower)
            edge_addr = step if self.macs == 3 else Cat(step, Const(0, 1))
            for col in cols:
                m.d.comb += col.read[0].addr.eq(Cat(edge_addr, slot))
            if self.macs == 4:
                m.d.comb += e4_col.read[0].addr.eq(Cat(edge_addr[:2], slot))
        word_r = delay_line(m, issue, TABLE_LATENCY, name="word")[-1]
        k_r = delay_line(m, k if self.macs == 1 else edge, TABLE_LATENCY, name="word_k")[-1]
        c_r = delay_line(m, c, TABLE_LATENCY, name="word_c")[-1]
        if self.macs == 1:
            e_word = e_rd.data
        else:
            e_word = Cat(*[col.read[0].data for col in cols])
        m.d.comb += [src.word.eq(word_r), src.e.eq(e_word), src.k.eq(k_r), src.c.eq(c_r),
                     src.swap.eq(swap)]
        if self.macs == 4:
            m.d.comb += src.e4.eq(e4_col.read[0].data)
        if self.shadow is not None:
            # the preparation steps: component pstep // 2, term pstep % 2, (P - L)[c] on e
            pl = Signal(vec3(signed(self.shadow.pl)))
            m.d.sync += [pl[c].eq(load.eye[c] - load.light[c]) for c in range(3)]
            m.d.comb += [src.latch.eq(latch), src.prep.eq(prep), src.prep_term.eq(pstep[0])]
            with m.If(prep):
                m.d.comb += src.c.eq(pstep >> 1)
                with m.Switch(pstep >> 1):
                    for c in range(3):
                        with m.Case(c):
                            m.d.comb += src.e.eq(pl[c])
        # metadata: its address register takes the slot META_DELAY - 1 clocks after the
        # slot's first word was issued and holds it until the next slot's, so the slot's
        # metadata is on the bus from META_DELAY clocks after that word (both reads take
        # TABLE_LATENCY clocks) until the next slot's
        first_word = Signal()
        m.d.comb += first_word.eq(issue & (step == 0))
        meta_delay = RayUnit.meta_delay(w, self.shadow, self.macs)
        req = delay_line(m, first_word, meta_delay - 1, name="meta_req")
        req_slot = delay_line(m, slot, meta_delay - 1, name="meta_slot")
        meta_addr = Signal.like(mt_rd.addr)
        with m.If(req[-1]):
            m.d.sync += meta_addr.eq(req_slot[-1])
        m.d.comb += [mt_rd.addr.eq(meta_addr), src.meta.eq(mt_rd.data)]

        # ------------------------------------------------------- the units
        # the source registered beside the control (SOURCE_STAGES), then the fan-out tree
        src_r = delay_line(m, src, SOURCE_STAGES, name="bus_source")[-1]
        leaves = fan_out(m, src_r, U, branching=self.branching, name="bus", platform=platform)
        units = []
        for i in range(U):
            if self.macs == 1:
                u = RayUnit(w, i, U, self.tag_width, self.shadow)
            else:
                u = RayUnit(w, i, U, self.tag_width, macs=self.macs,
                            hold_level=self.hold_level)
                m.d.comb += [units_hold[i].eq(u.hold), units_busy[i].eq(u.busy)]
            m.submodules[f"unit{i}"] = u
            m.d.comb += u.bus.eq(leaves[i])
            units.append(u)
        self._units = units
        for i in range(U - 1):
            m.d.comb += units[i].chain_in.eq(units[i + 1].chain_out)
        if self.shadow is not None:
            # the shadow mask: each hit triangle from the probe chain, its cluster, that
            # cluster's shadow-table row, ORed into ``pending`` (empty after the primary
            # pass); the row read borrows the cull memory's port, free until the next tile
            for i in range(U - 1):
                m.d.comb += units[i].probe_in.eq(units[i + 1].probe_out)
            probe = units[0].probe_out
            got_cl = Signal()
            m.d.comb += t2c_rd.addr.eq(probe.id)
            m.d.sync += got_cl.eq(probe.hit)
            got_row = delay_line(m, got_cl, CULL_LATENCY, name="got_row")[-1]
            with m.If(got_cl):
                m.d.comb += c_rd.addr.eq(self.tile_rows + t2c_rd.data)
            with m.If(got_row):
                m.d.sync += pending.eq(pending | c_row)
        out = units[0].chain_out
        m.d.comb += [hits.valid.eq(out.valid), hits.payload.hit.eq(out.hit),
                     hits.payload.lit.eq(out.lit), hits.payload.tag.eq(out.tag)]
        return m
