"""The whole machine (paper Figure 1): scene ROM and loader -> camera (ray generator) ->
nano-processor grid -> selector tree -> shader -> frame buffer (-> video, in ``boards``).

:class:`RayTracer` is the part in the ray tracer's clock; :func:`design_for_scene` sizes
it to a scene (or builds a capacity design) and is shared by the bitstream build
(``crema_hw.build``) and the simulated frame dumps (``sim.frame``).
"""

import dataclasses
from dataclasses import dataclass

import numpy as np
from amaranth import Module, Signal, signed, Mux
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .errors import CremaError
from .gateware.grid import Grid
from .gateware.loader import SceneLoader
from .gateware.raygen import RayGenerator
from .gateware.records import vec3
from .gateware.shader import Shader
from .rom import HEADER_WORDS, SLOT_WORDS, encode, rom_from_scene
from .widths import GridConfig, Widths, capacity_widths, derive_widths

__all__ = ["Design", "design_for_scene", "RayTracer", "CAMERA_RANGE"]

#: Camera control: the buttons move the eye by up to this share of the grid's half extent
#: on each axis; the widths cover every such eye.
CAMERA_RANGE = 1 / 16


@dataclass
class Design:
    """A sized ray-tracer design and the scene it was built for.

    Members
    -------
    qscene : the quantised scene (padded to ``config.n_slots``)
    config : GridConfig
    macs : MACs per nano processor
    compare_bits : selector narrowing (None = exact)
    m_width, o_width : shader constant widths
    eye_range : grid units the camera may move from the ROM's eye, per axis
    words : the scene ROM image
    """
    qscene: object
    config: GridConfig
    macs: int
    compare_bits: object
    m_width: int
    o_width: int
    eye_range: int
    words: list

    @property
    def clocks_per_ray(self):
        """K of the grid this design builds (see :attr:`Grid.clocks_per_ray`)."""
        from .gateware.nano import NanoProcessor
        from .gateware.selector import selector_latency
        return max(NanoProcessor.timing(self.macs)[0], selector_latency(1, 1, 2))

    @property
    def width(self):
        return self.qscene.width

    @property
    def height(self):
        return self.qscene.height

    @property
    def triangle_capacity(self):
        return len(self.words) - HEADER_WORDS - self.config.n_slots * SLOT_WORDS - 1

    def facts(self):
        """The report fields that describe the design."""
        return dict(rom_words=len(self.words), triangle_ids=self.triangle_capacity,
                    frac_bits=self.qscene.rays.frac_bits,slots=self.config.n_slots, triangles=2 * self.config.n_slots,
                    scene_triangles=self.qscene.n_used, coord_bits=self.config.coord_bits,
                    dir_bits=self.config.dir_bits, clocks_per_ray=self.clocks_per_ray,
                    macs_per_np=self.macs, width=self.width, height=self.height,
                    widths=self.config.widths.as_dict(), eye_range=self.eye_range,
                    shader_widths={"m": self.m_width, "o": self.o_width})


def _widest(a, b):
    return Widths(**{k: max(getattr(a, k), getattr(b, k)) for k in a.as_dict()})


def design_for_scene(fscene, *, n_slots=None, capacity=None, macs=1, compare_bits=None,
                     eye_range=CAMERA_RANGE):
    """Size a design: grid and widths from the scene (camera box = eye +- ``eye_range`` of
    the grid), or ``capacity=(slots, coord_bits, dir_bits)`` for worst-case widths."""
    from .scene import quantise
    if capacity is not None:
        n_slots, cb, db = capacity
        if cb != fscene.coord_bits or db != fscene.dir_bits:
            fscene = dataclasses.replace(fscene, coord_bits=cb, dir_bits=db)
    qs = quantise(fscene, n_slots=n_slots)
    rng = max(1, int(((1 << (fscene.coord_bits - 1)) - 1) * eye_range))
    lim = (1 << (fscene.coord_bits - 1)) - 1
    lo = np.clip(qs.eye - rng, -lim, lim)
    hi = np.clip(qs.eye + rng, -lim, lim)
    qbox = dataclasses.replace(qs, eye_box=(tuple(int(v) for v in lo), tuple(int(v) for v in hi)))
    if capacity is not None:
        widths = capacity_widths(fscene.coord_bits, fscene.dir_bits, qs.id_bits)
    else:
        # the eye may move within the box; the directions stay those of the camera
        w_box = derive_widths(qbox)
        w_fix = derive_widths(qs)
        widths = dataclasses.replace(w_box, d=w_fix.d)
        widths = _widest(widths, w_fix)
        # directions are the ROM's, so D keeps its exact range; s and b depend on it
        # through the box bound already computed for the full direction cube
    m, o, g = qs.depth_params
    if g > Shader.G_MAX:
        raise CremaError(f"depth shading needs g = {g} > {Shader.G_MAX}")
    config = GridConfig(qs.n_slots, widths, fscene.coord_bits, fscene.dir_bits)
    words = encode(rom_from_scene(qs, widths))
    capacity_words = rom_capacity(qs.n_slots, max(qs.n_triangles, 2 * qs.n_slots))
    words = words + [0] * (capacity_words - len(words))
    return Design(qs, config, macs, compare_bits, max(16, m.bit_length() + 1),
                  max(24, o.bit_length() + 1), rng, words)


def rom_capacity(n_slots, n_triangles):
    """Words of the scene ROM in a design: header, slots, triangle table, CRC. Images of
    smaller scenes are padded with zeros, so any scene that fits can be swapped in."""
    return HEADER_WORDS + n_slots * SLOT_WORDS + n_triangles + 1


class RayTracer(wiring.Component):
    """Everything in the ray tracer's clock: ROM, loader, camera, grid, tree, shader,
    frame buffer (written here, read in the ``pixel`` domain through :attr:`fb_read`).

    It renders frame after frame. The buttons (up, down, left, right, fire) move the eye
    along z and x by a step per frame within the design's camera range (fire: back to the
    ROM's eye); a move re-runs the per-frame setup of every nano processor.

    Members
    -------
    buttons : In(5)
    frame_done : Out(1)
        Pulses when a frame is complete in the frame buffer.
    frames : Out(16)
        Frames rendered.
    eye_offset : Out(vec3)
    """

    def __init__(self, design, *, fb_domain="pixel"):
        self.design = design
        d = design
        w = d.config.widths
        self.grid = Grid(d.config, macs=d.macs, compare_bits=d.compare_bits,
                         tag_width=max(1, (d.width * d.height - 1).bit_length()))
        self.loader = SceneLoader(d.words, d.config.n_slots, w.coord)
        self.fb = Memory(shape=16, depth=d.width * d.height, init=[])
        self.fb_read = self.fb.read_port(domain=fb_domain)
        self._fb_write = self.fb.write_port()
        super().__init__({"buttons": In(5), "frame_done": Out(1), "frames": Out(16),
                          "eye_offset": Out(vec3(signed(w.coord)))})

    @property
    def clocks_per_ray(self):
        return self.grid.clocks_per_ray

    def elaborate(self, platform):
        m = Module()
        d = self.design
        w = d.config.widths
        qs = d.qscene
        m.submodules.grid = grid = self.grid
        m.submodules.loader = ld = self.loader
        m.submodules.fb = self.fb
        m.submodules.raygen = rg = RayGenerator(d.width, d.height, qs.rays.frac_bits, w.d)
        tag_w = len(grid.res_tag)
        m.submodules.shader = sh = Shader(w.a, w.b, w.id, tag_w, m_width=d.m_width,
                                          o_width=d.o_width)
        m.d.comb += [grid.load_en.eq(ld.load_en), grid.load_slot.eq(ld.load_slot),
                     grid.load_word.eq(ld.load_word), grid.load_data.eq(ld.load_data),
                     grid.setup.eq(ld.setup), ld.grid_busy.eq(grid.busy),
                     grid.eye.eq(ld.eye), rg.d0.eq(ld.d0), rg.du.eq(ld.du), rg.dv.eq(ld.dv),
                     grid.ray_valid.eq(rg.valid), rg.ready.eq(grid.ray_ready),
                     grid.ray_d.eq(rg.d), grid.ray_tag.eq(rg.tag),
                     ld.eye_offset.eq(self.eye_offset)]
        # shader: triangle colours from the ROM's triangle table (second read port)
        table = HEADER_WORDS + d.config.n_slots * SLOT_WORDS
        m.d.comb += [sh.in_valid.eq(grid.res_valid), sh.hit.eq(grid.res), sh.tag.eq(grid.res_tag),
                     sh.depth_mode.eq(ld.shading), sh.depth_m.eq(ld.depth_m),
                     sh.depth_o.eq(ld.depth_o), sh.depth_g.eq(ld.depth_g),
                     sh.background.eq(ld.background),
                     ld.aux.addr.eq(table + Mux(sh.colour_addr < d.triangle_capacity,
                                                sh.colour_addr, 0)),
                     sh.colour_data.eq(ld.aux.data)]
        wp = self._fb_write
        m.d.comb += [wp.addr.eq(sh.out_tag), wp.data.eq(sh.pixel), wp.en.eq(sh.out_valid)]
        last_pixel = d.width * d.height - 1

        # camera control: buttons sampled once per frame
        btn = Signal(5)
        m.d.sync += btn.eq(self.buttons)
        step = max(1, d.eye_range // 16)
        moved = Signal()
        with m.FSM():
            with m.State("BOOT"):
                m.d.comb += ld.start.eq(1)
                m.next = "LOAD"
            with m.State("LOAD"):
                with m.If(ld.done):
                    m.d.comb += rg.start.eq(1)
                    m.next = "RENDER"
            with m.State("RENDER"):
                with m.If(sh.out_valid & (sh.out_tag == last_pixel)):
                    m.d.comb += self.frame_done.eq(1)
                    m.d.sync += self.frames.eq(self.frames + 1)
                    m.next = "CAMERA"
            with m.State("CAMERA"):
                offs = [self.eye_offset[c] for c in range(3)]
                new = [Signal(signed(w.coord), name=f"new_off{c}") for c in range(3)]
                # x: left/right, z: down/up
                for c, (minus, plus) in ((0, (2, 3)), (2, (1, 0))):
                    nxt = offs[c] + Mux(btn[plus], step, 0) - Mux(btn[minus], step, 0)
                    m.d.comb += new[c].eq(Mux(nxt > d.eye_range, d.eye_range,
                                              Mux(nxt < -d.eye_range, -d.eye_range, nxt)))
                m.d.comb += new[1].eq(offs[1])
                with m.If(btn[4]):
                    m.d.sync += [o.eq(0) for o in offs]
                    m.next = "RELOAD"
                with m.Elif(btn[:4].any()):
                    m.d.sync += [o.eq(n) for o, n in zip(offs, new)]
                    m.next = "RELOAD"
                with m.Else():
                    m.d.comb += rg.start.eq(1)
                    m.next = "RENDER"
            with m.State("RELOAD"):
                m.d.comb += ld.start.eq(1)
                m.next = "LOAD"
        return m


def build_engine(args):
    """For ``crema_hw.build``: the board top with the ray tracer, and its report facts."""
    from boards.ulx3s import ULX3STop
    from .flow import DEVICE_RESOURCES
    from .gateware.shader import FrameBufferReader
    from .gateware.video import MODE_640x480_60
    from .resources import check_fits
    from .scene import load_scene
    capacity = None
    if any(v is not None for v in (args.slots, args.coord_bits, args.dir_bits)):
        if None in (args.slots, args.coord_bits, args.dir_bits):
            raise CremaError("a capacity design needs all of --slots, --coord-bits, --dir-bits")
        capacity = (args.slots, args.coord_bits, args.dir_bits)
    fs = load_scene(args.scene)
    design = design_for_scene(fs, capacity=capacity, macs=args.macs)
    if not getattr(args, "no_fit_check", False):
        check_fits(design, args.variant)
    engine = RayTracer(design)
    reader = FrameBufferReader(design.width, design.height, MODE_640x480_60)
    top = ULX3STop(ray_mhz=args.ray_mhz, picture=reader, engine=engine)
    ray_mhz = top.clocks_mhz["sync"]
    facts = design.facts()
    facts["design"] = "ray tracer" + (" (capacity)" if capacity else "")
    facts["scene"] = fs.source
    return top, facts
