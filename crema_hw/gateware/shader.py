"""Shading and the frame buffer."""

from amaranth import Module, Signal, signed, unsigned, Mux, Cat, Const
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .mac import MAC
from .records import hit_layout
from .video import rgb888

__all__ = ["Shader", "FrameBufferReader"]


class Shader(wiring.Component):
    """Hit record -> RGB565 frame-buffer word, fully pipelined (one record per clock).

    * diffuse: the triangle's lit colour for the side the ray met, read from the triangle
      table of the scene ROM (``colour`` port: address out, word back one clock later);
    * depth: ``255 - clamp(((a*M)//b - O) >> g, 0, 255)`` as grey, computed without a
      division: ``r = a*M - O*b`` (two MAC products), ``r < 0`` gives 0, otherwise eight
      restoring steps divide ``r`` by ``b << g`` (``floor((q - O) / 2^g)`` equals
      ``floor(r / (b 2^g))`` for ``q = floor(a*M/b)``);
    * no hit: the background word.

    Golden twin: :func:`crema_hw.model.shade` followed by :func:`~crema_hw.model.pack_pixel`.

    Members
    -------
    in_valid : In(1)
    hit : In(hit_layout)
    tag : In(tag_width)
    depth_mode : In(1)
    depth_m, depth_o : In(unsigned)
    depth_g : In(6)
    background : In(16)
    colour_addr : Out(id_width)
        Triangle id whose colour word is read (the ROM read port is synchronous).
    colour_data : In(32)
        Front colour in bits 0-15, back colour in bits 16-31.
    out_valid : Out(1)
    pixel : Out(16)
    out_tag : Out(tag_width)
    """

    #: Largest depth shift ``g`` the shader accepts.
    G_MAX = 16

    def __init__(self, a_width, b_width, id_width, tag_width, *, m_width=24, o_width=48):
        self.a_width, self.b_width, self.id_width = a_width, b_width, id_width
        self.tag_width, self.m_width, self.o_width = tag_width, m_width, o_width
        super().__init__({
            "in_valid": In(1), "hit": In(hit_layout(a_width, b_width, id_width)),
            "tag": In(tag_width), "depth_mode": In(1), "depth_m": In(m_width),
            "depth_o": In(o_width), "depth_g": In(6), "background": In(16),
            "colour_addr": Out(id_width), "colour_data": In(32),
            "out_valid": Out(1), "pixel": Out(16), "out_tag": Out(tag_width),
        })

    @property
    def latency(self):
        """Clocks from a record on ``hit`` to its word on ``pixel``."""
        return 2 + 1 + 1 + 8 + 1

    def elaborate(self, platform):
        m = Module()
        aw, bw = self.a_width, self.b_width
        rw = max(aw + self.m_width, bw + self.o_width, bw + self.G_MAX + 8) + 2
        # stage 0-1: products a*M and O*b on two MACs (latency 2); colour read in parallel
        mac_a = MAC(aw + 1, self.m_width + 1, rw)
        mac_b = MAC(self.o_width + 1, bw + 1, rw)
        m.submodules.mac_am, m.submodules.mac_ob = mac_a, mac_b
        m.d.comb += [mac_a.a.eq(self.hit.a), mac_a.b.eq(self.depth_m), mac_a.valid.eq(1),
                     mac_b.a.eq(self.depth_o), mac_b.b.eq(self.hit.b), mac_b.valid.eq(1),
                     self.colour_addr.eq(Mux(self.hit.valid, self.hit.id, 0))]
        n_stages = self.latency
        valid = [Signal(name=f"v{i}") for i in range(n_stages)]
        tags = [Signal(self.tag_width, name=f"t{i}") for i in range(n_stages)]
        word = [Signal(16, name=f"w{i}") for i in range(n_stages)]   # diffuse / bg word
        hit = [Signal(name=f"h{i}") for i in range(n_stages)]
        back = Signal()
        m.d.sync += [valid[0].eq(self.in_valid), tags[0].eq(self.tag),
                     hit[0].eq(self.hit.valid), back.eq(self.hit.back)]
        for i in range(1, n_stages):
            m.d.sync += [valid[i].eq(valid[i - 1]), tags[i].eq(tags[i - 1]),
                         hit[i].eq(hit[i - 1])]
        # colour word arrives one clock after the address
        m.d.comb += word[0].eq(Mux(back, self.colour_data[16:32], self.colour_data[0:16]))
        m.d.sync += word[1].eq(Mux(hit[0], word[0], self.background))
        for i in range(2, n_stages):
            m.d.sync += word[i].eq(word[i - 1])
        b_hold = [Signal(bw, name=f"bh{i}") for i in range(2)]
        m.d.sync += [b_hold[0].eq(self.hit.b), b_hold[1].eq(b_hold[0])]
        # stage 2: r = a*M - O*b, divisor B = b << g
        r = Signal(signed(rw + 1))
        big_b = Signal(rw)
        m.d.sync += [r.eq(mac_a.acc - mac_b.acc), big_b.eq(b_hold[1] << self.depth_g)]
        # stage 3: negative -> 0, at least 256*B -> 255
        rem = Signal(rw)
        neg = Signal()
        sat = Signal()
        bb = Signal(rw)
        m.d.sync += [rem.eq(r), neg.eq(r < 0), sat.eq((r >= 0) & (r >= (big_b << 8))),
                     bb.eq(big_b)]
        # stages 4-11: restoring division, one quotient bit per stage, MSB first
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
        last = n_stages - 1
        m.d.sync += [
            self.out_valid.eq(valid[last - 1]), self.out_tag.eq(tags[last - 1]),
            self.pixel.eq(Mux(self.depth_mode & hit[last - 1], grey565, word[last - 1])),
        ]
        return m


class FrameBufferReader(wiring.Component):
    """Shows the frame buffer scaled up by a power of two and centred on the video raster.

    Reads the frame buffer's ``pixel``-domain port at the raster position; ``latency`` is 2
    (the synchronous block-RAM read and the output register), so the board delays the
    syncs by as much. Outside the image: black.

    Members
    -------
    x, y : In
        Raster position.
    pixel : Out(rgb888)
    fb_addr : Out, fb_data : In(16)
        The frame buffer's read port.
    """

    latency = 2

    def __init__(self, width, height, mode):
        self.width, self.height, self.mode = width, height, mode
        scale = 1
        while width * scale * 2 <= mode.h_active and height * scale * 2 <= mode.v_active:
            scale *= 2
        if width > mode.h_active or height > mode.v_active:
            raise ValueError(f"a {width}x{height} frame does not fit {mode.name}")
        self.scale = scale
        self.x0 = (mode.h_active - width * scale) // 2
        self.y0 = (mode.v_active - height * scale) // 2
        super().__init__({"x": In(range(mode.h_total)), "y": In(range(mode.v_total)),
                          "pixel": Out(rgb888), "fb_addr": Out(range(width * height)),
                          "fb_data": In(16)})

    def elaborate(self, platform):
        m = Module()
        sh = self.scale.bit_length() - 1
        fx = Signal(range(self.mode.h_total))
        fy = Signal(range(self.mode.v_total))
        inside = Signal()
        m.d.comb += [fx.eq((self.x - self.x0) >> sh), fy.eq((self.y - self.y0) >> sh),
                     inside.eq((self.x >= self.x0) & (self.x < self.x0 + self.width * self.scale)
                               & (self.y >= self.y0)
                               & (self.y < self.y0 + self.height * self.scale))]
        m.d.comb += self.fb_addr.eq(Mux(inside, fy * self.width + fx, 0))
        inside_r = Signal()
        m.d.sync += inside_r.eq(inside)
        w = self.fb_data
        r5, g6, b5 = w[11:16], w[5:11], w[0:5]
        with m.If(inside_r):
            m.d.sync += [self.pixel.r.eq(Cat(r5[2:5], r5)), self.pixel.g.eq(Cat(g6[4:6], g6)),
                         self.pixel.b.eq(Cat(b5[2:5], b5))]
        with m.Else():
            m.d.sync += self.pixel.eq(0)
        return m
