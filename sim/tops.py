"""The simulated machine's two tops: the ray tracer with the frame buffer's writes and the
geometry engine's hit records brought out (:class:`EngineTop`), and the frame buffer with
the board's video pipeline (:class:`VideoTop`); the DVI lanes decoded back to pixels."""

import numpy as np

from amaranth import ClockDomain, DomainRenamer, Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from boards.ulx3s import plan_sdram_clocks
from crema_hw.errors import CremaError
from crema_hw.gateware.flashloader import FLASH_SCENE_OFFSET
from crema_hw.gateware.framebuffer import FrameBuffer
from crema_hw.gateware.sdramfb import (SDRAMFrameBuffer, connect_reader, connect_writer,
                                       hold_margin_for)
from crema_hw.gateware.video import MODE_640x480_60, VideoMode, VideoPipeline, frame_placement
from crema_hw.model import tmds_decode
from crema_hw.system import DEFAULT_RAY_MHZ, RayTracer

from .flashchip import FlashChip
from .sdramchip import SDRAMChip

__all__ = ["EngineTop", "VideoTop", "SDRAMPathTop", "SDRAMVideoTop", "capture_mode",
           "decode_dvi"]


def capture_mode(width, height):
    """The smallest video mode that shows a ``width`` x ``height`` frame (for pysim)."""
    return VideoMode(f"{width}x{height}", 25.0, width, 2, 2, 2, height, 1, 1, 1)


class EngineTop(wiring.Component):
    """Simulation top of the ray tracer (one clock): its frame-buffer writes and the
    geometry engine's hit records (``hit_seen`` in the clock a record goes to the shader,
    with the ray's ``hit_tag``, ``hit_valid``, ``hit_id`` and ``hit_lit``) as ports. A
    design with its scene in flash reads it from a :class:`~sim.flashchip.FlashChip`
    holding the design's image at :data:`~crema_hw.gateware.flashloader.FLASH_SCENE_OFFSET`."""

    def __init__(self, design):
        self.design = design
        self.engine = RayTracer(design)
        aw = len(self.engine.pixels.addr)
        self.cd_sync = ClockDomain("sync")
        hits = self.engine.grid.hits.payload.shape()
        super().__init__({"frame_done": Out(1), "fb_we": Out(1), "fb_addr": Out(aw),
                          "fb_data": Out(16), "hit_seen": Out(1),
                          "hit_tag": Out(hits["tag"].shape), "hit_valid": Out(1),
                          "hit_id": Out(hits["hit"].shape["id"].shape), "hit_lit": Out(1)})

    @property
    def ports(self):
        return [self.frame_done, self.fb_we, self.fb_addr, self.fb_data, self.hit_seen,
                self.hit_tag, self.hit_valid, self.hit_id, self.hit_lit, self.cd_sync.clk,
                self.cd_sync.rst]

    def elaborate(self, platform):
        m = Module()
        m.domains += self.cd_sync
        m.submodules.engine = eng = self.engine
        if eng.double_buffered:
            # (the frame is taken from the writes; the SDRAM's path is the video top's)
            m.d.comb += [eng.fb_ready.eq(1), eng.hold.eq(0)]
        if self.design.scene_in == "flash":
            # the board's configuration flash, the image at its offset
            m.submodules.flash = chip = FlashChip(self.design.words, FLASH_SCENE_OFFSET)
            m.d.comb += [chip.cs.eq(eng.flash.cs), chip.sck.eq(eng.flash.sck),
                         chip.copi.eq(eng.flash.copi), eng.flash.cipo.eq(chip.cipo)]
        px = eng.pixels
        m.d.comb += [self.frame_done.eq(eng.frame_done), self.fb_we.eq(px.en),
                     self.fb_addr.eq(px.addr), self.fb_data.eq(px.data)]
        # the geometry engine's hit records, as the shader takes them: which triangle each
        # ray met and whether its hit point is lit (the pixels alone hide an id error
        # between two triangles of one colour)
        hits = eng.grid.hits
        m.d.comb += [self.hit_seen.eq(hits.valid), self.hit_tag.eq(hits.payload.tag),
                     self.hit_valid.eq(hits.payload.hit.valid),
                     self.hit_id.eq(hits.payload.hit.id), self.hit_lit.eq(hits.payload.lit)]
        return m


class VideoTop(wiring.Component):
    """Simulation top of the video path (one clock, the pixel clock): the frame buffer and
    the board's :class:`VideoPipeline`, with the frame buffer's write port and the DVI
    lanes (and where their symbols came from) as ports."""

    def __init__(self, width, height, mode=MODE_640x480_60):
        self.width, self.height, self.mode = width, height, mode
        self.fb = FrameBuffer(width, height, write_domain="sync", read_domain="sync")
        self.video = VideoPipeline(mode, frame=(width, height))
        self.cd_sync = ClockDomain("sync")
        super().__init__({
            "we": In(1), "waddr": In(range(width * height)), "wdata": In(16),
            "lane0": Out(10), "lane1": Out(10), "lane2": Out(10), "de": Out(1),
            "vx": Out(range(mode.h_total)), "vy": Out(range(mode.v_total)),
        })

    @property
    def ports(self):
        return [self.we, self.waddr, self.wdata, self.lane0, self.lane1, self.lane2, self.de,
                self.vx, self.vy, self.cd_sync.clk, self.cd_sync.rst]

    def elaborate(self, platform):
        m = Module()
        m.domains += self.cd_sync
        m.submodules.fb = fb = self.fb
        m.submodules.video = video = self.video
        m.d.comb += [fb.write.en.eq(self.we), fb.write.addr.eq(self.waddr),
                     fb.write.data.eq(self.wdata)]
        wiring.connect(m, video.fb, fb.read)
        _show(m, self, video)
        return m


def _show(m, top, video):
    """A video top's ports: the DVI lanes, and where their symbols came from."""
    m.d.comb += [top.lane0.eq(video.lanes[0]), top.lane1.eq(video.lanes[1]),
                 top.lane2.eq(video.lanes[2]), top.de.eq(video.de), top.vx.eq(video.x),
                 top.vy.eq(video.y)]


def decode_dvi(lanes, design, mode):
    """Decode captured (x, y, lane0, lane1, lane2) symbols into the frame-buffer image."""
    scale, x0, y0 = frame_placement(design.width, design.height, mode)
    img = np.zeros((design.height, design.width, 3), np.uint8)
    seen = np.zeros((design.height, design.width), bool)
    cache = {}

    def dec(w):
        if w not in cache:
            kind, v = tmds_decode(w)
            if kind != "data":
                raise CremaError(f"DVI capture: control symbol {w:#x} during active video")
            cache[w] = v
        return cache[w]
    for x, y, l0, l1, l2 in lanes:
        fx, fy = (x - x0) // scale, (y - y0) // scale
        if 0 <= fx < design.width and 0 <= fy < design.height and x >= x0 and y >= y0:
            rgb = (dec(l2), dec(l1), dec(l0))
            if seen[fy, fx] and tuple(img[fy, fx]) != rgb:
                raise CremaError(f"DVI capture: pixel ({fx}, {fy}) shown in two colours")
            img[fy, fx] = rgb
            seen[fy, fx] = True
    if not seen.all():
        raise CremaError("DVI capture: some frame-buffer pixels never appeared")
    return img


# --------------------------------------------------------------------------- pysim


class SDRAMPathTop(wiring.Component):
    """The ray tracer, the double-buffered SDRAM frame buffer and the board's video
    pipeline reading it row by row, in three clocks (``sync`` the ray tracer's, ``pixel``
    the video's, ``sdram`` the controller's); the controller's pins go to an SDRAM model
    (``fb.ctrl``) and the DVI lanes with where their symbols came from are ports.

    Members
    -------
    lane0, lane1, lane2 : Out(10)
    de, vx, vy : Out
    """

    def __init__(self, design, mode, *, sdram_mhz=100.0, power_up_ns=None):
        self.design, self.mode = design, mode
        self.engine = RayTracer(design, double_buffered=True)
        self.fb = SDRAMFrameBuffer(design.width, design.height, clock_mhz=sdram_mhz,
                                   power_up_ns=power_up_ns, write_domain="sync",
                                   read_domain="pixel", hold_margin=hold_margin_for(design.units))
        self.video = VideoPipeline(mode, frame=(design.width, design.height), line_buffer=True)
        super().__init__({"lane0": Out(10), "lane1": Out(10), "lane2": Out(10), "de": Out(1),
                          "vx": Out(range(mode.h_total)), "vy": Out(range(mode.v_total))})

    def elaborate(self, platform):
        m = Module()
        m.domains.pixel = ClockDomain()
        m.domains.sdram = ClockDomain()
        m.submodules.engine = eng = self.engine
        m.submodules.fb = fb = self.fb
        m.submodules.video = video = DomainRenamer("pixel")(self.video)
        if self.design.scene_in == "flash":
            m.submodules.flash = chip = FlashChip(self.design.words, FLASH_SCENE_OFFSET)
            m.d.comb += [chip.cs.eq(eng.flash.cs), chip.sck.eq(eng.flash.sck),
                         chip.copi.eq(eng.flash.copi), eng.flash.cipo.eq(chip.cipo)]
        connect_writer(m, fb, eng)
        connect_reader(m, fb, video)
        _show(m, self, video)
        return m


class SDRAMVideoTop(wiring.Component):
    """Simulation top of the video path of a design with its frame in the SDRAM (for
    CXXRTL): the :class:`SDRAMFrameBuffer` with its controller in the ray clock (``sync``,
    as on the board) on a gateware part (:class:`~sim.sdramchip.SDRAMChip`), and the
    board's :class:`VideoPipeline` reading it row by row in the pixel clock (``pixel``);
    the read data comes back the board's :attr:`read_delay` clocks late, as the board's
    clocking plans it (:func:`boards.sdram.plan_sdram_io`).
    The frame buffer's writes, ``frame_done``, ``ready``, ``swapped`` and ``overflow``
    and the DVI lanes (with where their symbols came from) are ports; the ray clock is
    :attr:`clock_ratio` pixel clocks (the simulation's driver ticks them together)."""

    def __init__(self, design, mode=MODE_640x480_60, *, sdram_mhz=DEFAULT_RAY_MHZ):
        w, h = design.width, design.height
        self.width, self.height, self.mode = w, h, mode
        ratio = sdram_mhz / mode.pixel_mhz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"the ray clock ({sdram_mhz} MHz) must be a whole multiple of "
                             f"the pixel clock ({mode.pixel_mhz} MHz) in this simulation")
        self.clock_ratio = round(ratio)
        # the read path's clocks as the board's clocking plan has them
        self.read_delay = plan_sdram_clocks(sdram_mhz, mode)[1].read_delay
        self.fb = SDRAMFrameBuffer(w, h, clock_mhz=sdram_mhz, write_domain="sync",
                                   read_domain="pixel", read_delay=self.read_delay,
                                   hold_margin=hold_margin_for(design.units))
        self.chip = SDRAMChip(self.fb.ctrl, 2 << self.fb.addr_width, delay=self.read_delay)
        self.video = VideoPipeline(mode, frame=(w, h), line_buffer=True)
        self.cd_sync, self.cd_pixel = ClockDomain("sync"), ClockDomain("pixel")
        super().__init__({
            "we": In(1), "waddr": In(self.fb.addr_width), "wdata": In(16),
            "frame_done": In(1), "ready": Out(1), "swapped": Out(1), "overflow": Out(1),
            "hold": Out(1),
            "lane0": Out(10), "lane1": Out(10), "lane2": Out(10), "de": Out(1),
            "vx": Out(range(mode.h_total)), "vy": Out(range(mode.v_total))})

    @property
    def ports(self):
        return [self.we, self.waddr, self.wdata, self.frame_done, self.ready, self.swapped,
                self.overflow, self.hold, self.lane0, self.lane1, self.lane2, self.de, self.vx, self.vy,
                self.cd_sync.clk, self.cd_sync.rst, self.cd_pixel.clk, self.cd_pixel.rst]

    def elaborate(self, platform):
        m = Module()
        m.domains += [self.cd_sync, self.cd_pixel]
        on_ray_clock = DomainRenamer({"sdram": "sync"})
        m.submodules.fb = fb = on_ray_clock(self.fb)
        m.submodules.chip = self.chip             # (its domain sync, the ray clock)
        m.submodules.video = video = DomainRenamer("pixel")(self.video)
        c = self.fb.ctrl
        m.d.comb += [getattr(self.chip, n).eq(getattr(c, n)) for n in
                     ("cs_n", "ras_n", "cas_n", "we_n", "ba", "a", "dqm", "dq_o")]
        m.d.comb += c.dq_i.eq(self.chip.dq_i)
        m.d.comb += [fb.write.en.eq(self.we), fb.write.addr.eq(self.waddr),
                     fb.write.data.eq(self.wdata), fb.frame_done.eq(self.frame_done),
                     self.ready.eq(fb.ready), self.swapped.eq(fb.swapped),
                     self.overflow.eq(fb.overflow), self.hold.eq(fb.hold)]
        connect_reader(m, fb, video)
        _show(m, self, video)
        return m
