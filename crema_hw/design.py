"""A design for a scene: what is built (:class:`Design`: the quantised scene, the widths,
the engine and its size, the ROM image and its tables) and the choice of it
(:func:`design_for_scene`), shared by the bitstream build (``crema_hw.build``), the
simulated frame dumps (``sim.frame``) and the measuring tools. The design's facts (clocks
of a frame, tests a frame, widths) are what its records' modeled figures come from."""

import collections
import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from . import model
from .errors import CremaError
from .flow import DEVICE_RESOURCES
from .gateware.cullunit import CullUnit
from .gateware.grid import Grid, GridTiming
from .gateware.rayunit import RayUnit
from .gateware.stream import StreamEngine
from .gateware.streamtiming import (MAX_CLUSTERS, MAX_FRAME_CLUSTERS, engine_drain,
                                    queue_drain, queue_timing, tile_clocks)
from .model.cull import frame_masks
from .model.shadowcull import hit_offsets, tile_offsets, tile_shadow_masks
from .model.stream import stream_clocks
from .resources import stream_multipliers
from .rom import (HEADER_WORDS, cull_row_words, cull_table_rows, design_tag, ecpbram_clash,
                  encode, header_field, rom_capacity, rom_from_scene, shader_widths, whiten)
from .gateware.shader import Shader
from .scene import cull as scene_cull
from .scene import quantise
from .scene.tiles import cull_planes, tile_pixels, tile_shape
from .spec import SLOT_WORDS, ray_directions
from .widths import GridConfig, Widths, capacity_widths, derive_shadow_widths, derive_widths

__all__ = ["Design", "design_for_scene", "rom_capacity", "rom_masks", "CAMERA_RANGE",
           "STREAM_UNITS", "STREAM_CLUSTER", "FRAME_CLUSTER"]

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
    macs : MACs per nano processor (grid) or per ray unit (streaming engine)
    compare_bits : selector narrowing (None = exact)
    m_width, o_width : shader constant widths
    eye_range : grid units the camera may move from the ROM's eye, per axis
    words : the scene ROM image
    tag : the design's ROM format tag (``crema_hw.rom.design_tag``), which the loader checks
    engine : ``"grid"`` (one nano processor per slot) or ``"stream"`` (ray units and the
        slot-table stream, :class:`~crema_hw.gateware.StreamEngine`)
    units, cluster : the streaming engine's ray units and slots per cluster (0 for a grid)
    masks : which clusters each tile streams (tiles x clusters, tiles in the order of
        :attr:`tile_order`) at the ROM's eye, None for no culling: with ``planes`` the
        per-frame cull's (:func:`crema_hw.model.cull.frame_masks`), else the ROM's table
    planes : the tiles' side planes of the per-frame cull on the chip
        (:class:`~crema_hw.scene.tiles.CullPlanes`), None where the ROM holds the table
    shadow : the shadow pass's widths (:class:`~crema_hw.widths.ShadowWidths`) where the
        design casts shadows (streaming engine only), else None
    scene_in : where the board keeps the scene image: ``"rom"``, block RAM (the image in
        the bitstream, :class:`~crema_hw.gateware.loader.SceneLoader`), or ``"flash"``, the
        SPI configuration flash beside the bitstream
        (:class:`~crema_hw.gateware.flashloader.FlashSceneLoader`, a colour table on chip)
    frame_in : where the board keeps the frame: ``"bram"`` (block RAM, one frame) or
        ``"sdram"`` (two frames in the SDRAM, :mod:`crema_hw.gateware.sdramfb`)
    retime : (one-MAC ray units) their compare's MAC with a register on each side of its
        multiplier, where the design takes more than :data:`RETIME_DSP_SHARE` of the
        largest die's multipliers
    """
    qscene: object
    config: GridConfig
    macs: int
    compare_bits: object
    m_width: int
    o_width: int
    eye_range: int
    words: list
    tag: int = 0
    engine: str = "grid"
    units: int = 0
    cluster: int = 0
    masks: object = None
    shadow: object = None
    planes: object = None
    retime: bool = False
    scene_in: str = "rom"
    frame_in: str = "bram"

    @property
    def tile_shape(self):
        """``(tile_w, tile_h)`` of the streaming engine's tiles (strips of ``units``
        pixels where the ROM holds the cull table)."""
        if self.planes is not None:
            return self.planes.tile_w, self.planes.tile_h
        return max(1, self.units), 1

    @property
    def tile_order(self):
        """The pixel addresses in the order the ray generator visits them (tile by tile,
        :func:`crema_hw.scene.tiles.tile_pixels`)."""
        return tile_pixels(self.width, self.height, *self.tile_shape).reshape(-1)

    @property
    def rom_masks(self):
        """The tile rows of the cull table in the ROM (:func:`rom_masks`)."""
        return rom_masks(self.masks, self.planes)

    @property
    def cull_cycles(self):
        """Clocks of the per-frame cull on the chip (0 without): part of every frame's
        setup, beside the slot tables'."""
        if self.planes is None:
            return 0
        return CullUnit.cycles_for(self.planes, self.config.n_slots // self.cluster)

    @property
    def shadows(self):
        """The design casts shadows from the scene's point light."""
        return self.shadow is not None

    @property
    def timing(self):
        """The :class:`~crema_hw.gateware.GridTiming` of the grid this design builds."""
        return GridTiming.plan(self.config.n_slots, self.config.widths, macs=self.macs,
                               compare_bits=self.compare_bits)

    @property
    def clocks_per_ray(self):
        """Clocks per ray: the grid's K, or the streaming engine's frame clocks over the
        frame's rays (an average)."""
        if self.engine == "stream":
            return self.frame_clocks / self.pixels
        return self.timing.clocks_per_ray

    def engine_component(self, tag_width):
        """The geometry engine this design builds (a :class:`Grid` or a
        :class:`StreamEngine`)."""
        if self.engine == "stream":
            kw = {} if self.macs == 1 else {"macs": self.macs}
            return StreamEngine(self.config, units=self.units, cluster=self.cluster,
                                masks=None if self.planes is not None else self.masks,
                                tag_width=tag_width, shadow=self.shadow,
                                planes=self.planes, retime=self.retime, **kw)
        return Grid(self.config, macs=self.macs, compare_bits=self.compare_bits,
                    tag_width=tag_width)

    @property
    def frame_clocks(self):
        """Modeled clocks of one frame's rays (after the setup): the grid's K per ray, or
        the streaming engine's tiles (:meth:`StreamEngine.tile_clocks` of each tile's
        cull-table row, with the shadow pass where the design casts shadows; checked
        against simulated frames)."""
        return self.frame_clocks_with(shadows=self.shadows)

    def frame_clocks_with(self, *, shadows):
        """:attr:`frame_clocks` of a frame with or without its shadow pass (the board's
        toggle); the same for a design that casts no shadows. The shadow pass of a tile
        streams the clusters of its shadow mask, which depends on what the tile's rays hit:
        they are those of the ROM's eye and light (:attr:`shadow_clusters`; a tile
        without a hit skips its shadow cull's sweep, :attr:`shadow_tile_hits`)."""
        if self.engine != "stream":
            return self.pixels * self.clocks_per_ray
        if self.macs != 1:
            return self._queued_frame_clocks()
        w = self.config.widths
        prim = self.masks.sum(axis=1)
        n_clusters = self.config.n_slots // self.cluster
        if shadows and self.shadows:      # each tile's named clusters (their order counts)
            kinds = collections.Counter(
                (int(c), bool(h), tuple(np.flatnonzero(row)))
                for c, h, row in zip(prim, self.shadow_tile_hits, self.shadow_cluster_masks))
        else:
            kinds = collections.Counter((int(c), False, None) for c in prim)
        return (int(sum(n * tile_clocks(w, self.units, self.cluster, c, self.shadow, named,
                                        n_clusters=n_clusters, shadow_hit=h,
                                        shadow_cull=self.planes is not None,
                                        retime=self.retime)
                        for (c, h, named), n in kinds.items()))
                + engine_drain(w, self.shadow, self.retime) + self.units)

    @functools.cached_property
    def queue_clocks(self):
        """(three MACs a ray unit) The clocks the units' hit queues add to a frame at the
        ROM's eye: the golden twin of the queues and the stream's hold
        (:func:`crema_hw.model.stream.stream_clocks`)."""
        qs = self.qscene
        timing = queue_timing(self.config.widths, self.units, self.cluster, macs=self.macs)
        return stream_clocks(qs.slots, qs.slot_ids, qs.eye,
                             ray_directions(qs.rays)[self.tile_order], self.masks, self.units,
                             self.cluster, timing)

    def _queued_frame_clocks(self):
        """:attr:`frame_clocks` with three MACs a unit (no shadows): each tile's count
        without queues, the queues' twin (:attr:`queue_clocks`), the last drain and the
        output chain."""
        w = self.config.widths
        clusters, counts = np.unique(self.masks.sum(axis=1), return_counts=True)
        return (int(sum(int(n) * tile_clocks(w, self.units, self.cluster, int(c),
                                             macs=self.macs)
                        for c, n in zip(clusters, counts)))
                + self.queue_clocks + queue_drain(w, self.units, macs=self.macs) + self.units)

    @functools.cached_property
    def _shadow_cull(self):
        """(shadows) The per-tile shadow cull at the ROM's eye and light: the model's
        primary hits, their hit-point boxes, each tile's box and the clusters whose box
        meets its hull with the light (:mod:`crema_hw.model.shadowcull`)."""
        qs = self.qscene
        d = model.ray_directions(qs.rays)[self.tile_order]
        hit = model.trace(qs.slots, qs.slot_ids, qs.eye, d)
        ds = model.shadow_directions(hit, d, qs.eye, qs.light)
        lo = hit_offsets(ds, hit.b, hit.valid, self.shadow.offset)
        h_lo, h_hi, tile_hit = tile_offsets(lo, hit.valid, self.units)
        boxes = scene_cull.cluster_boxes(qs.slots, qs.slot_ids, self.cluster)
        return tile_shadow_masks(boxes, qs.light, h_lo, h_hi, tile_hit), tile_hit

    @property
    def shadow_cluster_masks(self):
        """Which clusters each tile's shadow pass streams for the ROM's eye and light
        (:func:`~crema_hw.model.shadowcull.tile_shadow_masks`; every cluster for every
        tile without the per-frame cull; none without shadows)."""
        n_tiles = self.pixels // max(1, self.units)
        if not self.shadows:
            return np.zeros((n_tiles, 1), bool)
        if self.planes is None:
            return np.ones((n_tiles, self.config.n_slots // self.cluster), bool)
        return self._shadow_cull[0]

    @property
    def shadow_tile_hits(self):
        """(shadows) Which tiles have a hit, at the ROM's eye (every tile counts as one
        without the per-frame cull: its shadow pass streams every cluster)."""
        if self.planes is None:
            return np.ones(self.pixels // max(1, self.units), bool)
        return self._shadow_cull[1]

    @property
    def shadow_clusters(self):
        """Clusters each tile's shadow pass streams (:attr:`shadow_cluster_masks`)."""
        return self.shadow_cluster_masks.sum(axis=1).astype(np.int64)

    @property
    def tests_per_frame(self):
        """Ray-triangle tests executed per frame (two per slot a ray meets)."""
        if self.engine != "stream":
            return 2 * self.pixels * self.config.n_slots
        n_tiles = self.pixels // self.units
        cl = (np.full(n_tiles, self.config.n_slots // self.cluster) if self.masks is None
              else self.masks.sum(axis=1))
        tests = int(2 * self.units * self.cluster * cl.sum())
        if self.shadows:            # the shadow pass: the slots of each tile's shadow mask
            tests += int(2 * self.units * self.cluster * self.shadow_clusters.sum())
        return tests

    @property
    def used_tests_per_frame(self):
        """The tests of :attr:`tests_per_frame` against triangles of the scene; the rest
        meet the empty halves and padding slots that fill the last clusters (and the
        grid's spare processors)."""
        used = self.qscene.slot_ids >= 0                 # (slots, 2)
        if self.engine != "stream":
            return int(self.pixels * used.sum())
        per_cluster = used.reshape(-1, 2 * self.cluster).sum(axis=1)
        n_tiles = self.pixels // self.units
        masks = (np.ones((n_tiles, len(per_cluster)), bool) if self.masks is None
                 else self.masks)
        tests = int(self.units * (masks @ per_cluster).sum())
        if self.shadows:
            tests += int(self.units * (self.shadow_cluster_masks @ per_cluster).sum())
        return tests

    @property
    def pixels(self):
        return self.width * self.height

    @property
    def width(self):
        return self.qscene.width

    @property
    def height(self):
        return self.qscene.height

    @property
    def cull_shape(self):
        """``(rows, row words, units, cluster)`` of the cull table in the ROM (zeros for
        a grid); its rows are the tiles' and (shadows) the shadow table's."""
        if self.masks is None:
            return (0, 0, 0, 0)
        rows = cull_table_rows(self.rom_masks.shape[0], self.masks.shape[1], False)
        return (rows, cull_row_words(self.masks.shape[1]), self.units, self.cluster)

    @property
    def triangle_capacity(self):
        rows, wpr, _, _ = self.cull_shape
        if self.shadows:
            return self.dark_table - self.colour_table
        return (len(self.words) - HEADER_WORDS - self.config.n_slots * SLOT_WORDS
                - rows * wpr - 1)

    @property
    def colour_table(self):
        rows, wpr, _, _ = self.cull_shape
        return HEADER_WORDS + self.config.n_slots * SLOT_WORDS + rows * wpr

    @property
    def colour_entries(self):
        """Triangle ids a colour table on the chip holds (a flash design): every id the
        slots can name, at most the image's :attr:`triangle_capacity`."""
        return min(self.triangle_capacity,
                   max(int(self.qscene.n_triangles), 2 * self.config.n_slots))

    @property
    def dark_table(self):
        """Word address of the dark table (shadows), else None."""
        if not self.shadows:
            return None
        return header_field(self.words, "dark_at")

    def facts(self):
        """The report fields that describe the design."""
        return dict(rom_words=len(self.words), triangle_ids=self.triangle_capacity,
                    frac_bits=self.qscene.rays.frac_bits, slots=self.config.n_slots,
                    triangles=2 * self.config.n_slots,
                    scene_triangles=self.qscene.n_used, coord_bits=self.config.coord_bits,
                    dir_bits=self.config.dir_bits, clocks_per_ray=self.clocks_per_ray,
                    macs_per_np=self.macs, width=self.width, height=self.height,
                    engine=self.engine, units=self.units, cluster=self.cluster,
                    **({"retime": True} if self.retime else {}),
                    **({"scene_in": self.scene_in} if self.scene_in != "rom" else {}),
                    **({"frame_in": self.frame_in} if self.frame_in != "bram" else {}),
                    shadows=self.shadows,
                    shadow_widths=self.shadow.as_dict() if self.shadows else None,
                    frame_clocks_without_shadows=self.frame_clocks_with(shadows=False),
                    culled=bool(self.masks is not None and not self.masks.all()),
                    rom_whitened=True,
                    rom_swappable=not self.shadows and ecpbram_clash(whiten(self.words)) is None,
                    cull_rows=self.cull_shape[0], frame_clocks=self.frame_clocks,
                    frame_cull=self.planes.as_dict() if self.planes is not None else None,
                    cull_cycles=self.cull_cycles,
                    tests_per_frame=self.tests_per_frame,
                    used_tests_per_frame=self.used_tests_per_frame,
                    **({"queue_clocks": self.queue_clocks}
                       if self.engine == "stream" and self.macs != 1 else {}),
                    widths=self.config.widths.as_dict(), eye_range=self.eye_range,
                    shader_widths={"m": self.m_width, "o": self.o_width})


def rom_masks(masks, planes):
    """The tile rows of a streaming design's cull table in its ROM: its masks, or none
    where the cull is worked out on the chip (``planes``)."""
    return masks if planes is None else masks[:0]


def _widest(a, b):
    return Widths(**{k: max(getattr(a, k), getattr(b, k)) for k in a.as_dict()})


#: Where a design may keep its scene image (:attr:`Design.scene_in`).
SCENE_PLACES = ("rom", "flash")

#: Share of the largest die's multipliers (the LFE5U-85F's 156) above which the one-MAC
#: ray units' compare is retimed (:class:`~crema_hw.gateware.rayunit.RayUnit`). Measured:
#: the default scene on 16 units takes 152 of 156 and routed at 51.8 MHz, its critical
#: path a compare's operand 7.2 ns of wire to the last free multiplier and 7.7 ns back;
#: on 8 units (88) it meets 75 MHz without.
RETIME_DSP_SHARE = 0.75

#: Ray units of a streaming engine unless asked otherwise.
STREAM_UNITS = 16
#: Slots per cluster of the streaming engine's cull table (at most this many clusters per
#: table row: more clusters make the table wider; fewer, coarser).
STREAM_CLUSTER = 8
#: Slots per cluster of the per-frame cull on the chip (no table in the ROM): small
#: clusters cull tightly, and the cull's clocks (per cluster) are part of the setup.
FRAME_CLUSTER = 4


def design_for_scene(fscene, *, n_slots=None, capacity=None, macs=1, compare_bits=None,
                     eye_range=CAMERA_RANGE, engine="grid", units=None, cluster=None,
                     cull=True, scene_in="rom"):
    """Size a design: grid and widths from the scene (camera box = eye +- ``eye_range`` of
    the grid), or ``capacity=(slots, coord_bits, dir_bits)`` for worst-case widths.

    ``engine="stream"`` builds the streaming engine with ``units`` ray units (None: the
    scene's ``[engine] units``, else :data:`STREAM_UNITS`): the slots in
    a spatial order (:func:`crema_hw.scene.cull.cluster_order`), padded to whole clusters
    (of :data:`FRAME_CLUSTER` slots, more where the clusters would exceed
    :data:`~crema_hw.gateware.streamtiming.MAX_FRAME_CLUSTERS`), square tiles and the cull
    on the chip for the eye of each frame (:class:`~crema_hw.gateware.cullunit.CullUnit`,
    its planes from the camera); a capacity design streams every cluster (its scene may
    be replaced), as does ``cull=False``. ``scene_in="flash"`` keeps the scene image in
    the board's SPI flash instead of block RAM (:attr:`Design.scene_in`)."""
    if scene_in not in SCENE_PLACES:
        raise CremaError(f"the scene image goes in one of {', '.join(SCENE_PLACES)}, not "
                         f"{scene_in!r}")
    if engine not in ("grid", "stream"):
        raise CremaError(f"engine must be 'grid' or 'stream', not {engine!r}")
    if fscene.shadows and engine != "stream":
        raise CremaError(f"{fscene.source}: shadows are cast by the streaming engine only "
                         f"(--engine stream, or [shading] shadows = false for the grid)")
    if fscene.shadows and capacity is not None:
        raise CremaError("a capacity design casts no shadows (its scene may be replaced); "
                         "build the scene itself")
    if capacity is not None:
        n_slots, cb, db = capacity
        if cb != fscene.coord_bits or db != fscene.dir_bits:
            fscene = dataclasses.replace(fscene, coord_bits=cb, dir_bits=db)
    if engine == "stream":
        if compare_bits is not None:
            raise CremaError("the streaming engine compares exactly (no compare narrowing)")
        if macs != 1 and fscene.shadows:
            raise CremaError(f"{fscene.source}: ray units with {macs} MACs cast no shadows "
                             f"(--macs 1, or [shading] shadows = false)")
        if units is None:
            units = fscene.units or STREAM_UNITS
        if units < 1 or units & (units - 1):
            raise CremaError(f"--units must be a power of two, not {units}")
        pixels = fscene.camera.width * fscene.camera.height
        if pixels % units:
            raise CremaError(f"--units {units} does not divide the frame's {pixels} pixels")
        on_chip = cull and capacity is None
        tw, th = tile_shape(units) if on_chip else (units, 1)
        if fscene.camera.width % tw or fscene.camera.height % th:
            raise CremaError(f"--units {units} takes tiles of {tw}x{th} pixels"
                             f"{'' if on_chip else ' (unculled: strips)'}, which do not "
                             f"tile the {fscene.camera.width}x{fscene.camera.height} frame")
        qs = quantise(fscene, n_slots=n_slots)
        if cluster is None:       # a power of two, at most so many clusters
            cluster, most = ((FRAME_CLUSTER, MAX_FRAME_CLUSTERS) if on_chip
                             else (STREAM_CLUSTER, MAX_CLUSTERS))
            while cluster * most < qs.n_slots:
                cluster *= 2
        if qs.n_slots % cluster:            # pad to whole clusters
            qs = quantise(fscene, n_slots=-(-qs.n_slots // cluster) * cluster)
    else:
        if macs not in (1, 3):
            raise CremaError(f"a nano processor has 1 or 3 MACs, not {macs} (four MACs are "
                             f"a ray unit's: --engine stream)")
        qs = quantise(fscene, n_slots=n_slots)
    if engine == "stream":
        order = scene_cull.cluster_order(qs.slots, qs.slot_ids)
        qs = dataclasses.replace(qs, slots=qs.slots[order], slot_ids=qs.slot_ids[order])
    rng = max(1, int(((1 << (fscene.coord_bits - 1)) - 1) * eye_range))
    lim = (1 << (fscene.coord_bits - 1)) - 1
    lo = np.clip(qs.eye - rng, -lim, lim)
    hi = np.clip(qs.eye + rng, -lim, lim)
    qbox = dataclasses.replace(qs, eye_box=(tuple(int(v) for v in lo), tuple(int(v) for v in hi)))
    shadow = None
    if qs.shadows:
        # the light moves within the same range as the eye (the board's buttons)
        llo = np.clip(qs.light - rng, -lim, lim)
        lhi = np.clip(qs.light + rng, -lim, lim)
        qs = dataclasses.replace(qs, light_box=(tuple(int(v) for v in llo),
                                                tuple(int(v) for v in lhi)))
        qbox = dataclasses.replace(qbox, light_box=qs.light_box)
        shadow = derive_shadow_widths(qbox)
    if capacity is not None:
        # ids for every triangle the slots hold (two a slot), not only the built scene's:
        # any scene up to the capacity may be swapped in
        id_bits = max(qs.id_bits, (2 * qs.n_slots).bit_length())
        widths = capacity_widths(fscene.coord_bits, fscene.dir_bits, id_bits)
    else:
        # the eye may move within the box; the directions stay those of the camera
        w_box = derive_widths(qbox)
        w_fix = derive_widths(qs)
        widths = dataclasses.replace(w_box, d=w_fix.d)
        widths = _widest(widths, w_fix)
        # directions are the ROM's, so D keeps its exact range; s and b depend on it
        # through the box bound already computed for the full direction cube
    g = qs.depth_params[2]
    if g > Shader.G_MAX:
        raise CremaError(f"depth shading needs g = {g} > {Shader.G_MAX}")
    config = GridConfig(qs.n_slots, widths, fscene.coord_bits, fscene.dir_bits)
    m_width, o_width = shader_widths(qs.depth_params)
    masks, shape, planes = None, (0, 0, 0, 0), None
    rom_cull = None
    if engine == "stream":
        # the cull is worked out on the chip every frame for the eye of the moment (the
        # ROM holds no table); a capacity design (or cull=False) names every cluster for
        # every tile
        n_clusters = qs.n_slots // cluster
        masks = np.ones((qs.width * qs.height // units, n_clusters), bool)
        if on_chip:
            try:
                planes = cull_planes(qs.rays, *tile_shape(units))
            except ValueError as exc:
                raise CremaError(f"{fscene.source}: {exc}") from None
            boxes = scene_cull.cluster_boxes(qs.slots, qs.slot_ids, cluster)
            masks = frame_masks(boxes, qs.eye, planes)
        rom_cull = rom_masks(masks, planes)
        shape = (rom_cull.shape[0], cull_row_words(n_clusters), units, cluster)
    tri_cap = max(qs.n_triangles, 2 * qs.n_slots)
    total = rom_capacity(qs.n_slots, tri_cap, shape[0] * shape[1], dark=qs.shadows)
    tag = design_tag(slots=qs.n_slots, widths=widths, width=qs.width, height=qs.height,
                     frac_bits=qs.rays.frac_bits, rom_words=total, m_width=m_width,
                     o_width=o_width, cull=shape, shadow=shadow)
    words = encode(rom_from_scene(qs, widths, tag=tag, cull=rom_cull, units=units if masks
                                  is not None else 0, cluster=cluster or 0,
                                  triangle_capacity=tri_cap), total=total)
    if engine == "grid":
        return Design(qs, config, macs, compare_bits, m_width, o_width, rng, words, tag,
                      scene_in=scene_in)
    design = Design(qs, config, macs, compare_bits, m_width, o_width, rng, words, tag,
                    engine="stream", units=units, cluster=cluster, masks=masks, shadow=shadow,
                    planes=planes, scene_in=scene_in)
    largest = max(r["dsp"] for r in DEVICE_RESOURCES.values())
    if macs == 1 and stream_multipliers(design) > RETIME_DSP_SHARE * largest and \
            RayUnit.can_retime(widths, shadow):
        design = dataclasses.replace(design, retime=True)
    return design

