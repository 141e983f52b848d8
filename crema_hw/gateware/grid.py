"""The geometry engine: a grid of nano processors feeding a selector tree."""

from dataclasses import dataclass

from amaranth import Module, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..spec import tree_shape
from ..widths import GridConfig
from .nano import NanoProcessor, NanoTiming
from .fanout import fan_out, fan_out_depth
from .records import SceneLoadSignature, hit_stream, ray_stream, vec3
from .selector import MIN_CYCLES, SelectorTree, plan_limbs, tree_latency

__all__ = ["Grid", "GridTiming"]

#: Fan-out of each flip-flop of the broadcast tree that carries the ray, its start, the
#: load bus and the setup pulse to the nano processors (:func:`broadcast_depth` stages).
BROADCAST_BRANCHING = 4


def broadcast_depth(n_slots):
    """Register stages between the grid's inputs and every nano processor: a tree of
    flip-flops, each driving at most :data:`BROADCAST_BRANCHING` others (one stage for up
    to four slots), widened past 16 slots to stay two stages deep
    (:func:`~crema_hw.gateware.fanout.fan_out_branching`), so no net of the broadcast
    crosses the die."""
    return fan_out_depth(n_slots, BROADCAST_BRANCHING)


@dataclass(frozen=True)
class GridTiming:
    """Every derived timing fact of a grid, computed in this one place.

    Members
    -------
    n_slots : int
    nano : NanoTiming
        The nano processors' K, latency and setup cycles.
    limbs : LimbPlan or None
        The selectors' eq. 3 limb plan (None for a single slot: no selector).
    clocks_per_ray : int
        K, the macro cycle: the nano processors' K, and at least :data:`MIN_CYCLES`.
    stages : int
        Selector tree stages, ``ceil(log2 n_slots)``.
    tree_latency : int
    latency : int
        Clocks from a ray's acceptance to its result: broadcast, nano processor, tree.
    setup_cycles : int
        Clocks from ``setup`` until ``busy`` falls: broadcast, then the nano processors.
    latch_phase : int
        Phase of the macro cycle at which the tree latches the processors' records.
    """
    n_slots: int
    nano: NanoTiming
    limbs: object
    clocks_per_ray: int

    @classmethod
    def plan(cls, n_slots, widths, *, macs=1, mac_pipeline=2, compare_bits=None):
        """The timing of a grid of ``n_slots`` at ``widths`` without building it."""
        nano = NanoProcessor.timing(macs, mac_pipeline)
        k = max(nano.clocks_per_ray, MIN_CYCLES)
        limbs = None
        if n_slots > 1:
            limbs = plan_limbs(compare_bits or widths.a, compare_bits or widths.b, k)
        return cls(n_slots, nano, limbs, k)

    @property
    def stages(self):
        return len(tree_shape(self.n_slots))

    @property
    def tree_latency(self):
        return tree_latency(self.n_slots, self.clocks_per_ray, self.limbs)

    @property
    def broadcast(self):
        """Register stages of the broadcast tree (:func:`broadcast_depth`)."""
        return broadcast_depth(self.n_slots)

    @property
    def latency(self):
        return self.broadcast + self.nano.latency + self.tree_latency

    @property
    def setup_cycles(self):
        return self.broadcast + self.nano.setup_cycles

    @property
    def latch_phase(self):
        return (self.broadcast + self.nano.latency) % self.clocks_per_ray


class Grid(wiring.Component):
    """``n_slots`` nano processors testing the same ray at once, and the selector tree.

    A ray enters every :attr:`clocks_per_ray` clocks whatever the slot count; its nearest
    hit leaves :attr:`latency` clocks later. Scene and camera change between frames
    without re-synthesis:

    * **load** - a broadcast bus: word ``load.word`` of the slot record of slot
      ``load.slot`` (``crema_hw.spec.SLOT_RECORD``); feed it straight from a ROM read port.
    * **setup** - pulse ``load.setup`` with the eye on ``load.eye``; every nano processor
      computes its per-frame terms (``load.busy`` while it runs, :attr:`setup_cycles`).
      Load new slots first, then setup.

    Rays arrive on a valid/ready stream; results leave on a stream that cannot be stalled,
    valid for one cycle per ray, in ray order, with the ray's ``tag`` (for example its
    pixel address).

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
    load : In(SceneLoadSignature)
    rays : In(ray_stream(d, tag_width))
    hits : Out(hit_stream(a, b, id, tag_width))
    """

    def __init__(self, config, *, macs=1, compare_bits=None, tag_width=16, mac_pipeline=2):
        if not isinstance(config, GridConfig):
            raise TypeError("config must be a crema_hw.widths.GridConfig")
        if tag_width < 1:
            raise ValueError("tag_width must be at least 1")
        if macs not in (1, 3):
            raise ValueError(f"macs per nano processor must be 1 or 3, not {macs!r}")
        self.config = config
        self.macs = macs
        self.compare_bits = compare_bits
        self.tag_width = tag_width
        self.mac_pipeline = mac_pipeline
        w = config.widths
        self.timing = GridTiming.plan(config.n_slots, w, macs=macs, mac_pipeline=mac_pipeline,
                                      compare_bits=compare_bits)
        super().__init__({
            "load": In(SceneLoadSignature(config.n_slots, w.coord)),
            "rays": In(ray_stream(w.d, tag_width)),
            "hits": Out(hit_stream(w.a, w.b, w.id, tag_width)),
        })

    @property
    def n_slots(self):
        return self.config.n_slots

    @property
    def clocks_per_ray(self):
        """K: the macro cycle (:attr:`GridTiming.clocks_per_ray`)."""
        return self.timing.clocks_per_ray

    @property
    def stages(self):
        """Selector tree stages, ``ceil(log2 n_slots)``."""
        return self.timing.stages

    @property
    def n_selectors(self):
        return self.n_slots - 1

    @property
    def setup_cycles(self):
        """Cycles from ``setup`` until ``busy`` falls."""
        return self.timing.setup_cycles

    @property
    def latch_phase(self):
        return self.timing.latch_phase

    @property
    def tree_latency(self):
        return self.timing.tree_latency

    @property
    def latency(self):
        """Clocks from a ray's acceptance to its result on ``hits``."""
        return self.timing.latency

    @property
    def selector_limbs(self):
        """The selectors' :class:`LimbPlan` (None for a single slot)."""
        return self.timing.limbs

    def elaborate(self, platform):
        m = Module()
        K = self.clocks_per_ray
        n = self.n_slots
        w = self.config.widths
        load, rays, hits = self.load, self.rays, self.hits
        phase = Signal(range(K))
        with m.If(phase == K - 1):
            m.d.sync += phase.eq(0)
        with m.Else():
            m.d.sync += phase.eq(phase + 1)

        m.submodules.tree = tree = SelectorTree(n, w.a, w.b, w.id, cycles=K,
                                                compare_bits=self.compare_bits)
        # the ray, its start, the load bus and the setup pulse reach the nano processors
        # through a registered fan-out tree (the slot decode happens before it: each
        # processor's enable is one flip-flop chain of the same depth)
        depth = self.timing.broadcast
        take = Signal()
        m.d.comb += take.eq((phase == 0) & ~load.busy)
        bus = Signal(data.StructLayout({
            "start": 1, "d": vec3(signed(w.d)), "word": load.word.shape(),
            "data": load.data.shape(), "setup": 1}))
        m.d.comb += [bus.start.eq(take), bus.d.eq(rays.payload.d), bus.word.eq(load.word),
                     bus.data.eq(load.data), bus.setup.eq(load.setup)]
        leaves = fan_out(m, bus, n, branching=BROADCAST_BRANCHING, name="bcast",
                         platform=platform)
        ld_en = []
        for i in range(n):
            chain = [Signal(name=f"ld_en{i}_{s}") for s in range(depth)]
            m.d.sync += chain[0].eq(load.en & (load.slot == i))
            m.d.sync += [chain[s].eq(chain[s - 1]) for s in range(1, depth)]
            ld_en.append(chain[-1])
        busy_any = []
        for i in range(n):
            np_ = NanoProcessor(w, macs=self.macs, mac_pipeline=self.mac_pipeline)
            m.submodules[f"np{i}"] = np_
            m.d.comb += [
                np_.load.en.eq(ld_en[i]),
                np_.load.word.eq(leaves[i].word), np_.load.data.eq(leaves[i].data),
                np_.eye.eq(load.eye), np_.setup.eq(leaves[i].setup),
                np_.start.eq(leaves[i].start), np_.d.eq(leaves[i].d),
                tree.leaves[i].eq(np_.out),
            ]
            busy_any.append(np_.busy)
        # all processors run the same schedule: one busy flag stands for all, and a setup
        # pulse still in the broadcast tree counts as busy
        in_flight = Signal(depth, name="setup_in_flight")
        m.d.sync += in_flight.eq((in_flight << 1) | load.setup)
        m.d.comb += load.busy.eq(busy_any[0] | load.setup | in_flight.any())
        tick_r = Signal()       # registered: the tick leaves one flip-flop for all selectors
        m.d.sync += tick_r.eq(phase == (self.latch_phase - 1) % K)
        m.d.comb += tree.tick.eq(tick_r)
        m.d.comb += rays.ready.eq(take)

        # ray tags and validity travel beside the datapath, one entry per macro cycle
        T = self.latency
        depth = (T - 1) // K + 1
        tags = [Signal(self.tag_width, name=f"tag{i}") for i in range(depth)]
        vals = [Signal(name=f"tval{i}") for i in range(depth)]
        with m.If(phase == 0):
            m.d.sync += [tags[0].eq(rays.payload.tag), vals[0].eq(rays.valid & ~load.busy)]
            for i in range(1, depth):
                m.d.sync += [tags[i].eq(tags[i - 1]), vals[i].eq(vals[i - 1])]
        out_phase = T % K
        stage = (T - 1) // K
        m.d.comb += [hits.payload.hit.eq(tree.out), hits.payload.lit.eq(tree.out.valid),
                     hits.payload.tag.eq(tags[stage]),
                     hits.valid.eq((phase == out_phase) & vals[stage])]
        return m
