"""The streaming engine's ray unit: one ray held still while the slot tables stream past,
and its running nearest hit."""

from types import SimpleNamespace

from amaranth import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..widths import ShadowWidths, Widths
from .mac import MAC
from .pipeline import delay_line
from .nano import build_denominators, build_hit_rule, build_pair_choice, ray_program
from .records import hit_layout, vec3
from .selector import Selector, ShadowCompare, plan_limbs
from .setup import meta_layout

__all__ = ["RayUnit", "bus_layout", "chain_layout", "probe_layout", "unit_widths",
           "CLOCKS_PER_SLOT", "META_DELAY", "PREP_STEPS"]

#: Clocks per slot in a ray unit: the fifteen products ``D[c] * E[k][c]`` of eq. 1 on one
#: MAC, one edge-term component per clock (the order of ``ray_program(1)``).
CLOCKS_PER_SLOT = len(ray_program(1))

#: Clocks from a slot's first edge-term word on the bus to its metadata: the hit rule and
#: the pair choice read the metadata 18 and 19 clocks after the first word, and it must
#: stay until then (:meth:`RayUnit.meta_window`).
META_DELAY = 12

#: Register stages of the ray unit's MAC (operands registered).
MAC_PIPELINE = 2

#: Bus clocks of a shadow pass's preparation: per component ``c`` of the shadow
#: direction, ``a D_c`` and then ``+ b (P - L)_c`` on the unit's MAC.
PREP_STEPS = 6


def unit_widths(widths, shadow=None):
    """The datapath widths of a ray unit: the primary pass's, widened to the shadow pass's
    (the light's setup and the shadow rays' edge volumes and denominators, ``d`` being
    the shadow direction's width) when the design casts shadows."""
    if shadow is None:
        return widths
    if not isinstance(shadow, ShadowWidths):
        raise TypeError("shadow must be a crema_hw.widths.ShadowWidths or None")
    return Widths(**{k: max(getattr(widths, k), getattr(shadow.light, k))
                     for k in widths.as_dict()})


def bus_layout(widths, n_units, tag_width, shadow=None):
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
    latch : 1, (shadows) every unit keeps its nearest hit as the primary result and turns
        to the shadow pass
    prep, prep_term : 1, (shadows) a step of the shadow direction: component ``c``, term
        ``a D_c`` (``prep_term`` 0) or ``b (P - L)_c`` with ``(P - L)_c`` on ``e`` (1)

    With ``shadow`` (:class:`~crema_hw.widths.ShadowWidths`) the edge terms and metadata
    are :func:`unit_widths` wide (the light's tables stream on the same bus).
    """
    uw = unit_widths(widths, shadow)
    return data.StructLayout({
        "word": 1, "e": signed(max(uw.e, _pl_width(shadow))), "k": range(5), "c": range(3),
        "meta": meta_layout(uw),
        "ray_we": 1, "ray_unit": range(max(2, n_units)), "ray_d": vec3(signed(widths.d)),
        "ray_tag": tag_width, "swap": 1, "latch": 1, "prep": 1, "prep_term": 1,
    })


def _pl_width(shadow):
    return 1 if shadow is None else shadow.pl


def chain_layout(widths, tag_width):
    """A result on the output chain: ``valid`` (a ray), its ``hit``, ``lit`` (a hit that
    is not in shadow) and ``tag``."""
    w = widths
    return data.StructLayout({"valid": 1, "hit": hit_layout(w.a, w.b, w.id), "lit": 1,
                              "tag": tag_width})


def probe_layout(widths):
    """A record on the probe chain (shadows): ``hit`` (the unit's primary ray hit) and the
    ``id`` of the triangle it hit, from which the engine looks up the cluster whose
    shadow-table row the tile's shadow pass needs."""
    return data.StructLayout({"hit": 1, "id": unsigned(widths.id)})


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

    With shadows (``shadow`` given), ``latch`` keeps the nearest hit ``(a, b)`` as the
    primary result; six ``prep`` steps form the shadow direction
    ``Ds = a D + b (P - L)`` on the same MAC; the light's slot tables then stream past
    and each candidate is compared with the hit point's record ``(1, b)``
    (``t = 1/b``) strictly (:class:`ShadowCompare`, ``a' b < b'``): a candidate nearer
    than it shadows the point.
    The result on the chain is the primary hit with ``lit`` = hit and not shadowed.

    Golden twin: :func:`crema_hw.model.stream.stream_reduce` over
    :func:`crema_hw.model.nano_processor`; shadows: :func:`crema_hw.model.shadow_directions`
    and :func:`crema_hw.model.occluded_by`.

    Parameters
    ----------
    widths : Widths
    index : int
        The unit's number (the ``ray_unit`` it answers to).
    n_units, tag_width : int
    shadow : ShadowWidths or None

    Members
    -------
    bus : In(bus_layout)
    chain_in : In(chain_layout)
        The record of the unit after this one (nothing for the last).
    chain_out : Out(chain_layout)
    probe_in, probe_out : In, Out(probe_layout) (shadows)
        The probe chain: on ``latch`` each unit puts its primary hit's triangle on it;
        it then moves one unit a clock towards unit 0, like the output chain.
    """

    def __init__(self, widths, index, n_units, tag_width, shadow=None):
        if not isinstance(widths, Widths):
            raise TypeError("widths must be a crema_hw.widths.Widths")
        if not 0 <= index < n_units:
            raise ValueError(f"unit index {index} outside 0..{n_units - 1}")
        self.widths = widths
        self.shadow = shadow
        self.uw = unit_widths(widths, shadow)
        self.index = index
        self.n_units = n_units
        self.tag_width = tag_width
        self.limbs = plan_limbs(widths.a, widths.b, CLOCKS_PER_SLOT)
        members = {
            "bus": In(bus_layout(widths, n_units, tag_width, shadow)),
            "chain_in": In(chain_layout(widths, tag_width)),
            "chain_out": Out(chain_layout(widths, tag_width)),
        }
        if shadow is not None:
            members.update(probe_in=In(probe_layout(widths)),
                           probe_out=Out(probe_layout(widths)))
        super().__init__(members)

    @staticmethod
    def mac_shape(widths, shadow=None):
        """``(a_width, b_width, acc_width, split_product)`` of the unit's MAC.

        Without shadows it multiplies edge-term components by the ray's direction (eq. 1).
        With shadows it also forms the shadow volumes (the light's terms by ``Ds``) and the
        preparation's ``a D_c`` and ``b (P - L)_c``, so its operands are as wide as the
        widest of these (about 30 bits for the trefoil knot at 10 bits). A product that
        takes more than two multipliers is split (``MAC(split_product=True)``): its
        partial products registered before their sum, one more clock of latency. Measured:
        the unsplit 30-bit product, its partial products summed in LUTs behind the
        multipliers in one clock, was the critical path of the shadow build (50.9 MHz); two
        pieces and one add (the primary pass of the knot, 22 x 10 bits) are not."""
        uw = unit_widths(widths, shadow)
        if shadow is None:
            a_w, b_w = uw.e, widths.d
            acc_w = max(uw.s_acc, uw.s_prod)
        else:
            a_w = max(uw.e, widths.d, shadow.pl)
            b_w = max(uw.d, widths.a + 1, widths.b + 1)
            acc_w = max(uw.s_acc, uw.s_prod, shadow.ds_term, uw.d)
        return a_w, b_w, acc_w, MAC.multipliers(a_w, b_w) > 2

    @staticmethod
    def mac_latency(widths, shadow=None):
        """Latency of the unit's MAC (:meth:`mac_shape`, :data:`MAC_PIPELINE` stages)."""
        return MAC.latency_for(MAC_PIPELINE, RayUnit.mac_shape(widths, shadow)[3])

    @staticmethod
    def candidate_delay(widths, shadow=None):
        """Clocks from a slot's last word on the bus to its candidate record: the MAC's
        latency, the edge-volume register, the sums, the record register."""
        return RayUnit.mac_latency(widths, shadow) + 3

    @staticmethod
    def meta_window(widths, shadow=None):
        """Clocks after a slot's first word at which the unit reads its metadata."""
        last = CLOCKS_PER_SLOT - 1
        d = RayUnit.candidate_delay(widths, shadow)
        return (last + d - 2, last + d - 1)

    @staticmethod
    def drain_for(widths, shadow=None):
        """Clocks from the last word of a tile's last slot until ``swap`` (or ``latch``)
        may arrive: the candidate, then the selector's decision (eq. 3 limb plan at the
        unit's widths) and its registered outcome."""
        decide = plan_limbs(widths.a, widths.b, CLOCKS_PER_SLOT).latency
        if shadow is not None:
            uw = unit_widths(widths, shadow)
            decide = max(decide, ShadowCompare.latency_for(uw.a, widths.b))
        return RayUnit.candidate_delay(widths, shadow) + decide + 1

    @property
    def drain(self):
        return self.drain_for(self.widths, self.shadow)

    @staticmethod
    def prep_settle(widths, shadow=None):
        """Clocks after the last ``prep`` step until the shadow direction is complete (the
        MAC's latency and the register of ``Ds``)."""
        return RayUnit.mac_latency(widths, shadow) + 1

    def elaborate(self, platform):
        m = Module()
        w = self.widths
        uw = self.uw
        sw = self.shadow
        bus = self.bus
        window = self.meta_window(w, sw)
        assert META_DELAY <= window[0] and window[1] < META_DELAY + CLOCKS_PER_SLOT

        # the ray now traced and the next one
        cur_d = Signal(vec3(signed(w.d)))
        cur_tag = Signal(self.tag_width)
        cur_valid = Signal()
        nxt_d = Signal(vec3(signed(w.d)))
        nxt_tag = Signal(self.tag_width)
        nxt_valid = Signal()
        with m.If(bus.ray_we & (bus.ray_unit == self.index)):
            m.d.sync += [nxt_d.eq(bus.ray_d), nxt_tag.eq(bus.ray_tag), nxt_valid.eq(1)]

        # eq. 1 on one MAC: D[c] * E[k][c], accumulated over c (the shadow pass: Ds[c])
        p = SimpleNamespace()
        a_w, b_w, acc_w, split = self.mac_shape(w, sw)
        mac = MAC(a_w, b_w, acc_w, pipeline=MAC_PIPELINE, split_product=split)
        assert mac.latency == self.mac_latency(w, sw)
        m.submodules.mac = mac
        p.macs = [mac]
        shadow_mode = Signal()            # after ``latch``: the light's tables stream
        ds = Signal(vec3(signed(uw.d))) if sw is not None else None
        d_sel = Signal(signed(uw.d))
        with m.Switch(bus.c):
            for c in range(3):
                with m.Case(c):
                    if sw is None:
                        m.d.comb += d_sel.eq(cur_d[c])
                    else:
                        m.d.comb += d_sel.eq(Mux(shadow_mode, ds[c], cur_d[c]))
        m.d.comb += [mac.a.eq(bus.e), mac.b.eq(d_sel), mac.valid.eq(bus.word),
                     mac.base.eq(Mux(bus.c == 0, MAC.ZERO, MAC.SELF))]
        prim = Signal(hit_layout(w.a, w.b, w.id))      # the primary result (shadows)
        if sw is not None:
            # Ds[c] = a D[c] + b (P - L)[c]: two products per component, (P - L)[c] on e
            dc = Signal(signed(w.d))
            with m.Switch(bus.c):
                for c in range(3):
                    with m.Case(c):
                        m.d.comb += dc.eq(cur_d[c])
            with m.If(bus.prep):
                m.d.comb += [mac.a.eq(Mux(bus.prep_term, bus.e, dc)),
                             mac.b.eq(Mux(bus.prep_term, prim.b, prim.a)), mac.valid.eq(1),
                             mac.base.eq(Mux(bus.prep_term, MAC.SELF, MAC.ZERO))]
            prep_done = Signal()
            m.d.comb += prep_done.eq(bus.prep & bus.prep_term)
            pv = delay_line(m, prep_done, mac.latency, name="prep_done")
            pc = delay_line(m, bus.c, mac.latency, name="prep_c")
            with m.If(pv[-1]):
                with m.Switch(pc[-1]):
                    for c in range(3):
                        with m.Case(c):
                            m.d.sync += ds[c].eq(mac.acc)
        last_word = Signal()                # a slot word of component 2 ends a volume
        m.d.comb += last_word.eq(bus.word & (bus.c == 2))
        p.rtag_valid = delay_line(m, last_word, mac.latency, name="rtv")
        p.rtag_k = delay_line(m, bus.k, mac.latency, name="rtk")

        # the slot's metadata, from the bus (valid in the unit's meta window)
        meta = bus.meta
        p.a_abs = [meta.a1, meta.a2]
        p.a_pos = [meta.a1_pos, meta.a2_pos]
        p.a_neg = [meta.a1_neg, meta.a2_neg]
        p.id1, p.id2 = meta.id1, meta.id2
        p.has1, p.has2 = meta.has1, meta.has2
        p.fold_pos, p.fold_neg = meta.fold_pos, meta.fold_neg
        build_denominators(m, p, uw)
        build_hit_rule(m, p)
        cand = Signal(hit_layout(uw.a, uw.b, uw.id))
        cand_stb = Signal()
        build_pair_choice(m, p, cand, cand_stb)

        # eq. 3: the running nearest hit, the selector's output fed back (at the primary
        # widths: the candidates of the primary pass fit them)
        sel = Selector(w.a, w.b, w.id, cycles=CLOCKS_PER_SLOT)
        m.submodules.sel = sel
        fresh = Signal(init=1)      # no candidate yet in this tile
        m.d.comb += [sel.tick.eq(cand_stb & ~shadow_mode),
                     sel.right.valid.eq(cand.valid), sel.right.back.eq(cand.back),
                     sel.right.id.eq(cand.id), sel.right.a.eq(cand.a), sel.right.b.eq(cand.b),
                     sel.left.eq(Mux(fresh, 0, sel.out))]
        with m.If(cand_stb):
            m.d.sync += fresh.eq(0)
        occluded = Signal()
        if sw is not None:
            # the shadow pass: each candidate against the hit point, a' b < b' (strict)
            cmp = ShadowCompare(uw.a, w.b, uw.b, cycles=CLOCKS_PER_SLOT)
            m.submodules.shadow_cmp = cmp
            m.d.comb += [cmp.tick.eq(cand_stb & shadow_mode),
                         cmp.valid.eq(cand.valid & prim.valid), cmp.a.eq(cand.a),
                         cmp.b.eq(prim.b), cmp.c.eq(cand.b)]
            with m.If(cmp.decided & cmp.closer):
                m.d.sync += occluded.eq(1)
            with m.If(bus.latch):
                # field by field: the unit's records are wider than the primary result's
                m.d.sync += [prim.valid.eq(~fresh & sel.out.valid), prim.back.eq(sel.out.back),
                             prim.id.eq(sel.out.id), prim.a.eq(sel.out.a),
                             prim.b.eq(sel.out.b), shadow_mode.eq(1), occluded.eq(0),
                             fresh.eq(1),
                             self.probe_out.hit.eq(~fresh & sel.out.valid),
                             self.probe_out.id.eq(sel.out.id)]
            with m.Else():
                m.d.sync += self.probe_out.eq(self.probe_in)

        # swap: the result onto the chain, the next ray in
        with m.If(bus.swap):
            result = prim if sw is not None else Mux(fresh, 0, sel.out)
            m.d.sync += [self.chain_out.valid.eq(cur_valid),
                         self.chain_out.hit.eq(result),
                         self.chain_out.lit.eq(prim.valid & ~occluded if sw is not None
                                               else ~fresh & sel.out.valid),
                         self.chain_out.tag.eq(cur_tag),
                         cur_d.eq(nxt_d), cur_tag.eq(nxt_tag), cur_valid.eq(nxt_valid),
                         nxt_valid.eq(0), fresh.eq(1), shadow_mode.eq(0)]
        with m.Else():
            m.d.sync += self.chain_out.eq(self.chain_in)
        return m
