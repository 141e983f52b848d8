"""The streaming engine's ray unit: one ray held still while the slot tables stream past,
and its running nearest hit."""

from types import SimpleNamespace

from amaranth import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.fifo import SyncFIFO
from amaranth.lib.wiring import In, Out

from ..widths import ShadowWidths, Widths
from .mac import MAC
from .pipeline import delay_line
from .nano import build_denominators, build_hit_rule, build_pair_choice, ray_program
from .records import hit_layout, vec3
from .selector import Selector, SerialSelector, ShadowCompare, plan_limbs
from .setup import meta_layout

__all__ = ["RayUnit", "bus_layout", "chain_layout", "probe_layout", "unit_widths",
           "clocks_per_slot", "CLOCKS_PER_SLOT", "META_DELAY", "PREP_STEPS", "DOT_STAGES",
           "HIT_QUEUE_DEPTH", "UNIT_MACS", "FOUR_MAC_PROGRAM"]

#: Clocks per slot in a ray unit: the fifteen products ``D[c] * E[k][c]`` of eq. 1 on one
#: MAC, one edge-term component per clock (the order of ``ray_program(1)``).
CLOCKS_PER_SLOT = len(ray_program(1))

#: Clocks from a slot's first edge-term word on the bus to its metadata: the hit rule and
#: the pair choice read the metadata 18 and 19 clocks after the first word, and it must
#: stay until then (:meth:`RayUnit.meta_window`).
META_DELAY = 12

#: Register stages of the ray unit's MAC (operands registered).
MAC_PIPELINE = 2

#: MACs a ray unit may have: one (15 clocks a slot), three (5) or four (4).
UNIT_MACS = (1, 3, 4)

#: The four-MAC unit's program: per clock of a slot, the ``(edge, component)`` of each
#: MAC's product ``D[c] * E[k][c]``. MACs 0 to 2 form edge ``t``'s three products in clock
#: ``t`` (edges 0 to 3), MAC 3 accumulates edge 4's over clocks 0 to 2 and rests in the
#: fourth: fifteen products in four clocks.
FOUR_MAC_PROGRAM = tuple(tuple((t, c) for c in range(3)) + (((4, t),) if t < 3 else ())
                         for t in range(4))

#: Register stages behind a three-MAC unit's products: ``s = (p0 + p1) + p2`` in two
#: registered adds, so that no carry chain follows another in one clock.
DOT_STAGES = 2

#: Entries of a three-MAC unit's hit queue (its candidates wait there for the compare; one
#: LUT RAM of 16 words).
HIT_QUEUE_DEPTH = 16


def clocks_per_slot(macs=1):
    """Clocks a slot occupies a ray unit with ``macs`` MACs: the fifteen products of eq. 1
    over the MACs (:func:`~crema_hw.gateware.nano.ray_program`; four MACs:
    :data:`FOUR_MAC_PROGRAM`)."""
    if macs not in UNIT_MACS:
        raise ValueError(f"a ray unit has 1, 3 or 4 MACs, not {macs!r}")
    return len(FOUR_MAC_PROGRAM) if macs == 4 else len(ray_program(macs))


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


def bus_layout(widths, n_units, tag_width, shadow=None, macs=1):
    """What the stream carries to every ray unit, one value per clock.

    Members
    -------
    word : 1, an edge-term component is on ``e`` (slot word ``3 k + c``); with three or
        four MACs a unit, edge ``k``'s three components
    e : signed ``widths.e``; with three or four MACs a vec3 of them
    e4 : (four MACs) component ``k`` of edge 4 (``k`` 0..2; nothing for ``k = 3``)
    k : edge 0..4 (four MACs: the slot's clock 0..3), c : component 0..2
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
    e = signed(max(uw.e, _pl_width(shadow)))
    return data.StructLayout({
        "word": 1, "e": e if macs == 1 else vec3(e), **({"e4": e} if macs == 4 else {}),
        "k": range(5), "c": range(3),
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

    With three MACs (``macs=3``, no shadows) the unit tests a slot in five clocks: the bus
    carries edge ``k``'s three components a clock, three MACs form their products and two
    registered adds their sum ``s_k = D . E_k`` (:data:`DOT_STAGES`; the MACs'
    latency: :meth:`three_mac_latency`). The compare of eq. 3 stays within fifteen clocks
    on one multiplier (:class:`Selector`, 2 x 2 limbs, a register on each side of its
    multiplier: :meth:`compare_latency`): a hit
    candidate waits in a queue of :data:`HIT_QUEUE_DEPTH` entries until the compare is
    free (a miss is dropped: it cannot be nearer). Hits are rare among ray-slot tests, so
    the queue is nearly always empty; when it holds ``hold_level`` entries the unit raises
    ``hold`` and the engine starts no new slot until it falls, so the queue never
    overflows (:meth:`StreamEngine.hold_level` bounds the candidates still on their way).
    The nearest of a set of hits does not depend on the order they are folded in (eq. 3
    with the lower id on an exact tie is a total order), and the queue keeps the stream's
    order anyway. ``busy`` says a candidate is queued or being compared.

    Golden twin of the queue's timing: :func:`crema_hw.model.stream.stream_clocks`.

    With four MACs (``macs=4``, no shadows) a slot takes four clocks
    (:data:`FOUR_MAC_PROGRAM`): in clock ``t`` the bus carries edge ``t``'s three
    components to MACs 0 to 2 (``s_t`` as with three) and component ``t`` of edge 4 to
    MAC 3, which accumulates ``s_4 = D . E_4`` over clocks 0 to 2; ``s_4`` is registered
    with its sign flags and joins ``s_3`` in the denominators' last step
    (:func:`~crema_hw.gateware.nano.build_denominators`), so the slot's candidate comes as
    early after its last word as with three MACs. The compare goes to a
    :class:`SerialSelector` (shift and add in LUTs, about ``b`` clocks), so that every
    multiplier of the unit works on eq. 1: the queue and the hold are as with three.

    Parameters
    ----------
    widths : Widths
    index : int
        The unit's number (the ``ray_unit`` it answers to).
    n_units, tag_width : int
    shadow : ShadowWidths or None
    macs : int
        MACs of the unit, 1, 3 or 4 (:data:`UNIT_MACS`; 3 and 4 without shadows).
    hold_level : int or None
        (three or four MACs) queue entries at which ``hold`` rises.

    Members
    -------
    bus : In(bus_layout)
    chain_in : In(chain_layout)
        The record of the unit after this one (nothing for the last).
    chain_out : Out(chain_layout)
    probe_in, probe_out : In, Out(probe_layout) (shadows)
        The probe chain: on ``latch`` each unit puts its primary hit's triangle on it;
        it then moves one unit a clock towards unit 0, like the output chain.
    hold, busy : Out(1) (three or four MACs)
        Registered: the hit queue holds ``hold_level`` entries or more; a candidate is
        queued or being compared.
    """

    def __init__(self, widths, index, n_units, tag_width, shadow=None, *, macs=1,
                 hold_level=None):
        if not isinstance(widths, Widths):
            raise TypeError("widths must be a crema_hw.widths.Widths")
        if not 0 <= index < n_units:
            raise ValueError(f"unit index {index} outside 0..{n_units - 1}")
        clocks_per_slot(macs)
        if macs != 1 and shadow is not None:
            raise ValueError(f"a ray unit with {macs} MACs casts no shadows (use one MAC)")
        if macs != 1 and not (isinstance(hold_level, int)
                              and 1 <= hold_level <= HIT_QUEUE_DEPTH):
            raise ValueError(f"a ray unit with {macs} MACs needs a hold_level of 1 to "
                             f"{HIT_QUEUE_DEPTH}, not {hold_level!r}")
        self.macs = macs
        self.hold_level = hold_level
        self.widths = widths
        self.shadow = shadow
        self.uw = unit_widths(widths, shadow)
        self.index = index
        self.n_units = n_units
        self.tag_width = tag_width
        self.limbs = plan_limbs(widths.a, widths.b, CLOCKS_PER_SLOT)
        members = {
            "bus": In(bus_layout(widths, n_units, tag_width, shadow, macs)),
            "chain_in": In(chain_layout(widths, tag_width)),
            "chain_out": Out(chain_layout(widths, tag_width)),
        }
        if macs != 1:
            members.update(hold=Out(1), busy=Out(1))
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
    def three_mac_latency(widths):
        """Latency of each of a three-MAC (or four-MAC) unit's MACs: :data:`MAC_PIPELINE` stages, no
        register beside the multiplier. Measured on the knot's 32 three-MAC units (LFE5U-85F,
        nextpnr's static placer): with a register on each side of every eq. 1 multiplier
        the design took 57,176 flip-flops (68%) and did not legalise; without them 51,522
        (61%), placed and routed (the compare keeps its registers: without those it was
        the critical path, its operand 52 columns from its multiplier, 77.8 MHz)."""
        return MAC.latency_for(MAC_PIPELINE, RayUnit.mac_shape(widths)[3])

    @staticmethod
    def dot_latency(widths, shadow=None, macs=1):
        """Clocks from an edge volume's last word on the bus to ``s``: the MAC's latency,
        and with three MACs (:meth:`three_mac_latency`) the two adds of their products
        (:data:`DOT_STAGES`)."""
        if macs == 1:
            return RayUnit.mac_latency(widths, shadow)
        return RayUnit.three_mac_latency(widths) + DOT_STAGES

    @staticmethod
    def candidate_delay(widths, shadow=None, macs=1):
        """Clocks from a slot's last word on the bus to its candidate record: the MAC's
        latency (:meth:`dot_latency`), the edge-volume register, the sums, the record
        register."""
        return RayUnit.dot_latency(widths, shadow, macs) + 3

    @staticmethod
    def meta_window(widths, shadow=None, macs=1):
        """Clocks after a slot's first word at which the unit reads its metadata."""
        last = clocks_per_slot(macs) - 1
        d = RayUnit.candidate_delay(widths, shadow, macs)
        return (last + d - 2, last + d - 1)

    @staticmethod
    def meta_delay(widths, shadow=None, macs=1):
        """Clocks from a slot's first word to its metadata on the bus: :data:`META_DELAY`
        with one MAC; with three, the start of :meth:`meta_window`. The metadata stays
        until the next slot's, at least a slot's clocks later."""
        return META_DELAY if macs == 1 else RayUnit.meta_window(widths, shadow, macs)[0]

    @staticmethod
    def compare_latency(widths, macs=3):
        """Clocks of a queued unit's compare: with three MACs eq. 3 on one multiplier, a
        register on each side of it, within the fifteen clocks of a one-MAC slot; with
        four the :class:`SerialSelector`'s (a bit of ``b`` a clock). A queued candidate
        is taken at most this often."""
        if macs == 4:
            return SerialSelector.latency_for(widths.a, widths.b)
        return Selector.latency_for(widths.a, widths.b, CLOCKS_PER_SLOT, retime=True)

    @staticmethod
    def drain_for(widths, shadow=None):
        """Clocks from the last word of a tile's last slot until ``swap`` (or ``latch``)
        may arrive: the candidate, then the selector's decision (eq. 3 limb plan at the
        unit's widths) and its registered outcome. (One MAC; a three-MAC unit's drain
        waits for ``busy`` instead: :meth:`StreamEngine.drain`.)"""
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

    def _rays(self, m):
        """The ray now traced and the next one (written through ``ray_we``)."""
        w = self.widths
        bus = self.bus
        cur_d = Signal(vec3(signed(w.d)))
        cur_tag = Signal(self.tag_width)
        cur_valid = Signal()
        nxt_d = Signal(vec3(signed(w.d)))
        nxt_tag = Signal(self.tag_width)
        nxt_valid = Signal()
        with m.If(bus.ray_we & (bus.ray_unit == self.index)):
            m.d.sync += [nxt_d.eq(bus.ray_d), nxt_tag.eq(bus.ray_tag), nxt_valid.eq(1)]
        return SimpleNamespace(cur_d=cur_d, cur_tag=cur_tag, cur_valid=cur_valid,
                               nxt_d=nxt_d, nxt_tag=nxt_tag, nxt_valid=nxt_valid)

    def _slot_tail(self, m, p):
        """The slot's metadata from the bus (valid in the unit's meta window), then the
        nano processor's builders: eq. 2's denominators, the hit rule and the pair choice.
        Returns the candidate record and its strobe."""
        uw = self.uw
        meta = self.bus.meta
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
        return cand, cand_stb

    def _swap(self, m, r, result, lit, resets):
        """On ``swap`` the result onto the chain and the next ray in (``resets`` beside);
        otherwise the chain moves one unit towards unit 0."""
        with m.If(self.bus.swap):
            m.d.sync += [self.chain_out.valid.eq(r.cur_valid),
                         self.chain_out.hit.eq(result),
                         self.chain_out.lit.eq(lit),
                         self.chain_out.tag.eq(r.cur_tag),
                         r.cur_d.eq(r.nxt_d), r.cur_tag.eq(r.nxt_tag),
                         r.cur_valid.eq(r.nxt_valid), r.nxt_valid.eq(0)] + resets
        with m.Else():
            m.d.sync += self.chain_out.eq(self.chain_in)

    def elaborate(self, platform):
        if self.macs != 1:
            return self._elaborate_queued()
        m = Module()
        w = self.widths
        uw = self.uw
        sw = self.shadow
        bus = self.bus
        window = self.meta_window(w, sw)
        assert META_DELAY <= window[0] and window[1] < META_DELAY + CLOCKS_PER_SLOT

        r = self._rays(m)
        cur_d = r.cur_d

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

        cand, cand_stb = self._slot_tail(m, p)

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
        self._swap(m, r, prim if sw is not None else Mux(fresh, 0, sel.out),
                   prim.valid & ~occluded if sw is not None else ~fresh & sel.out.valid,
                   [fresh.eq(1), shadow_mode.eq(0)])
        return m

    def _elaborate_queued(self):
        """Three or four MACs: an edge volume a clock (and edge 4 beside, with four), five
        or four clocks a slot; the hit queue and the compare beside it (see the class's
        docstring)."""
        m = Module()
        w = self.widths
        bus = self.bus
        window = self.meta_window(w, None, self.macs)
        delay = self.meta_delay(w, None, self.macs)
        assert delay <= window[0] and window[1] < delay + clocks_per_slot(self.macs)
        r = self._rays(m)

        # eq. 1: s_k = D . E_k, the three products of edge k in one clock, then two adds
        p = SimpleNamespace()
        a_w, b_w, acc_w, split = self.mac_shape(w)
        macs = []
        for c in range(3):
            mac = MAC(a_w, b_w, acc_w, pipeline=MAC_PIPELINE, split_product=split)
            m.submodules[f"mac{c}"] = mac
            m.d.comb += [mac.a.eq(bus.e[c]), mac.b.eq(r.cur_d[c]), mac.valid.eq(bus.word),
                         mac.base.eq(MAC.ZERO)]
            macs.append(mac)
        assert mac.latency == self.three_mac_latency(w)
        pair = Signal(signed(acc_w))
        third = Signal(signed(acc_w))
        dot = Signal(signed(acc_w))
        assert DOT_STAGES == 2
        m.d.sync += [pair.eq(macs[0].acc + macs[1].acc), third.eq(macs[2].acc),
                     dot.eq(pair + third)]
        p.macs = [SimpleNamespace(acc=dot)]
        lat = self.dot_latency(w, None, self.macs)
        if self.macs == 4:
            # edge 4 on MAC 3: D[t] * E_4[t] accumulated over the slot's clocks 0..2, then
            # registered with its sign flags until the denominators' last step
            mac = MAC(a_w, b_w, acc_w, pipeline=MAC_PIPELINE, split_product=split)
            m.submodules.mac3 = mac
            d_t = Signal(signed(w.d))
            with m.Switch(bus.k):
                for c in range(3):
                    with m.Case(c):
                        m.d.comb += d_t.eq(r.cur_d[c])
            m.d.comb += [mac.a.eq(bus.e4), mac.b.eq(d_t), mac.valid.eq(bus.word & (bus.k != 3)),
                         mac.base.eq(Mux(bus.k == 0, MAC.ZERO, MAC.SELF))]
            done = delay_line(m, bus.word & (bus.k == 2), mac.latency, name="e4_done")[-1]
            p.s4 = SimpleNamespace(value=Signal(signed(acc_w), name="s4"),
                                   ge=Signal(name="s4_ge"), le=Signal(name="s4_le"))
            with m.If(done):
                m.d.sync += [p.s4.value.eq(mac.acc), p.s4.ge.eq(mac.acc >= 0),
                             p.s4.le.eq(mac.acc <= 0)]
        p.rtag_valid = delay_line(m, bus.word, lat, name="rtv")
        p.rtag_k = delay_line(m, bus.k, lat, name="rtk")
        cand, cand_stb = self._slot_tail(m, p)

        # the hit queue: a hit candidate waits for the compare (a miss cannot be nearer)
        layout = hit_layout(w.a, w.b, w.id)
        m.submodules.queue = queue = SyncFIFO(width=layout.size, depth=HIT_QUEUE_DEPTH)
        m.d.comb += [queue.w_en.eq(cand_stb & cand.valid), queue.w_data.eq(cand)]
        head = Signal(layout)
        m.d.comb += head.eq(queue.r_data)
        self.queue_level = queue.level      # for a simulation to watch

        # eq. 3: the running nearest hit, the selector's output fed back, one compare at a
        # time (``wait`` counts down its clocks)
        if self.macs == 4:
            sel = SerialSelector(w.a, w.b, w.id)
        else:
            sel = Selector(w.a, w.b, w.id, cycles=CLOCKS_PER_SLOT, retime=True)
        m.submodules.sel = sel
        assert sel.latency == self.compare_latency(w, self.macs)
        fresh = Signal(init=1)      # no hit folded in yet in this tile
        wait = Signal(range(sel.latency))
        take = Signal()
        m.d.comb += [take.eq(queue.r_rdy & (wait == 0)), queue.r_en.eq(take),
                     sel.tick.eq(take), sel.right.eq(head),
                     sel.left.eq(Mux(fresh, 0, sel.out))]
        with m.If(take):
            m.d.sync += [wait.eq(sel.latency - 1), fresh.eq(0)]
        with m.Elif(wait != 0):
            m.d.sync += wait.eq(wait - 1)
        m.d.sync += [self.hold.eq(queue.level >= self.hold_level),
                     self.busy.eq((queue.level != 0) | (wait != 0) | take)]

        self._swap(m, r, Mux(fresh, 0, sel.out), ~fresh & sel.out.valid, [fresh.eq(1)])
        return m
