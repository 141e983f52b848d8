"""The streaming engine's ray unit: one ray held still while the slot tables stream past,
and its running nearest hit; and the registered fan-out that carries the stream to the
units."""

from types import SimpleNamespace

from amaranth import Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..widths import Widths
from .mac import MAC
from .nano import build_denominators, build_hit_rule, build_pair_choice, ray_program
from .records import hit_layout, vec3
from .selector import Selector, plan_limbs
from .setup import meta_layout

__all__ = ["RayUnit", "bus_layout", "chain_layout", "fan_out", "CLOCKS_PER_SLOT",
           "META_DELAY"]

#: Clocks per slot in a ray unit: the fifteen products ``D[c] * E[k][c]`` of eq. 1 on one
#: MAC, one edge-term component per clock (the order of ``ray_program(1)``).
CLOCKS_PER_SLOT = len(ray_program(1))

#: Clocks from a slot's first edge-term word on the bus to its metadata: the hit rule and
#: the pair choice read the metadata 18 and 19 clocks after the first word, and it must
#: stay until then (:meth:`RayUnit.meta_window`).
META_DELAY = 12

#: Register stages of the ray unit's MAC (operands registered).
MAC_PIPELINE = 2


def bus_layout(widths, n_units, tag_width):
    """What the stream carries to every ray unit, one value per clock.

    Members
    -------
    word : 1, an edge-term component is on ``e`` (slot word ``3 k + c``)
    e : signed ``widths.e``
    k : edge 0..4, c : component 0..2
    meta : :func:`~crema_hw.gateware.setup.meta_layout`, the slot's metadata, held from
        :data:`META_DELAY` clocks after the slot's first word until the next slot's
    ray_we : 1, a ray for unit ``ray_unit`` (its next ray)
    ray_unit : which unit
    ray_d : vec3 of signed ``widths.d``, ray_tag : ``tag_width``
    swap : 1, every unit emits its result and takes its next ray
    """
    return data.StructLayout({
        "word": 1, "e": signed(widths.e), "k": range(5), "c": range(3),
        "meta": meta_layout(widths),
        "ray_we": 1, "ray_unit": range(max(2, n_units)), "ray_d": vec3(signed(widths.d)),
        "ray_tag": tag_width, "swap": 1,
    })


def chain_layout(widths, tag_width):
    """A result on the output chain: ``valid`` (a ray), its ``hit`` and ``tag``."""
    w = widths
    return data.StructLayout({"valid": 1, "hit": hit_layout(w.a, w.b, w.id),
                              "tag": tag_width})


def fan_out(m, source, n_leaves, *, branching=4, name="fan", platform=None):
    """A registered fan-out tree: ``n_leaves`` copies of ``source``, each behind the same
    number of flip-flop stages (:func:`fan_out_depth`), no flip-flop driving more than
    ``branching`` others. Returns the list of leaf signals.

    Synthesis merges flip-flops with the same input (yosys ``opt_merge``; a ``keep`` on the
    wire does not stop it), which would fold the tree back into one high-fanout net. On an
    ECP5 platform the copies are therefore ECP5 flip-flops instantiated directly
    (``TRELLIS_FF``, which ``opt_merge`` leaves alone); elsewhere (simulation) plain
    registers."""
    ecp5 = getattr(platform, "family", None) == "ecp5"
    level = [source]
    depth = fan_out_depth(n_leaves, branching)
    for s in range(depth):
        width = min(n_leaves, branching ** (s + 1))
        nxt = []
        for i in range(width):
            r = Signal.like(source, name=f"{name}{s}_{i}")
            d = level[i * len(level) // width]
            if ecp5:
                _ecp5_register(m, d, r, f"{name}{s}_{i}")
            else:
                m.d.sync += r.eq(d)
            nxt.append(r)
        level = nxt
    return [level[i * len(level) // n_leaves] for i in range(n_leaves)]


def _ecp5_register(m, d, q, name):
    """``q <= d`` in the ``sync`` domain as one TRELLIS_FF per bit (no reset, no enable:
    the configuration the ECP5 techmap gives a plain flip-flop)."""
    from amaranth import ClockSignal, Instance, Value
    dv, qv = Value.cast(d), Value.cast(q)
    for b in range(len(qv)):
        m.submodules[f"{name}_ff{b}"] = Instance(
            "TRELLIS_FF", p_GSR="DISABLED", p_CEMUX="1", p_CLKMUX="CLK", p_LSRMUX="LSR",
            p_REGSET="RESET", p_SRMODE="LSR_OVER_CE", i_CLK=ClockSignal("sync"), i_LSR=0,
            i_DI=dv[b], o_Q=qv[b])


def fan_out_depth(n_leaves, branching=4):
    """Register stages of :func:`fan_out` (at least one)."""
    depth = 1
    while branching ** depth < n_leaves:
        depth += 1
    return depth


class RayUnit(wiring.Component):
    """One ray unit: it holds a ray still while the slots of its tile stream past.

    For each slot, the fifteen edge-term components arrive one a clock on the bus and the
    unit's MAC forms the edge volumes ``s = D . E`` (eq. 1); the denominators (eq. 2), the
    hit rule and the pair choice are the nano processor's own builders
    (:func:`~crema_hw.gateware.nano.build_denominators` and the two after it). A
    :class:`Selector` (eq. 3) folds each slot's candidate into the unit's running nearest
    hit, its output fed back as its left input. On ``swap`` the unit puts its result on the
    output chain and takes its next ray (written earlier through ``ray_we``); the chain
    then moves one unit a clock towards unit 0, which is the engine's output.

    Golden twin: :func:`crema_hw.model.stream.stream_reduce` over
    :func:`crema_hw.model.nano_processor`.

    Parameters
    ----------
    widths : Widths
    index : int
        The unit's number (the ``ray_unit`` it answers to).
    n_units, tag_width : int

    Members
    -------
    bus : In(bus_layout)
    chain_in : In(chain_layout)
        The record of the unit after this one (nothing for the last).
    chain_out : Out(chain_layout)
    """

    def __init__(self, widths, index, n_units, tag_width):
        if not isinstance(widths, Widths):
            raise TypeError("widths must be a crema_hw.widths.Widths")
        if not 0 <= index < n_units:
            raise ValueError(f"unit index {index} outside 0..{n_units - 1}")
        self.widths = widths
        self.index = index
        self.n_units = n_units
        self.tag_width = tag_width
        self.limbs = plan_limbs(widths.a, widths.b, CLOCKS_PER_SLOT)
        super().__init__({
            "bus": In(bus_layout(widths, n_units, tag_width)),
            "chain_in": In(chain_layout(widths, tag_width)),
            "chain_out": Out(chain_layout(widths, tag_width)),
        })

    @staticmethod
    def candidate_delay():
        """Clocks from a slot's last word on the bus to its candidate record: the MAC's
        latency, the edge-volume register, the sums, the record register."""
        return MAC_PIPELINE + 1 + 3

    @staticmethod
    def meta_window():
        """Clocks after a slot's first word at which the unit reads its metadata."""
        last = CLOCKS_PER_SLOT - 1
        d = RayUnit.candidate_delay()
        return (last + d - 2, last + d - 1)

    @staticmethod
    def drain_for(widths):
        """Clocks from the last word of a tile's last slot until ``swap`` may arrive: the
        candidate, then the selector's decision (eq. 3 limb plan at these widths)."""
        return RayUnit.candidate_delay() + plan_limbs(widths.a, widths.b,
                                                      CLOCKS_PER_SLOT).latency

    @property
    def drain(self):
        return self.drain_for(self.widths)

    def elaborate(self, platform):
        m = Module()
        w = self.widths
        bus = self.bus
        assert META_DELAY <= self.meta_window()[0]
        assert self.meta_window()[1] < META_DELAY + CLOCKS_PER_SLOT

        # the ray now traced and the next one
        cur_d = Signal(vec3(signed(w.d)))
        cur_tag = Signal(self.tag_width)
        cur_valid = Signal()
        nxt_d = Signal(vec3(signed(w.d)))
        nxt_tag = Signal(self.tag_width)
        nxt_valid = Signal()
        with m.If(bus.ray_we & (bus.ray_unit == self.index)):
            m.d.sync += [nxt_d.eq(bus.ray_d), nxt_tag.eq(bus.ray_tag), nxt_valid.eq(1)]

        # eq. 1 on one MAC: D[c] * E[k][c], accumulated over c
        p = SimpleNamespace()
        mac = MAC(w.e, w.d, max(w.s_acc, w.s_prod), pipeline=MAC_PIPELINE)
        m.submodules.mac = mac
        p.macs = [mac]
        d_sel = Signal(signed(w.d))
        with m.Switch(bus.c):
            for c in range(3):
                with m.Case(c):
                    m.d.comb += d_sel.eq(cur_d[c])
        m.d.comb += [mac.a.eq(bus.e), mac.b.eq(d_sel), mac.valid.eq(bus.word),
                     mac.base.eq(Mux(bus.c == 0, MAC.ZERO, MAC.SELF))]
        lat = mac.latency
        p.rtag_valid = [Signal(name=f"rtv{i}") for i in range(lat)]
        p.rtag_k = [Signal(range(5), name=f"rtk{i}") for i in range(lat)]
        m.d.sync += [p.rtag_valid[0].eq(bus.word & (bus.c == 2)), p.rtag_k[0].eq(bus.k)]
        for i in range(1, lat):
            m.d.sync += [p.rtag_valid[i].eq(p.rtag_valid[i - 1]),
                         p.rtag_k[i].eq(p.rtag_k[i - 1])]

        # the slot's metadata, from the bus (valid in the unit's meta window)
        meta = bus.meta
        p.a_abs = [meta.a1, meta.a2]
        p.a_pos = [meta.a1_pos, meta.a2_pos]
        p.a_neg = [meta.a1_neg, meta.a2_neg]
        p.id1, p.id2 = meta.id1, meta.id2
        p.has1, p.has2 = meta.has1, meta.has2
        p.fold_pos, p.fold_neg = meta.fold_pos, meta.fold_neg
        build_denominators(m, p, w)
        build_hit_rule(m, p)
        cand = Signal(hit_layout(w.a, w.b, w.id))
        cand_stb = Signal()
        build_pair_choice(m, p, cand, cand_stb)

        # eq. 3: the running nearest hit, the selector's output fed back
        sel = Selector(w.a, w.b, w.id, cycles=CLOCKS_PER_SLOT)
        m.submodules.sel = sel
        fresh = Signal(init=1)      # no candidate yet in this tile
        m.d.comb += [sel.tick.eq(cand_stb), sel.right.eq(cand),
                     sel.left.eq(Mux(fresh, 0, sel.out))]
        with m.If(cand_stb):
            m.d.sync += fresh.eq(0)

        # swap: the result onto the chain, the next ray in
        with m.If(bus.swap):
            m.d.sync += [self.chain_out.valid.eq(cur_valid),
                         self.chain_out.hit.eq(Mux(fresh, 0, sel.out)),
                         self.chain_out.tag.eq(cur_tag),
                         cur_d.eq(nxt_d), cur_tag.eq(nxt_tag), cur_valid.eq(nxt_valid),
                         nxt_valid.eq(0), fresh.eq(1)]
        with m.Else():
            m.d.sync += self.chain_out.eq(self.chain_in)
        return m
