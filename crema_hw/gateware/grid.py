"""The geometry engine: a grid of nano processors feeding a selector tree."""

from amaranth import Module, Signal, signed, unsigned, Cat
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from ..widths import GridConfig
from .nano import LOAD_WORDS, NanoProcessor
from .records import hit_layout, vec3
from ..model import tree_shape
from .selector import SelectorTree, plan_limbs, selector_latency

__all__ = ["Grid"]


class Grid(wiring.Component):
    """``n_slots`` nano processors testing the same ray at once, and the selector tree.

    A ray enters every :attr:`clocks_per_ray` clocks whatever the slot count; its nearest
    hit leaves :attr:`latency` clocks later. Scene and camera change between frames
    without re-synthesis:

    * **load** - a broadcast bus: word ``load_word`` (0..14, the scene ROM's slot record,
      ``crema_hw.rom``) of slot ``load_slot``; feed it straight from a ROM read port.
    * **setup** - pulse with the eye on ``eye``; every nano processor computes its per-frame
      terms (``busy`` while it runs, :attr:`setup_cycles`). Load new slots first, then setup.

    Rays use a valid/ready handshake; results come with ``res_valid`` for one cycle, in ray
    order, with the ray's ``tag`` (for example its pixel address), and cannot be stalled.

    Golden twin: :func:`crema_hw.model.trace`.

    Parameters
    ----------
    config : GridConfig
        Slot count and widths (from the scene pipeline or a capacity design).
    macs : int
        MACs per nano processor (1 or 3).
    compare_bits : int or None
        Selector operand narrowing (None = exact).
    tag_width : int
        Width of the ray tag carried to the result.

    Members
    -------
    load_en, load_slot, load_word, load_data : In
    eye : In(vec3(signed(coord)))
    setup : In(1)
    busy : Out(1)
    ray_valid : In(1)
    ray_ready : Out(1)
    ray_d : In(vec3(signed(d)))
    ray_tag : In(tag_width)
    res_valid : Out(1)
    res : Out(hit_layout)
    res_tag : Out(tag_width)
    """

    #: Register stages between the grid's inputs and every nano processor (the ray, its
    #: start, the load bus and setup leave flip-flops, so their fanout is one net each).
    BROADCAST = 1

    def __init__(self, config, *, macs=1, compare_bits=None, tag_width=16, mac_pipeline=2):
        if not isinstance(config, GridConfig):
            raise TypeError("config must be a crema_hw.widths.GridConfig")
        if tag_width < 1:
            raise ValueError("tag_width must be at least 1")
        self.config = config
        self.macs = macs
        self.compare_bits = compare_bits
        self.tag_width = tag_width
        w = config.widths
        if macs not in (1, 3):
            raise ValueError(f"macs per nano processor must be 1 or 3, not {macs!r}")
        self.mac_pipeline = mac_pipeline
        self._np_timing = NanoProcessor.timing(macs, mac_pipeline)
        op_a, op_b = compare_bits or w.a, compare_bits or w.b
        self._limbs = plan_limbs(op_a, op_b, self.clocks_per_ray) if config.n_slots > 1 else None
        self._stages = len(tree_shape(config.n_slots))
        super().__init__({
            "load_en": In(1), "load_slot": In(range(max(2, config.n_slots))),
            "load_word": In(range(LOAD_WORDS)), "load_data": In(signed(32)),
            "eye": In(vec3(signed(w.coord))), "setup": In(1), "busy": Out(1),
            "ray_valid": In(1), "ray_ready": Out(1), "ray_d": In(vec3(signed(w.d))),
            "ray_tag": In(tag_width),
            "res_valid": Out(1), "res": Out(hit_layout(w.a, w.b, w.id)),
            "res_tag": Out(tag_width),
        })

    @property
    def n_slots(self):
        return self.config.n_slots

    @property
    def clocks_per_ray(self):
        """K: the macro cycle. 15 / ``macs`` for the nano processors, and at least the
        5 clocks a selector needs for eq. 3."""
        return max(self._np_timing[0], selector_latency(1, 1, 2))

    @property
    def stages(self):
        """Selector tree stages, ``ceil(log2 n_slots)``."""
        return self._stages

    @property
    def n_selectors(self):
        return self.n_slots - 1

    @property
    def setup_cycles(self):
        """Cycles from ``setup`` until ``busy`` falls: the broadcast register, then the
        nano processors' setup."""
        return self.BROADCAST + self._np_timing[2]

    @property
    def latch_phase(self):
        """Phase of the macro cycle at which the tree latches the processors' records."""
        return (self.BROADCAST + self._np_timing[1]) % self.clocks_per_ray

    @property
    def tree_latency(self):
        if self._limbs is None:
            return 0
        na, nb, _, _, lat = self._limbs
        return (self.stages - 1) * self.clocks_per_ray + selector_latency(na, nb, lat)

    @property
    def latency(self):
        """Clocks from a ray's acceptance to its result on ``res``: the broadcast
        register, a nano processor, the selector tree."""
        return self.BROADCAST + self._np_timing[1] + self.tree_latency

    @property
    def selector_limbs(self):
        """``(na, nb, la, lb, mac_latency)``: how eq. 3's products are split over the
        selector's MAC."""
        return self._limbs

    def elaborate(self, platform):
        m = Module()
        K = self.clocks_per_ray
        n = self.n_slots
        w = self.config.widths
        phase = Signal(range(K))
        with m.If(phase == K - 1):
            m.d.sync += phase.eq(0)
        with m.Else():
            m.d.sync += phase.eq(phase + 1)

        m.submodules.tree = tree = SelectorTree(n, w.a, w.b, w.id, cycles=K,
                                                compare_bits=self.compare_bits)
        # the load bus and the setup pulse are registered here (one stage, so a ROM
        # read port may drive the bus directly); the slot decode happens before it
        ld_en = Signal(n, name="ld_en")
        ld_word = Signal.like(self.load_word, name="ld_word")
        ld_data = Signal.like(self.load_data, name="ld_data")
        setup_r = Signal(name="setup_r")
        m.d.sync += [ld_en.eq(Cat(self.load_en & (self.load_slot == i) for i in range(n))),
                     ld_word.eq(self.load_word), ld_data.eq(self.load_data),
                     setup_r.eq(self.setup)]
        assert self.BROADCAST == 1
        start_r = Signal()
        d_r = Signal.like(self.ray_d)
        m.d.sync += start_r.eq((phase == 0) & ~self.busy)
        with m.If((phase == 0) & ~self.busy):
            m.d.sync += d_r.eq(self.ray_d)
        busy_any = []
        for i in range(n):
            np_ = NanoProcessor(w, macs=self.macs, mac_pipeline=self.mac_pipeline)
            m.submodules[f"np{i}"] = np_
            m.d.comb += [
                np_.load_en.eq(ld_en[i]),
                np_.load_word.eq(ld_word), np_.load_data.eq(ld_data),
                np_.eye.eq(self.eye), np_.setup.eq(setup_r),
                np_.start.eq(start_r), np_.d.eq(d_r),
                tree.leaves[i].eq(np_.out),
            ]
            busy_any.append(np_.busy)
        # all processors run the same schedule: one busy flag stands for all
        m.d.comb += self.busy.eq(busy_any[0] | self.setup)
        tick_r = Signal()       # registered: the tick leaves one flip-flop for all selectors
        m.d.sync += tick_r.eq(phase == (self.latch_phase - 1) % K)
        m.d.comb += tree.tick.eq(tick_r)
        m.d.comb += self.ray_ready.eq((phase == 0) & ~self.busy)

        # ray tags and validity travel beside the datapath, one entry per macro cycle
        T = self.latency
        depth = (T - 1) // K + 1
        tags = [Signal(self.tag_width, name=f"tag{i}") for i in range(depth)]
        vals = [Signal(name=f"tval{i}") for i in range(depth)]
        with m.If(phase == 0):
            m.d.sync += [tags[0].eq(self.ray_tag),
                         vals[0].eq(self.ray_valid & ~self.busy)]
            for i in range(1, depth):
                m.d.sync += [tags[i].eq(tags[i - 1]), vals[i].eq(vals[i - 1])]
        out_phase = T % K
        stage = (T - 1) // K
        m.d.comb += [self.res.eq(tree.out), self.res_tag.eq(tags[stage]),
                     self.res_valid.eq((phase == out_phase) & vals[stage])]
        return m
