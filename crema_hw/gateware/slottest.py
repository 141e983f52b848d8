"""The last steps of a slot test after its edge volumes: eq. 2's denominators, the hit rule
and the choice between the slot's two triangles. Shared by the nano processor
(:mod:`crema_hw.gateware.nano`) and the streaming engine's ray unit
(:mod:`crema_hw.gateware.unitpaths`).

Each builder adds its logic to a module ``m`` and reads the names it needs from ``p``: the
MAC chain ``p.macs``, the edge-volume tags ``p.rtag_valid``/``p.rtag_k``, the numerators'
magnitudes and signs ``p.a_abs``/``p.a_pos``/``p.a_neg``, the slot's ``p.id1``/``p.id2``,
``p.has1``/``p.has2`` and ``p.fold_pos``/``p.fold_neg``.

Golden twin: :func:`crema_hw.model.nano_processor`.
"""

from amaranth import Mux, Signal, signed, unsigned


__all__ = ["build_denominators", "build_hit_rule", "build_pair_choice"]


def build_denominators(m, p, widths):
    """Eq. 2's denominators from the edge volumes, adds only:
    ``b1 = s_AB + s_BC + s_CA`` and ``b2 = -s_BC + s_BD + s_DC``, with the sign flags
    of every edge volume collected per triangle for the hit rule. The edge volume and
    its negation are registered beside the sums (the MAC may sit far away).

    With ``p.s4`` (the four-MAC ray unit: ``value``, ``ge``, ``le`` of ``s_DC``, held from
    before ``s_BD`` arrives until after it) the volumes come for edges 0 to 3 only, and
    ``s_BD + s_DC`` (registered beside ``s``) completes ``b2`` in the step of ``s_BD``."""
    w = widths
    last = p.macs[-1]
    four = getattr(p, "s4", None)
    last_k = 4 if four is None else 3
    s = Signal(signed(w.s))
    minus_s = Signal(signed(w.s + 1))
    s_valid = Signal()
    k = Signal(range(5))
    m.d.sync += [s.eq(last.acc), minus_s.eq(-last.acc), s_valid.eq(p.rtag_valid[-1]),
                 k.eq(p.rtag_k[-1])]
    if four is None:
        s_tail = s              # what k >= 3 adds to b2
    else:
        s_tail = Signal(signed(w.s + 1), name="s_bd_dc")
        m.d.sync += s_tail.eq(last.acc + four.value)
    s_zero = Signal()
    s_neg = Signal()
    m.d.comb += [s_zero.eq(s == 0), s_neg.eq(s < 0)]
    s_ge = Signal()   # s >= 0
    s_le = Signal()   # s <= 0
    m.d.comb += [s_ge.eq(~s_neg), s_le.eq(s_neg | s_zero)]
    tail_ge, tail_le = (s_ge, s_le) if four is None else (s_ge & four.ge, s_le & four.le)
    b1 = Signal(signed(w.b))
    b2 = Signal(signed(w.b))
    p.ge1, p.le1, p.ge2, p.le2, p.sbc0 = (Signal(name=n) for n in
                                          ("ge1", "le1", "ge2", "le2", "sbc0"))
    p.fin = Signal(name="fin")
    m.d.sync += p.fin.eq(0)
    # one adder each: b1 collects s_AB, s_BC, s_CA; b2 collects -s_BC, s_BD, s_DC
    b1_next = Signal(signed(w.b))
    b2_next = Signal(signed(w.b))
    m.d.comb += [b1_next.eq(Mux(k == 0, 0, b1) + s),
                 b2_next.eq(Mux(k == 1, 0, b2) + Mux(k == 1, minus_s, s_tail))]
    # when a b is complete (b1 after s_CA, b2 after s_DC) its sign flags are
    # registered: the hit rule then reads flags only. b1 and b2 still hold the ray's
    # values in the cycle after the last edge volume, when the record is registered.
    p.b_neg = [Signal(name=f"b{n + 1}_neg") for n in range(2)]
    p.b_zero = [Signal(name=f"b{n + 1}_zero") for n in range(2)]
    p.b_abs = [Signal(unsigned(w.b), name=f"b{n + 1}_abs") for n in range(2)]
    for n, b in enumerate((b1, b2)):
        m.d.comb += p.b_abs[n].eq(Mux(p.b_neg[n], -b, b))

    def complete(n, value):
        return [p.b_neg[n].eq(value < 0), p.b_zero[n].eq(value == 0)]
    ge1, le1, ge2, le2 = p.ge1, p.le1, p.ge2, p.le2
    with m.If(s_valid):
        with m.If(k <= 2):
            m.d.sync += [b1.eq(b1_next), ge1.eq(Mux(k == 0, 1, ge1) & s_ge),
                         le1.eq(Mux(k == 0, 1, le1) & s_le)]
        with m.If((k == 1) | (k >= 3)):
            m.d.sync += [b2.eq(b2_next), ge2.eq(Mux(k == 1, s_le, ge2 & tail_ge)),
                         le2.eq(Mux(k == 1, s_ge, le2 & tail_le))]
        with m.If(k == 1):
            m.d.sync += p.sbc0.eq(s_zero)
        with m.If(k == 2):
            m.d.sync += complete(0, b1_next)
        with m.If(k == last_k):
            m.d.sync += complete(1, b2_next)
            m.d.sync += p.fin.eq(1)

def build_hit_rule(m, p):
    """The hit rule (twin :func:`~crema_hw.model.hit_flags`): ``b != 0``, every edge
    volume zero or of the sign of ``b``, and ``a`` of the sign of ``b``."""
    def tri_hit(n, has, ge, le):
        return has & ~p.b_zero[n] & Mux(p.b_neg[n], le & p.a_neg[n], ge & p.a_pos[n])
    p.h1 = Signal(name="h1")
    p.h2 = Signal(name="h2")
    m.d.comb += [p.h1.eq(tri_hit(0, p.has1, p.ge1, p.le1)),
                 p.h2.eq(tri_hit(1, p.has2, p.ge2, p.le2))]

def build_pair_choice(m, p, out, out_stb):
    """The nearer of the slot's two hits by the fold rule (twin
    :func:`~crema_hw.model.pair_choice`), and the normalised record on ``out``."""
    id2_lt = Signal()       # static between loads
    m.d.sync += id2_lt.eq(p.id2 < p.id1)
    tie = Signal()
    prefer2 = Signal()
    pick2 = Signal()
    m.d.comb += [tie.eq(p.sbc0 | ~(p.fold_pos | p.fold_neg)),
                 prefer2.eq((p.fold_pos & p.a_neg[0]) | (p.fold_neg & p.a_pos[0])),
                 pick2.eq(p.h2 & (~p.h1 | Mux(tie, id2_lt, prefer2)))]
    m.d.sync += out_stb.eq(p.fin)
    with m.If(p.fin):
        m.d.sync += [
            out.valid.eq(p.h1 | p.h2),
            out.id.eq(Mux(pick2, p.id2, p.id1)),
            out.back.eq(~Mux(pick2, p.b_neg[1], p.b_neg[0])),
            out.a.eq(Mux(pick2, p.a_abs[1], p.a_abs[0])),
            out.b.eq(Mux(pick2, p.b_abs[1], p.b_abs[0])),
        ]
