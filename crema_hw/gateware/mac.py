"""The multiply-accumulate unit shared by the paper's equations 1 to 3."""

from amaranth import Module, Signal, signed, unsigned, Mux
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["MAC"]


class MAC(wiring.Component):
    """Signed multiply-accumulate, pipelined: ``acc <= base + (-1)^sub * (a * b << shift)``.

    One instance type serves every product of the geometry datapath: the edge terms
    ``X' x Y'`` (eq. 1) and numerators ``E . C'`` (eq. 2) per frame, the edge volumes
    ``D . E`` (eq. 1) per ray, and the division-free compare ``a_i*b_j - a_j*b_i`` (eq. 3)
    in the selectors, where wide operands are fed limb by limb with ``shift``.

    ``base`` is 0, the accumulator itself (accumulate) or ``chain`` (another MAC's ``sum``:
    a cascade, so several MACs form one dot product per clock). Operands up to 18 bits map
    onto one ECP5 MULT18X18D; wider operands use several, or LUTs.

    Parameters
    ----------
    a_width, b_width : int
        Operand widths.
    acc_width : int
        Accumulator width (the caller derives it so no sum overflows).
    signed_operands : bool
        Operands are two's complement (True) or unsigned limbs (False).
    pipeline : int
        Register stages before the accumulator (1: product register; 2: operand registers
        too). :attr:`latency` = ``pipeline + 1``.
    shifts : tuple of int
        Left shifts of the product selectable by ``shift``.
    acc_shift : int
        Left shift of the accumulator for ``base = SHIFT``.
    sub_at : str
        ``"operand"``: ``sub`` negates operand a in front of the multiplier (one more bit
        on a, a plain adder after it); ``"acc"``: the accumulator adds the complement
        (keeps an unsigned 18-bit limb within one MULT18X18D).
    split_product : bool
        Form the product from partial products of at most 18 x 18 bits (one MULT18X18D
        each: 17-bit unsigned pieces, the sign in the top one), each registered, then
        summed into the product register: one more clock of :attr:`latency`, and no
        adder behind a multiplier in the same clock (for operands wider than 18 bits).
    retime : bool
        One more register in front of the multiplier and one behind it: two more clocks
        of :attr:`latency`, so that the wires to a multiplier placed far from its operands
        and back from it to the accumulator each have a clock of their own (a design that
        uses most of the die's multipliers cannot keep them all beside their logic).

    Members
    -------
    a, b : In
        Operands.
    valid : In(1)
        An operation enters this cycle.
    sub : In(1)
        Subtract the product instead of adding it.
    base : In(2)
        :attr:`ZERO`, :attr:`SELF`, :attr:`CHAIN`, or :attr:`SHIFT`: the accumulator shifted
        left by ``acc_shift`` (Horner's scheme for products of limbs).
    shift : In
        Index into ``shifts``.
    chain : In(signed(acc_width))
        Cascade input (another MAC's ``sum``, aligned stage for stage).
    sum : Out(signed(acc_width))
        The next accumulator value (combinational), for cascading.
    acc : Out(signed(acc_width))
        The accumulator, :attr:`latency` cycles after the operation entered.
    done : Out(1)
        ``acc`` holds the result of an operation (``valid`` delayed by :attr:`latency`).
    """

    ZERO, SELF, CHAIN, SHIFT = 0, 1, 2, 3

    def __init__(self, a_width, b_width, acc_width, *, signed_operands=True, pipeline=1,
                 shifts=(0,), acc_shift=0, sub_at="operand", split_product=False,
                 retime=False):
        for name, w in (("a_width", a_width), ("b_width", b_width), ("acc_width", acc_width)):
            if not isinstance(w, int) or w < 1:
                raise ValueError(f"{name} must be a positive integer, not {w!r}")
        if pipeline not in (1, 2):
            raise ValueError(f"pipeline must be 1 or 2, not {pipeline!r}")
        if not shifts or any(s < 0 for s in shifts):
            raise ValueError("shifts must be a non-empty tuple of non-negative integers")
        self.a_width, self.b_width, self.acc_width = a_width, b_width, acc_width
        self.signed_operands = signed_operands
        self.pipeline = pipeline
        self.shifts = tuple(shifts)
        self.acc_shift = acc_shift
        if sub_at not in ("operand", "acc"):
            raise ValueError("sub_at must be 'operand' or 'acc'")
        self.sub_at = sub_at
        self.split_product = bool(split_product)
        self.retime = bool(retime)
        op = signed if signed_operands else unsigned
        super().__init__({
            "a": In(op(a_width)), "b": In(op(b_width)), "valid": In(1), "sub": In(1),
            "base": In(2), "shift": In(range(len(self.shifts))),
            "chain": In(signed(acc_width)),
            "sum": Out(signed(acc_width)), "acc": Out(signed(acc_width)), "done": Out(1),
        })

    @property
    def latency(self):
        """Cycles from an operation entering to its result in ``acc``."""
        return self.latency_for(self.pipeline, self.split_product, self.retime)

    @staticmethod
    def latency_for(pipeline, split_product=False, retime=False):
        """:attr:`latency` of a MAC with these parameters."""
        return pipeline + 1 + (1 if split_product else 0) + (2 if retime else 0)

    #: Width of the low (unsigned) pieces of a split operand: with a sign bit added they
    #: fit the multiplier's 18-bit signed input.
    PIECE = 17

    @classmethod
    def pieces(cls, width, is_signed):
        """``(offset, width, signed)`` of the pieces of a split operand: unsigned pieces
        of :attr:`PIECE` bits from the bottom, the rest (at most 18 bits signed, or
        :attr:`PIECE` unsigned) on top."""
        out, off = [], 0
        top = 18 if is_signed else cls.PIECE
        while width - off > top:
            out.append((off, cls.PIECE, False))
            off += cls.PIECE
        out.append((off, width - off, is_signed))
        return out

    @classmethod
    def multipliers(cls, a_width, b_width, *, signed_operands=True, sub_at="operand"):
        """MULT18X18D blocks a product of operands this wide takes: the number of partial
        products of :meth:`pieces` (operand a one bit wider when ``sub`` negates it in
        front of the multiplier)."""
        a_w = a_width + (1 if sub_at == "operand" else 0)
        return (len(cls.pieces(a_w, signed_operands))
                * len(cls.pieces(b_width, signed_operands)))

    @property
    def product_width(self):
        return self.a_width + self.b_width + (0 if self.signed_operands else 1)

    # Implementation note: ``sub`` negates operand a (one extra bit) in front of the
    # multiplier, so the accumulator is a plain adder.

    def elaborate(self, platform):
        m = Module()
        # subtracting negates operand a before the multiplier, so the accumulator is a
        # plain adder: -(a*b) = (-a)*b
        if self.sub_at == "operand":
            neg_a = Signal(signed(self.a_width + 1))
            m.d.comb += neg_a.eq(Mux(self.sub, -self.a, self.a))
        else:
            neg_a = self.a
        a, b = neg_a, self.b
        ctl = [self.valid, self.base, self.shift, self.sub]
        if self.pipeline == 2:
            a_r = Signal.like(neg_a)
            b_r = Signal.like(self.b)
            ctl_r = [Signal.like(c) for c in ctl]
            m.d.sync += [a_r.eq(a), b_r.eq(b)] + [r.eq(c) for r, c in zip(ctl_r, ctl)]
            a, b, ctl = a_r, b_r, ctl_r
        if self.retime:         # a register by the multiplier (the placer may move it there)
            a_t = Signal.like(a, name="a_t")
            b_t = Signal.like(b, name="b_t")
            ctl_t = [Signal.like(c, name=f"ctl_t{i}") for i, c in enumerate(ctl)]
            m.d.sync += [a_t.eq(a), b_t.eq(b)] + [r.eq(c) for r, c in zip(ctl_t, ctl)]
            a, b, ctl = a_t, b_t, ctl_t
        prod = Signal(signed(self.product_width + 1))
        if self.split_product:
            # partial products, one multiplier each, registered; summed the next clock
            # (a balanced tree of adds)
            parts = []
            for oa, wa, sa in self.pieces(len(a), a.shape().signed):
                for ob, wb, sb in self.pieces(len(b), b.shape().signed):
                    pa = a[oa:oa + wa].as_signed() if sa else a[oa:oa + wa]
                    pb = b[ob:ob + wb].as_signed() if sb else b[ob:ob + wb]
                    part = Signal(signed(wa + wb + 1), name=f"part_{oa}_{ob}")
                    m.d.sync += part.eq(pa * pb)
                    parts.append((part, oa + ob))
            terms = [p << off for p, off in parts]
            while len(terms) > 1:
                terms = [terms[i] + terms[i + 1] if i + 1 < len(terms) else terms[i]
                         for i in range(0, len(terms), 2)]
            s_ctl = [Signal.like(c) for c in ctl]
            m.d.sync += [r.eq(c) for r, c in zip(s_ctl, ctl)]
            m.d.sync += prod.eq(terms[0])
            ctl = s_ctl
        else:
            m.d.sync += prod.eq(a * b)
        p_ctl = [Signal.like(c) for c in ctl]
        m.d.sync += [r.eq(c) for r, c in zip(p_ctl, ctl)]
        if self.retime:         # ... and one behind it, on the way to the accumulator
            prod_t = Signal.like(prod, name="prod_t")
            t_ctl = [Signal.like(c, name=f"prod_ctl_t{i}") for i, c in enumerate(p_ctl)]
            m.d.sync += [prod_t.eq(prod)] + [r.eq(c) for r, c in zip(t_ctl, p_ctl)]
            prod, p_ctl = prod_t, t_ctl
        valid, base, shift, sub = p_ctl
        shifted = Signal(signed(self.acc_width))
        if len(self.shifts) == 1:
            m.d.comb += shifted.eq(prod << self.shifts[0])
        else:
            with m.Switch(shift):
                for i, s in enumerate(self.shifts):
                    with m.Case(i):
                        m.d.comb += shifted.eq(prod << s)
        start = Signal(signed(self.acc_width))
        with m.Switch(base):
            with m.Case(self.SELF):
                m.d.comb += start.eq(self.acc)
            with m.Case(self.CHAIN):
                m.d.comb += start.eq(self.chain)
            with m.Case(self.SHIFT):
                m.d.comb += start.eq(self.acc << self.acc_shift)
            with m.Default():
                m.d.comb += start.eq(0)
        if self.sub_at == "operand":
            m.d.comb += self.sum.eq(start + shifted)
        else:
            flip = Signal(signed(self.acc_width))
            m.d.comb += flip.eq(shifted ^ sub.replicate(self.acc_width))
            m.d.comb += self.sum.eq(start + flip + sub)
        with m.If(valid):
            m.d.sync += self.acc.eq(self.sum)
        m.d.sync += self.done.eq(valid)
        return m
