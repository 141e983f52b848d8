"""Shading: a hit record becomes a frame-buffer word."""

from amaranth import Cat, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .mac import MAC
from .pipeline import delay_line
from .records import (COLOUR_READ_LATENCY, ColourReadSignature, PixelWriteSignature,
                      ShadingSignature, hit_stream)

__all__ = ["Shader"]


class Shader(wiring.Component):
    """Hit record -> RGB565 frame-buffer word, fully pipelined (one record per clock).

    * diffuse: the triangle's lit colour for the side the ray met, read from the triangle
      table of the scene ROM (``colours`` port: address out, word back
      ``colour_latency`` clocks later);
    * depth: ``255 - clamp(((a*M)//b - O) >> g, 0, 255)`` as grey, computed without a
      division: ``r = a*M - O*b`` (two MAC products), ``r < 0`` gives 0, otherwise eight
      restoring steps divide ``r`` by ``b << g`` (``floor((q - O) / 2^g)`` equals
      ``floor(r / (b 2^g))`` for ``q = floor(a*M/b)``);
    * no hit: the background word.
    * with ``shadows``: a hit that is not ``lit`` takes its triangle's colour in shadow
      from the dark table (``colours.dark``; ambient only, the same on both sides).

    Golden twin: :func:`crema_hw.model.shade` followed by :func:`~crema_hw.model.pack_pixel`.

    Parameters
    ----------
    retime : bool
        Each product MAC with a register on both sides of its multipliers
        (``MAC(retime=True)``, two clocks more). For a design whose engine takes most of
        the die's multipliers: the shader's are then placed far from it (measured on 32
        three-MAC ray units, 135 of the 156 multipliers: the shader's product 49 rows
        from its operand register was the critical path, 80.5 MHz).

    Members
    -------
    hits : In(hit_stream)
        Hit records with the ray's tag (the pixel address), one per cycle at most.
    params : In(ShadingSignature)
        Depth mode, background word and the depth constants M, O, g.
    colours : Out(ColourReadSignature)
        Triangle id whose colour word is read; the word comes ``colour_latency`` clocks
        later (a parameter: the loader's :attr:`~SceneLoader.colour_latency`, by default
        ``COLOUR_READ_LATENCY``), with the front colour in bits 0-15 and the back colour
        in bits 16-31.
    pixels : Out(PixelWriteSignature)
        The frame-buffer word of each record, :attr:`latency` clocks after it came.
    """

    #: Largest depth shift ``g`` the shader accepts.
    G_MAX = 16

    def __init__(self, a_width, b_width, id_width, tag_width, *, m_width=24, o_width=48,
                 shadows=False, colour_latency=COLOUR_READ_LATENCY, retime=False):
        self.retime = bool(retime)
        # the colour word must arrive before the output register's last stage but one
        if not 1 <= colour_latency <= self.latency - 2:
            raise ValueError(f"the colour read's latency must be 1 to {self.latency - 2} "
                             f"clocks, not {colour_latency!r}")
        self.colour_latency = colour_latency
        self.shadows = shadows
        self.a_width, self.b_width, self.id_width = a_width, b_width, id_width
        self.tag_width, self.m_width, self.o_width = tag_width, m_width, o_width
        super().__init__({
            "hits": In(hit_stream(a_width, b_width, id_width, tag_width)),
            "params": In(ShadingSignature(m_width, o_width)),
            "colours": Out(ColourReadSignature(id_width)),
            "pixels": Out(PixelWriteSignature(tag_width)),
        })

    #: Register stages of the two product MACs: their operands (the ROM's shading
    #: constants come from across the die), then their split products (the operands are
    #: wider than one multiplier).
    MAC_PIPELINE = 2

    @property
    def latency(self):
        """Clocks from a record on ``hits`` to its word on ``pixels``: the two products
        (the MACs' latency), the difference, the clamp flags, eight quotient bits, the
        output register."""
        return (MAC.latency_for(self.MAC_PIPELINE, split_product=True, retime=self.retime)
                + 1 + 1 + 8 + 1)

    def elaborate(self, platform):
        m = Module()
        aw, bw = self.a_width, self.b_width
        rec, tag, in_valid = self.hits.payload.hit, self.hits.payload.tag, self.hits.valid
        prm, col, out = self.params, self.colours, self.pixels
        rw = max(aw + self.m_width, bw + self.o_width, bw + self.G_MAX + 8) + 2
        # the products a*M and O*b on two MACs; the colour read in parallel
        mac_a = MAC(aw + 1, self.m_width + 1, rw, pipeline=self.MAC_PIPELINE,
                    split_product=True, retime=self.retime)
        mac_b = MAC(self.o_width + 1, bw + 1, rw, pipeline=self.MAC_PIPELINE,
                    split_product=True, retime=self.retime)
        m.submodules.mac_am, m.submodules.mac_ob = mac_a, mac_b
        m.d.comb += [mac_a.a.eq(rec.a), mac_a.b.eq(prm.depth_m), mac_a.valid.eq(1),
                     mac_b.a.eq(prm.depth_o), mac_b.b.eq(rec.b), mac_b.valid.eq(1),
                     col.addr.eq(Mux(rec.valid, rec.id, 0))]
        # the record's back flag and dark choice, held until its colour word arrives
        lat = self.colour_latency
        if self.shadows:
            m.d.comb += col.dark.eq(rec.valid & ~self.hits.payload.lit)
        back = delay_line(m, rec.back, lat, name="back")[-1]
        dark = delay_line(m, col.dark, lat, name="dark")[-1]
        # the record's flags and tag beside the pipeline: element i is i + 1 clocks old;
        # the output register takes them from the last stage but one
        n_stages = self.latency
        valid = delay_line(m, in_valid, n_stages - 1, name="v")[-1]
        tag_d = delay_line(m, tag, n_stages - 1, name="t")[-1]
        hit = delay_line(m, rec.valid, n_stages - 1, name="h")
        # the colour word, colour_latency clocks after its address (or the background)
        colour = Signal(16)
        m.d.comb += colour.eq(Mux(back & ~dark, col.data[16:32], col.data[0:16]))
        word = Signal(16)
        m.d.sync += word.eq(Mux(hit[lat - 1], colour, prm.background))
        word_d = ([word] + delay_line(m, word, n_stages - 2 - lat, name="w"))[-1]
        b_hold = delay_line(m, rec.b, mac_a.latency, name="bh")[-1]
        # r = a*M - O*b, divisor B = b << g
        r = Signal(signed(rw + 1))
        big_b = Signal(rw)
        m.d.sync += [r.eq(mac_a.acc - mac_b.acc), big_b.eq(b_hold << prm.depth_g)]
        # negative -> 0, at least 256*B -> 255
        rem = Signal(rw)
        neg = Signal()
        sat = Signal()
        bb = Signal(rw)
        m.d.sync += [rem.eq(r), neg.eq(r < 0), sat.eq((r >= 0) & (r >= (big_b << 8))),
                     bb.eq(big_b)]
        # eight stages of restoring division, one quotient bit per stage, MSB first
        cur, q, flags = rem, Signal(8, name="q_init"), (neg, sat)
        m.d.comb += q.eq(0)
        for bit in range(7, -1, -1):
            nrem = Signal(rw, name=f"rem{bit}")
            nq = Signal(8, name=f"q{bit}")
            nb = Signal(rw, name=f"bb{bit}")
            nneg, nsat = Signal(name=f"neg{bit}"), Signal(name=f"sat{bit}")
            take = cur >= (bb << bit)
            m.d.sync += [nrem.eq(Mux(take, cur - (bb << bit), cur)),
                         nq.eq(q | (take << bit)), nb.eq(bb), nneg.eq(flags[0]),
                         nsat.eq(flags[1])]
            cur, q, bb, flags = nrem, nq, nb, (nneg, nsat)
        code = Mux(flags[0], 0, Mux(flags[1], 255, q))
        grey = Signal(8)
        m.d.comb += grey.eq(255 - code)
        grey565 = Cat(grey[3:8], grey[2:8], grey[3:8])
        m.d.sync += [
            out.en.eq(valid), out.addr.eq(tag_d),
            out.data.eq(Mux(prm.depth_mode & hit[-1], grey565, word_d)),
        ]
        return m
