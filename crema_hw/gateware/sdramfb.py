"""A double-buffered frame buffer in SDRAM: the ray tracer writes one frame while the
video reads the other, line by line into a small line buffer; the two swap at vertical
blank (the SDRAM itself: :class:`~crema_hw.gateware.sdram.SDRAMController`)."""

from amaranth import Cat, DomainRenamer, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.fifo import AsyncFIFOBuffered
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..sdram_timing import ULX3S_SDRAM
from .raygen import tag_width
from .records import PIXEL_BITS, PixelReadSignature, PixelWriteSignature
from .sdram import SDRAMController

__all__ = ["SDRAMFrameBuffer", "WRITE_FIFO_DEPTH", "hold_margin_for", "write_fifo_depth_for",
           "connect_writer", "connect_reader"]

#: Pixel writes the crossing into the SDRAM's clock holds while the SDRAM is busy: a
#: 640-pixel row's fetch (reads go first) takes about 11 us at 100 MHz, in which a ray
#: tracer of 10 million pixels a second writes about 110.
WRITE_FIFO_DEPTH = 256


def hold_margin_for(units):
    """Pixels a ray tracer may still write after the frame buffer's ``hold`` stops its
    rays: a streaming engine's three tiles of ``units`` rays (being loaded, tested,
    drained; a grid's rays in its pipeline are fewer), and 64 for the shader's pipeline,
    the ray register slice and the ``hold`` register."""
    return 3 * max(1, units) + 64


def write_fifo_depth_for(margin):
    """The write FIFO's depth for a ``hold`` margin: :data:`WRITE_FIFO_DEPTH`, or the power
    of two that leaves as much room again as the margin."""
    return max(WRITE_FIFO_DEPTH, 1 << (2 * margin - 1).bit_length())


def _toggle_to(m, strobe, src, dst, name):
    """A one-clock ``strobe`` in domain ``src`` as a one-clock pulse in ``dst``: a toggle
    through two flip-flops, then its edge."""
    t = Signal(name=f"{name}_toggle")
    with m.If(strobe):
        m.d[src] += t.eq(~t)
    s = Signal(name=f"{name}_sync")
    m.submodules[f"{name}_ff"] = FFSynchronizer(t, s, o_domain=dst)
    last = Signal(name=f"{name}_last")
    m.d[dst] += last.eq(s)
    pulse = Signal(name=f"{name}_pulse")
    m.d.comb += pulse.eq(s ^ last)
    return pulse


def connect_writer(m, fb, rt):
    """Join a double-buffered :class:`~crema_hw.system.RayTracer` ``rt`` to ``fb``: its
    pixels and ``frame_done`` in, ``ready``, ``swapped`` and ``hold`` back."""
    wiring.connect(m, rt.pixels, fb.write)
    m.d.comb += [fb.frame_done.eq(rt.frame_done), rt.fb_ready.eq(fb.ready),
                 rt.swapped.eq(fb.swapped), rt.hold.eq(fb.hold)]


def connect_reader(m, fb, video):
    """Join a :class:`~crema_hw.gateware.video.VideoPipeline` with a line buffer
    (``line_buffer=True``) to ``fb``: its row requests and ``vblank`` in, the line buffer's
    read port out."""
    wiring.connect(m, video.line, fb.line)
    m.d.comb += [fb.line_strobe.eq(video.line_strobe), fb.line_row.eq(video.line_row),
                 fb.vblank.eq(video.vblank)]


class SDRAMFrameBuffer(wiring.Component):
    """Two ``width`` x ``height`` frames of RGB565 words in SDRAM, written in the ray
    tracer's clock and read in the pixel clock.

    * **Writes** (``write``, as :class:`~crema_hw.gateware.framebuffer.FrameBuffer`'s)
      cross into the SDRAM's clock through a FIFO of ``fifo_depth``; words of
      one aligned burst that follow each other are gathered into one masked write burst.
      ``frame_done`` goes through the same FIFO behind the frame's last pixel: once that
      pixel is written, the next vertical blank swaps the two frames and ``swapped``
      tells the writer it may write the next frame (into the other one). ``hold`` asks
      the writer to stop making pixels while the FIFO has ``hold_margin`` entries or
      fewer free: a writer that stops within that many pixels never overflows it.
    * **Reads**: ``line_strobe`` with ``line_row`` (pixel clock) asks for frame row
      ``line_row`` in the line buffer's half ``line_row % 2``; ``line.addr`` =
      ``(row % 2) * width + x`` reads it one clock later. Ask for a row one raster line
      ahead of showing it (:attr:`line_fetch_clocks` says how long it takes at most).
      ``vblank`` (pixel clock) is the start of vertical blank.

    Parameters
    ----------
    width, height : int
        Frame size; ``width`` a multiple of ``burst_length``.
    clock_mhz : float
        The SDRAM's clock (domain ``sdram``).
    timing, burst_length, power_up_ns, read_delay :
        As :class:`~crema_hw.gateware.sdram.SDRAMController`.
    write_domain, read_domain : str
    fifo_depth : int
        Pixels the write FIFO holds (default: :func:`write_fifo_depth_for` the hold
        margin, :data:`WRITE_FIFO_DEPTH` without one).
    hold_margin : int
        Free entries below which ``hold`` is raised (default: a quarter of the FIFO;
        :func:`hold_margin_for` a ray tracer's units).

    Members
    -------
    ready : Out(1)
        Write domain: the SDRAM is initialised (write only once it is).
    write : In(PixelWriteSignature)
    frame_done : In(1), swapped : Out(1), overflow : Out(1), hold : Out(1)
        Write domain; ``overflow`` is sticky (a pixel lost: the FIFO was full).
    line_strobe : In(1), line_row : In(range(height)), vblank : In(1)
    line : In(PixelReadSignature)
        Read domain.
    ctrl : SDRAMController
        The controller (domain ``sdram``), whose pins go to the part.
    """

    def __init__(self, width, height, *, clock_mhz, timing=ULX3S_SDRAM, burst_length=8,
                 power_up_ns=None, read_delay=0, write_domain="sync", read_domain="pixel",
                 fifo_depth=None, hold_margin=None):
        if width < 1 or height < 1:
            raise ValueError(f"frame size must be positive, not {width}x{height}")
        if width % burst_length:
            raise ValueError(f"the frame's width {width} must be a multiple of the burst "
                             f"length {burst_length}")
        self.width, self.height = width, height
        self.write_domain, self.read_domain = write_domain, read_domain
        self.burst_length = burst_length
        if fifo_depth is None:
            fifo_depth = (WRITE_FIFO_DEPTH if hold_margin is None
                          else write_fifo_depth_for(hold_margin))
        self.fifo_depth = fifo_depth
        self.hold_margin = fifo_depth // 4 if hold_margin is None else hold_margin
        if not 1 <= self.hold_margin < fifo_depth:
            raise ValueError(f"hold_margin must be 1 to {fifo_depth - 1} entries, not "
                             f"{hold_margin!r}")
        self.ctrl = SDRAMController(timing=timing, clock_mhz=clock_mhz,
                                    burst_length=burst_length, power_up_ns=power_up_ns,
                                    read_delay=read_delay)
        if 2 << self.addr_width > timing.words:
            raise ValueError(f"two {width}x{height} frames do not fit {timing.name}")
        super().__init__({
            "ready": Out(1),
            "write": In(PixelWriteSignature(self.addr_width)), "frame_done": In(1),
            "swapped": Out(1), "overflow": Out(1), "hold": Out(1),
            "line_strobe": In(1), "line_row": In(range(max(2, height))), "vblank": In(1),
            "line": In(PixelReadSignature(tag_width(2 * width)))})

    @property
    def addr_width(self):
        """Bits of a pixel address; frame ``b`` starts at ``b << addr_width``."""
        return tag_width(self.width * self.height)

    @property
    def line_fetch_clocks(self):
        """SDRAM clocks a row's fetch takes at most: its read bursts, and a write burst
        and a refresh in front of it."""
        c = self.ctrl
        return ((self.width // self.burst_length) * c.read_burst_clocks
                + c.write_burst_clocks + c.refresh_clocks)

    def budget(self, *, video_hz, line_hz, write_fps, pixels_per_burst):
        """The SDRAM's time on paper, as shares of its clocks: ``read`` (every row fetched
        once a video frame at ``video_hz``), ``write`` (``write_fps`` frames of bursts of
        ``pixels_per_burst`` pixels each), ``refresh``, their ``total``; and ``line``, a
        row's fetch at most (:attr:`line_fetch_clocks`) against a raster line at
        ``line_hz`` (it must stay below 1: a row is asked for one line ahead)."""
        c, hz = self.ctrl, self.ctrl.clock_mhz * 1e6
        W, H, BL = self.width, self.height, self.burst_length
        read = video_hz * H * (W // BL) * c.read_burst_clocks / hz
        write = write_fps * W * H / pixels_per_burst * c.write_burst_clocks / hz
        refresh = c.refresh_clocks / c.refresh_period
        return {"read": read, "write": write, "refresh": refresh,
                "total": read + write + refresh, "line": self.line_fetch_clocks * line_hz / hz}

    def elaborate(self, platform):
        m = Module()
        W, BL = self.width, self.burst_length
        aw = self.addr_width
        wd, rd = self.write_domain, self.read_domain
        m.submodules.ctrl = ctrl = DomainRenamer("sdram")(self.ctrl)
        m.submodules.ready_ff = FFSynchronizer(ctrl.init_done, self.ready, o_domain=wd)

        # ---------------------------------------------------------------- the writes
        # a FIFO entry: pixel address, word, and the flag "frame done" (after its pixels);
        # its head in a register (the block RAM's 5.6 ns clock-to-out, then the gathering's
        # decision back to the FIFO's read pointer, was the 640x480 knot's critical path:
        # 62.8 MHz; the register adds an entry, and a clock to an empty FIFO's latency)
        m.submodules.wfifo = fifo = AsyncFIFOBuffered(width=aw + PIXEL_BITS + 2,
                                                      depth=self.fifo_depth, r_domain="sdram",
                                                      w_domain=wd)
        m.d.comb += [fifo.w_data.eq(Cat(self.write.addr, self.write.data, self.write.en,
                                        self.frame_done)),
                     fifo.w_en.eq(self.write.en | self.frame_done)]
        with m.If((self.write.en | self.frame_done) & ~fifo.w_rdy):
            m.d[wd] += self.overflow.eq(1)
        # (the FIFO's inner part holds fifo_depth entries, its output register one more)
        m.d[wd] += self.hold.eq(fifo.w_level >= fifo.depth - self.hold_margin)
        e_addr = fifo.r_data[:aw]
        e_data = fifo.r_data[aw:aw + PIXEL_BITS]
        e_pix = fifo.r_data[aw + PIXEL_BITS]
        e_done = fifo.r_data[aw + PIXEL_BITS + 1]

        # the gathered burst: its address (in bursts), words and which were written
        g_valid = Signal()
        g_burst = Signal(aw)
        g_words = [Signal(PIXEL_BITS, name=f"gather{i}") for i in range(BL)]
        g_set = Signal(BL)
        flush = Signal()                 # the gathered burst waits to be written
        word = Signal(range(BL + 1))

        # ------------------------------------------------------------ double buffering
        front = Signal()                 # the frame the video reads
        swap_pending = Signal()          # frame done and written: swap at the next blank
        vblank = _toggle_to(m, self.vblank, rd, "sdram", "vblank")
        # a blank seen and no row asked for since: the video reads no frame now
        blank = Signal()
        swap = Signal()
        fetching = Signal()
        m.d.comb += swap.eq(blank & swap_pending & ~g_valid & ~fifo.r_rdy & ~fetching)
        with m.If(vblank):
            m.d.sdram += blank.eq(1)
        with m.If(swap):
            m.d.sdram += blank.eq(0)
        with m.If(swap):
            m.d.sdram += [front.eq(~front), swap_pending.eq(0)]
        swapped = _toggle_to(m, swap, "sdram", wd, "swapped")
        m.d.comb += self.swapped.eq(swapped)

        # -------------------------------------------------------------------- the reads
        req_row = Signal.like(self.line_row)
        with m.If(self.line_strobe):
            m.d[rd] += req_row.eq(self.line_row)
        fetch_req = _toggle_to(m, self.line_strobe, rd, "sdram", "fetch")
        fetch_pending = Signal()
        row = Signal.like(self.line_row)
        with m.If(fetch_req):
            m.d.sdram += [fetch_pending.eq(1), row.eq(req_row),   # (held since its toggle)
                          blank.eq(0)]
        m.submodules.lines = lines = Memory(shape=PIXEL_BITS, depth=2 * W, init=[])
        lw = lines.write_port(domain="sdram")
        lr = lines.read_port(domain=rd)
        m.d.comb += [lr.addr.eq(self.line.addr), self.line.data.eq(lr.data)]
        fetch_row = Signal.like(row)
        bursts_left = Signal(range(W // BL + 1))
        words_got = Signal(range(W + 1))
        next_burst = Signal(range(W // BL + 1))
        # (the address stays inside the buffer between rows too, where the count is at the
        # row's end: CXXRTL checks a write port's address on every clock, enabled or not)
        m.d.comb += [lw.addr.eq(Mux(ctrl.rvalid, fetch_row[0] * W + words_got, 0)),
                     lw.data.eq(ctrl.rdata), lw.en.eq(ctrl.rvalid)]
        with m.If(ctrl.rvalid):
            m.d.sdram += words_got.eq(words_got + 1)

        base_front = front << aw           # frame b starts at b << addr_width
        base_back = (~front) << aw
        with m.FSM(domain="sdram", name="sdramfb"):
            with m.State("IDLE"):
                with m.If(ctrl.init_done):
                    with m.If(fetch_pending):
                        m.d.sdram += [fetch_pending.eq(0), fetch_row.eq(row),
                                      bursts_left.eq(W // BL), next_burst.eq(0),
                                      words_got.eq(0)]
                        m.next = "FETCH"
                    with m.Elif(flush):
                        m.next = "WRITE"
                    with m.Elif(fifo.r_rdy):
                        with m.If(e_pix & g_valid & (e_addr // BL != g_burst)):
                            m.d.sdram += flush.eq(1)           # (the entry waits)
                        with m.Else():
                            m.d.comb += fifo.r_en.eq(1)
                            with m.If(e_pix):
                                slot = e_addr % BL
                                for i in range(BL):
                                    with m.If(slot == i):
                                        m.d.sdram += [g_words[i].eq(e_data),
                                                      g_set.bit_select(i, 1).eq(1)]
                                with m.If(~g_valid):
                                    m.d.sdram += [g_valid.eq(1), g_burst.eq(e_addr // BL)]
                            with m.If(e_done):                # the frame's last entry
                                m.d.sdram += swap_pending.eq(1)
                                with m.If(g_valid | e_pix):
                                    m.d.sdram += flush.eq(1)
                    with m.Elif(g_valid):
                        m.d.sdram += flush.eq(1)               # nothing more behind it
            with m.State("FETCH"):
                m.d.comb += fetching.eq(1)
                m.d.comb += [ctrl.req_valid.eq(bursts_left != 0), ctrl.req_write.eq(0),
                             ctrl.req_addr.eq(base_front + fetch_row * W + next_burst * BL)]
                with m.If(ctrl.req_ready & (bursts_left != 0)):
                    m.d.sdram += [bursts_left.eq(bursts_left - 1), next_burst.eq(next_burst + 1)]
                with m.If((bursts_left == 0) & (words_got == W)):
                    m.next = "IDLE"
            with m.State("WRITE"):
                m.d.comb += [ctrl.req_valid.eq(1), ctrl.req_write.eq(1),
                             ctrl.req_addr.eq(base_back + g_burst * BL)]
                with m.If(ctrl.req_ready):
                    m.d.sdram += word.eq(0)
                    m.next = "WRITE_DATA"
            with m.State("WRITE_DATA"):
                sel = Signal(PIXEL_BITS)
                with m.Switch(word):
                    for i in range(BL):
                        with m.Case(i):
                            m.d.comb += [sel.eq(g_words[i]),
                                         ctrl.wmask.eq(Mux(g_set[i], 0, 0b11))]
                m.d.comb += ctrl.wdata.eq(sel)
                with m.If(ctrl.wdata_ready):
                    m.d.sdram += word.eq(word + 1)
                    with m.If(word == BL - 1):
                        m.d.sdram += [g_valid.eq(0), g_set.eq(0), flush.eq(0)]
                        m.next = "IDLE"
        return m
