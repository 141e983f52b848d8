"""The whole machine (paper Figure 1): scene ROM and loader -> camera (ray generator) ->
geometry engine (the nano-processor grid and selector tree, or the streaming engine) ->
shader -> frame-buffer writes (the frame buffer and the video path follow,
:class:`~crema_hw.gateware.FrameBuffer` and :class:`~crema_hw.gateware.VideoPipeline`,
joined in ``boards.ulx3s`` and ``sim.frame``).

:class:`RayTracer` is the part in the ray tracer's clock, built from a
:class:`~crema_hw.design.Design` (:func:`~crema_hw.design.design_for_scene`).
"""


from amaranth import Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .gateware.flashloader import FlashPinsSignature, FlashSceneLoader, flash_half_period
from .gateware.linkport import FLASH_STAGING_OFFSET, LinkPort
from .gateware.loader import SceneLoader
from .gateware.pipeline import StreamRegister
from .gateware.raygen import RayGenerator, tag_width
from .gateware.records import PixelWriteSignature, vec3
from .gateware.shader import Shader
from .gateware.uart import divisor_for
from .link import LINK_BAUD
from .spec import ERROR_PIXEL

__all__ = ["RayTracer", "DEFAULT_RAY_MHZ"]

#: The ray clock a design is simulated and built at unless asked otherwise (MHz); it
#: sets a flash design's flash clock (:func:`flash_half_period`).
DEFAULT_RAY_MHZ = 75.0


class RayTracer(wiring.Component):
    """Everything in the ray tracer's clock: ROM and loader, camera, grid and tree, shader;
    its output is the stream of frame-buffer writes.

    It renders frame after frame. The buttons (up, down, left, right, fire) move the eye
    along z and x by a step per frame within the design's camera range (fire: back to the
    ROM's eye and light); a move re-runs the per-frame setup of every nano processor. In a
    design with shadows the second fire button (``buttons[5]``) steps through three
    modes, one step per press: the arrows move the eye (shadows on, the start), the
    arrows move the light (shadows on, within the same range), the arrows move the eye
    with shadows off (the shadow pass skipped).

    Members
    -------
    buttons : In(6)
    pixels : Out(PixelWriteSignature)
        Frame-buffer writes, one per ray (to :class:`~crema_hw.gateware.FrameBuffer`).
    frame_done : Out(1)
        Pulses when the last pixel of a frame is written.
    frames : Out(16)
        Frames rendered.
    error : Out(2)
        The scene ROM was refused (``crema_hw.spec.ROM_*``, 0 = good): the frame buffer
        then shows the plain error screen (every pixel ``ERROR_PIXEL``) instead of a frame.
    eye_offset, light_offset : Out(vec3)
    mode : Out(2)
        The second fire button's mode (0: eye, shadows on; 1: light; 2: shadows off).
    fb_ready, swapped : In(1)
        (``double_buffered``: a frame buffer of two frames, ``SDRAMFrameBuffer``) the
        frame buffer takes writes; the frame just done is now shown and the next may be
        written. The first frame waits for ``fb_ready``, each next one for ``swapped``,
        and the error screen is followed by ``frame_done`` so that it is shown.
    hold : In(1)
        (``double_buffered``) the frame buffer takes no more pixels for now: no ray goes
        into the engine while it is high, so at most the rays already in it
        (``sdramfb.hold_margin_for``) are still written.
    flash : Out(FlashPinsSignature)
        (a design with its scene in flash, ``design.scene_in``) the flash's pins; the
        flash clock is at most :data:`~crema_hw.gateware.flashloader.READ_MHZ` at
        ``ray_mhz``.
    rx : In(1), tx : Out(1)
        (a design with its scene in flash) the serial link's UART lines
        (:class:`~crema_hw.gateware.linkport.LinkPort`, :data:`~crema_hw.link.LINK_BAUD`
        at ``ray_mhz``, or ``uart_divisor`` clocks a bit): a scene uploaded into the
        flash's staging area replaces the one shown at the end of a frame, and a pose
        sets the eye and light offsets there.
    """

    def __init__(self, design, *, ray_mhz=DEFAULT_RAY_MHZ, double_buffered=None,
                 uart_divisor=None):
        self.design = design
        # (None: as the design keeps its frame: two in the SDRAM, or one in block RAM)
        self.double_buffered = (getattr(design, "frame_in", "bram") == "sdram"
                                if double_buffered is None else bool(double_buffered))
        d = design
        w = d.config.widths
        self.grid = d.engine_component(tag_width(d.pixels))
        rows, wpr, _, _ = d.cull_shape
        members = {"buttons": In(6), "pixels": Out(PixelWriteSignature(tag_width(d.pixels))),
                   "frame_done": Out(1), "frames": Out(16), "error": Out(2),
                   "eye_offset": Out(vec3(signed(w.coord))),
                   "light_offset": Out(vec3(signed(w.coord))), "mode": Out(2)}
        if self.double_buffered:
            members.update({"fb_ready": In(1), "swapped": In(1), "hold": In(1)})
        if d.scene_in == "flash":
            half = flash_half_period(ray_mhz)
            self.loader = FlashSceneLoader(
                len(d.words), d.config.n_slots, w.coord, tag=d.tag,
                colour_table=d.colour_table, colours=d.colour_entries,
                dark_table=d.dark_table, id_width=w.id, m_width=d.m_width, o_width=d.o_width,
                cull_words=rows * wpr, half_period=half, staging=FLASH_STAGING_OFFSET)
            divisor = (divisor_for(ray_mhz * 1e6, LINK_BAUD) if uart_divisor is None
                       else uart_divisor)
            self.link = LinkPort(d.tag, len(d.words), divisor=divisor, half_period=half,
                                 coord_width=w.coord, staging=FLASH_STAGING_OFFSET)
            members.update({"flash": Out(FlashPinsSignature()), "rx": In(1, init=1),
                            "tx": Out(1, init=1)})
        else:
            self.loader = SceneLoader(d.words, d.config.n_slots, w.coord, tag=d.tag,
                                      id_width=w.id, m_width=d.m_width, o_width=d.o_width,
                                      cull_words=rows * wpr, dark_table=d.dark_table)
        super().__init__(members)

    @property
    def clocks_per_ray(self):
        return self.design.clocks_per_ray

    def elaborate(self, platform):
        m = Module()
        d = self.design
        w = d.config.widths
        qs = d.qscene
        m.submodules.grid = grid = self.grid
        m.submodules.loader = ld = self.loader
        tw, th = d.tile_shape if d.engine == "stream" else (1, 1)
        m.submodules.raygen = rg = RayGenerator(d.width, d.height, qs.rays.frac_bits, w.d,
                                                tile_w=tw, tile_h=th)
        # with three MACs a unit the engine takes most of the die's multipliers and the
        # shader's are placed far away: registers beside them (Shader's ``retime``)
        m.submodules.shader = sh = Shader(w.a, w.b, w.id, tag_width(d.pixels),
                                          m_width=d.m_width, o_width=d.o_width,
                                          shadows=d.shadows,
                                          colour_latency=ld.colour_latency,
                                          retime=d.macs != 1)
        # Figure 1, one direction: ROM -> camera -> grid -> shader -> frame buffer
        wiring.connect(m, ld.load, grid.load)
        wiring.connect(m, ld.camera, rg.camera)
        # the rays through a register slice: the engine's ready and the generator's
        # valid meet at flip-flops, not in a path across the die
        m.submodules.ray_slice = ray_slice = StreamRegister(rg.rays.payload.shape())
        if self.double_buffered:
            # the frame buffer's hold stops the rays (the hits cannot be stalled)
            m.d.comb += [ray_slice.i.payload.eq(rg.rays.payload),
                         ray_slice.i.valid.eq(rg.rays.valid & ~self.hold),
                         rg.rays.ready.eq(ray_slice.i.ready & ~self.hold)]
        else:
            wiring.connect(m, rg.rays, ray_slice.i)
        wiring.connect(m, ray_slice.o, grid.rays)
        wiring.connect(m, grid.hits, sh.hits)
        wiring.connect(m, ld.shading, sh.params)
        wiring.connect(m, sh.colours, ld.colours)
        link = None
        if d.scene_in == "flash":
            m.submodules.link = link = self.link
            # the flash's pins: the loader's reads and the link's writes, one at a time
            lf, wf = ld.flash, link.flash
            m.d.comb += [self.flash.cs.eq(lf.cs | wf.cs), self.flash.sck.eq(lf.sck | wf.sck),
                         self.flash.copi.eq(Mux(wf.cs, wf.copi, lf.copi)),
                         lf.cipo.eq(self.flash.cipo), wf.cipo.eq(self.flash.cipo),
                         link.rx.eq(self.rx), self.tx.eq(link.tx),
                         link.flash_free.eq(~ld.reading), ld.check.eq(link.check),
                         link.checked.eq(ld.checked), link.check_good.eq(ld.check_good)]
        # the frame buffer takes the shader's pixels, or the error screen when the ROM
        # was refused
        painting = Signal()
        paint_addr = Signal.like(self.pixels.addr)
        with m.If(painting):
            m.d.comb += [self.pixels.en.eq(1), self.pixels.addr.eq(paint_addr),
                         self.pixels.data.eq(ERROR_PIXEL)]
        with m.Else():
            m.d.comb += [self.pixels.en.eq(sh.pixels.en), self.pixels.addr.eq(sh.pixels.addr),
                         self.pixels.data.eq(sh.pixels.data)]
        m.d.comb += self.error.eq(ld.error)
        m.d.comb += [ld.eye_offset.eq(self.eye_offset), ld.light_offset.eq(self.light_offset),
                     ld.shadows_on.eq(self.mode != 2)]
        last_pixel = d.pixels - 1

        # camera control: buttons sampled once per frame
        # two registers: the first sits by the pins, the second by this state machine (the
        # die lies between them)
        btn_pins = Signal(6)
        btn = Signal(6)
        m.d.sync += [btn_pins.eq(self.buttons), btn.eq(btn_pins)]
        fire2_seen = Signal()       # the second fire button's level at the last frame end
        step = max(1, d.eye_range // 16)

        def in_box(v):              # an offset held inside the camera box
            return Mux(v > d.eye_range, d.eye_range, Mux(v < -d.eye_range, -d.eye_range, v))
        with m.FSM():
            with m.State("BOOT"):
                m.d.comb += ld.start.eq(1)
                m.next = "LOAD"
            with m.State("LOAD"):
                with m.If(ld.done & self.fb_ready if self.double_buffered else ld.done):
                    m.d.comb += rg.start.eq(1)
                    m.next = "RENDER"
                with m.Elif(ld.error != 0):
                    m.d.sync += [painting.eq(1), paint_addr.eq(0)]
                    m.next = "REFUSED"
            with m.State("REFUSED"):
                # paint the error screen once, then stay: a refused ROM is never traced
                with m.If(painting):
                    m.d.sync += paint_addr.eq(paint_addr + 1)
                    with m.If(paint_addr == last_pixel):
                        m.d.sync += painting.eq(0)
                        if self.double_buffered:        # the painted frame goes to the front
                            m.d.comb += self.frame_done.eq(1)
            with m.State("RENDER"):
                with m.If(sh.pixels.en & (sh.pixels.addr == last_pixel)):
                    m.d.comb += self.frame_done.eq(1)
                    m.d.sync += self.frames.eq(self.frames + 1)
                    m.next = "SWAP" if self.double_buffered else "CAMERA"
            if self.double_buffered:
                with m.State("SWAP"):
                    # the frame just written is shown from the next blank on: only then
                    # is the other frame free for the next
                    with m.If(self.swapped):
                        m.next = "CAMERA"
            with m.State("CAMERA"):
                light_mode = self.mode == 1 if d.shadows else 0
                moved = [Mux(light_mode, self.light_offset[c], self.eye_offset[c])
                         for c in range(3)]
                new = [Signal(signed(w.coord), name=f"new_off{c}") for c in range(3)]
                # x: left/right, z: down/up
                for c, (minus, plus) in ((0, (2, 3)), (2, (1, 0))):
                    nxt = moved[c] + Mux(btn[plus], step, 0) - Mux(btn[minus], step, 0)
                    m.d.comb += new[c].eq(in_box(nxt))
                m.d.comb += new[1].eq(moved[1])
                press2 = btn[5] & ~fire2_seen if d.shadows else 0
                m.d.sync += fire2_seen.eq(btn[5])
                if link is not None:
                    # the link first: an uploaded scene, then a pose (held in range)
                    with m.If(link.replace):
                        m.d.comb += [ld.replace.eq(1), link.replaced.eq(1)]
                        m.next = "LOAD"
                    with m.Elif(link.pose_valid):
                        m.d.comb += link.pose_taken.eq(1)
                        for offsets, pose in ((self.eye_offset, link.eye),
                                              (self.light_offset, link.light)):
                            for o, p in zip(offsets, pose):
                                m.d.sync += o.eq(in_box(p))
                        m.next = "RELOAD"
                with m.Elif(btn[4]) if link is not None else m.If(btn[4]):
                    m.d.sync += [o.eq(0) for o in self.eye_offset]
                    m.d.sync += [o.eq(0) for o in self.light_offset]
                    m.next = "RELOAD"
                with m.Elif(press2):
                    m.d.sync += self.mode.eq(Mux(self.mode == 2, 0, self.mode + 1))
                    m.next = "RELOAD"
                with m.Elif(btn[:4].any()):
                    with m.If(light_mode):
                        m.d.sync += [o.eq(n) for o, n in zip(self.light_offset, new)]
                    with m.Else():
                        m.d.sync += [o.eq(n) for o, n in zip(self.eye_offset, new)]
                    m.next = "RELOAD"
                with m.Else():
                    m.d.comb += rg.start.eq(1)
                    m.next = "RENDER"
            with m.State("RELOAD"):
                m.d.comb += ld.start.eq(1)
                m.next = "LOAD"
        return m
