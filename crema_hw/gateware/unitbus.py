"""What a ray unit is given: its bus from the stream, its output and probe chains, its
widths and the clocks of a slot, for each count of MACs."""

from amaranth import signed
from amaranth.lib import data

from ..widths import ShadowWidths, Widths
from .nano import ray_program
from .records import hit_layout, vec3
from .setup import meta_layout

__all__ = ["bus_layout", "chain_layout", "probe_layout", "offset_width", "unit_widths", "clocks_per_slot",
           "CLOCKS_PER_SLOT", "META_DELAY", "PREP_STEPS", "DOT_STAGES", "HIT_QUEUE_DEPTH",
           "UNIT_MACS", "FOUR_MAC_PROGRAM", "MAC_PIPELINE"]

#: Clocks per slot in a ray unit: the fifteen products ``D[c] * E[k][c]`` of eq. 1 on one
#: MAC, one edge-term component per clock (the order of ``ray_program(1)``).
CLOCKS_PER_SLOT = len(ray_program(1))

#: Clocks from a slot's first edge-term word on the bus to its metadata: the hit rule and
#: the pair choice read the metadata 18 and 19 clocks after the first word, and it must
#: stay until then (:meth:`RayUnit.meta_window`).
META_DELAY = 12

#: Register stages of the ray unit's MAC (operands registered).
MAC_PIPELINE = 2

#: MACs a ray unit may have: one (15 clocks a slot), three (5) or four (4).
UNIT_MACS = (1, 3, 4)

#: The four-MAC unit's program: per clock of a slot, the ``(edge, component)`` of each
#: MAC's product ``D[c] * E[k][c]``. MACs 0 to 2 form edge ``t``'s three products in clock
#: ``t`` (edges 0 to 3), MAC 3 accumulates edge 4's over clocks 0 to 2 and rests in the
#: fourth: fifteen products in four clocks.
FOUR_MAC_PROGRAM = tuple(tuple((t, c) for c in range(3)) + (((4, t),) if t < 3 else ())
                         for t in range(4))

#: Register stages behind a three-MAC unit's products: ``s = (p0 + p1) + p2`` in two
#: registered adds, so that no carry chain follows another in one clock.
DOT_STAGES = 2

#: Entries of a three-MAC unit's hit queue (its candidates wait there for the compare; one
#: LUT RAM of 16 words).
HIT_QUEUE_DEPTH = 16


def clocks_per_slot(macs=1):
    """Clocks a slot occupies a ray unit with ``macs`` MACs: the fifteen products of eq. 1
    over the MACs (:func:`~crema_hw.gateware.nano.ray_program`; four MACs:
    :data:`FOUR_MAC_PROGRAM`)."""
    if macs not in UNIT_MACS:
        raise ValueError(f"a ray unit has 1, 3 or 4 MACs, not {macs!r}")
    return len(FOUR_MAC_PROGRAM) if macs == 4 else len(ray_program(macs))


#: Bus clocks of a shadow pass's preparation: per component ``c`` of the shadow
#: direction, ``a D_c`` and then ``+ b (P - L)_c`` on the unit's MAC.
PREP_STEPS = 6


def unit_widths(widths, shadow=None):
    """The datapath widths of a ray unit: the primary pass's, widened to the shadow pass's
    (the light's setup and the shadow rays' edge volumes and denominators, ``d`` being
    the shadow direction's width) when the design casts shadows."""
    if shadow is None:
        return widths
    if not isinstance(shadow, ShadowWidths):
        raise TypeError("shadow must be a crema_hw.widths.ShadowWidths or None")
    return Widths(**{k: max(getattr(widths, k), getattr(shadow.light, k))
                     for k in widths.as_dict()})


def bus_layout(widths, n_units, tag_width, shadow=None, macs=1):
    """What the stream carries to every ray unit, one value per clock.

    Members
    -------
    word : 1, an edge-term component is on ``e`` (slot word ``3 k + c``); with three or
        four MACs a unit, edge ``k``'s three components
    e : signed ``widths.e``; with three or four MACs a vec3 of them
    e4 : (four MACs) component ``k`` of edge 4 (``k`` 0..2; nothing for ``k = 3``)
    k : edge 0..4 (four MACs: the slot's clock 0..3), c : component 0..2
    meta : :func:`~crema_hw.gateware.setup.meta_layout`, the slot's metadata, held from
        :data:`META_DELAY` clocks after the slot's first word until the next slot's
    ray_we : 1, a ray for unit ``ray_unit`` (its next ray)
    ray_unit : which unit
    ray_d : vec3 of signed ``widths.d``, ray_tag : ``tag_width``
    swap : 1, every unit emits its result and takes its next ray
    latch : 1, (shadows) every unit keeps its nearest hit as the primary result and turns
        to the shadow pass
    prep, prep_term : 1, (shadows) a step of the shadow direction: component ``c``, term
        ``a D_c`` (``prep_term`` 0) or ``b (P - L)_c`` with ``(P - L)_c`` on ``e`` (1)
    divide : 1, (shadows) every unit starts dividing its shadow direction by its hit's
        ``b`` (the hit point's box, :attr:`ShadowWidths.offset` clocks)
    probe : 1, (shadows) every unit puts its hit point's box on the probe chain

    With ``shadow`` (:class:`~crema_hw.widths.ShadowWidths`) the edge terms and metadata
    are :func:`unit_widths` wide (the light's tables stream on the same bus).
    """
    uw = unit_widths(widths, shadow)
    e = signed(max(uw.e, _pl_width(shadow)))
    return data.StructLayout({
        "word": 1, "e": e if macs == 1 else vec3(e), **({"e4": e} if macs == 4 else {}),
        "k": range(5), "c": range(3),
        "meta": meta_layout(uw),
        "ray_we": 1, "ray_unit": range(max(2, n_units)), "ray_d": vec3(signed(widths.d)),
        "ray_tag": tag_width, "swap": 1, "latch": 1, "prep": 1, "prep_term": 1,
        **({"divide": 1, "probe": 1} if shadow is not None else {}),
    })


def _pl_width(shadow):
    return 1 if shadow is None else shadow.pl


def chain_layout(widths, tag_width):
    """A result on the output chain: ``valid`` (a ray), its ``hit``, ``lit`` (a hit that
    is not in shadow) and ``tag``."""
    w = widths
    return data.StructLayout({"valid": 1, "hit": hit_layout(w.a, w.b, w.id), "lit": 1,
                              "tag": tag_width})


def probe_layout(shadow):
    """A record on the probe chain (shadows): ``hit`` (the unit's primary ray hit) and its
    hit point's box relative to the light, ``X - L`` in ``[lo, lo + 1]`` on every axis
    (:func:`crema_hw.model.shadowcull.hit_offsets`), from which the engine's
    :class:`~crema_hw.gateware.shadowcull.ShadowCull` forms the tile's box."""
    return data.StructLayout({"hit": 1, "lo": vec3(signed(offset_width(shadow)))})


def offset_width(shadow):
    """Signed width of a hit point's offset from the light, ``lo`` and ``lo + 1``: the
    dividers' quotient bits (:attr:`ShadowWidths.offset`), a sign and the one added."""
    return shadow.offset + 2
