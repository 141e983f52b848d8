"""Refuse designs that cannot fit before synthesis, from measured per-slot costs.

The coefficients are upper bounds fitted to place-and-route results of this project
(``docs/results/grid-ecp5.json``): LUTs and DSPs grow linearly with the slot count; the
frame buffer and the scene ROM take block RAM.
"""

import dataclasses
import math

from .errors import CremaError
from .flow import DEVICE_RESOURCES, lut_budget
from .gateware.banks import BANK_WORDS
from .gateware.grid import GridTiming
from .gateware.banks import ebr_blocks
from .gateware.rayunit import unit_widths
from .gateware.setup import SLOT_STRIDE, meta_layout
from .gateware.streamtiming import E4_STRIDE, E_COLUMN_STRIDE
from .gateware.mac import MAC
from .gateware.rayunit import CLOCKS_PER_SLOT, RayUnit
from .gateware.selector import plan_limbs
from .gateware.sdramfb import hold_margin_for, write_fifo_depth_for
from .gateware.shadowcull import ShadowCull
from .gateware.records import PIXEL_BITS
from .gateware.raygen import tag_width

__all__ = ["estimate", "check_fits", "largest_fit", "place_frame", "FRAME_PLACES"]

#: Where a design may keep its frame (:attr:`crema_hw.design.Design.frame_in`).
FRAME_PLACES = ("bram", "sdram")
#: LUTs the SDRAM frame buffer adds beside the block-RAM one in :data:`LUT_FIXED` (the
#: controller, the write FIFO's crossing and the burst gathering, the row fetch and the
#: line-buffer reader).
SDRAM_FB_LUT = 900

#: LUTs per slot (nano processor and its selector): ``LUT_PER_SLOT + LUT_PER_SLOT_PER_BIT
#: * b``. Fitted (rounded up) to nextpnr on LFE5U-85F: the 8-bit grid takes 1,013 LUTs per
#: slot at b = 22 (8 and 16 slots, ``docs/results/grid-ecp5.json``), the default ray
#: tracer about 1,280 per slot at b = 30 (34,235 LUTs for 24 slots).
LUT_PER_SLOT = 290
LUT_PER_SLOT_PER_BIT = 34
#: Fixed logic: loader, ray generator, shader, video, control; 400 of them are the ROM's
#: whitening on its two read ports (the default build grew by 319 LUTs with it, the
#: 1,152- and 4,000-triangle builds by 351 and 408), and 700 the banked ROM's registered
#: multiplexers, the loader's read tags and the rays' register slice (the default build
#: grew by 621 LUTs with them, the knot's by 615, the 1,536-slot capacity build by 701).
LUT_FIXED = 4600
#: LUTs per accumulator bit of each extra MAC of a 3-MAC nano processor (adder, base
#: multiplexer). Fitted to the 3-MAC grids of ``docs/results/grid-ecp5.json`` (about
#: 1,320 LUTs per slot at 8 bits against 1,013 with one MAC).
MAC_LUTS_PER_BIT = 7
#: 18 Kbit block RAMs (DP16KD) for ``words`` 32-bit words / ``pixels`` 16-bit pixels.


def _ebr(words, pixels):
    # the ROM's banks (gateware.scenerom.BANK_WORDS words each, the last one shorter):
    # the two read ports (loader, shader) share true dual-port blocks, so every bank,
    # even a short one, takes two (1K x 18 mode, 2 wide)
    rom = 2 * math.ceil(max(1, words) / BANK_WORDS)
    fb = math.ceil(pixels / 1024)           # 1K x 18 mode
    return rom + fb


def scene_ebr(design):
    """Block RAMs of the scene image on the chip: the ROM's banks (:func:`_ebr`), or for
    a design with its scene in flash only the colour table the shader reads (32-bit
    entries, the dark table's behind the triangles')."""
    if getattr(design, "scene_in", "rom") != "flash":
        return _ebr(len(design.words), 0)
    entries = design.colour_entries * (2 if design.shadows else 1)
    return ebr_blocks(entries, 32)


def frame_ebr(design):
    """Block RAMs of the frame buffer: the frame in 1K x 18 blocks, or with the frame in
    SDRAM the write FIFO (pixel address, word and two flags an entry) and the line buffer
    of two rows."""
    if getattr(design, "frame_in", "bram") == "sdram":
        entry = tag_width(design.width * design.height) + PIXEL_BITS + 2
        fifo = write_fifo_depth_for(hold_margin_for(design.units))
        return ebr_blocks(fifo, entry) + ebr_blocks(2 * design.width, PIXEL_BITS)
    return math.ceil(design.width * design.height / 1024)


def place_frame(design, variant, asked=None):
    """The design with its frame placed: where ``asked`` (one of :data:`FRAME_PLACES`),
    else in block RAM where the whole design's block RAM fits the variant with it, and
    in the SDRAM where not. Returns the design and a line saying which and why."""
    if asked is not None and asked not in FRAME_PLACES:
        raise CremaError(f"the frame goes in one of {', '.join(FRAME_PLACES)}, not {asked!r}")
    bram = dataclasses.replace(design, frame_in="bram")
    need, have = estimate(bram)["ebr"], DEVICE_RESOURCES[variant]["ebr"]
    size = f"{design.width}x{design.height}"
    if asked is None:
        asked = "bram" if need <= have else "sdram"
        why = (f"the design's block RAMs fit the {variant} with it ({need} of {have})"
               if asked == "bram" else f"in block RAM it would take {frame_ebr(bram)} "
               f"blocks, {need} of the {variant}'s {have} in all")
    else:
        why = "as asked (--frame-in)"
    where = ("block RAM" if asked == "bram" else
             "the SDRAM, double-buffered, a two-row line buffer on chip")
    return (dataclasses.replace(design, frame_in=asked),
            f"[frame] the {size} frame in {where}: {why}")


#: Largest operand of one ECP5 MULT18X18D, and the narrowest yosys gives one (a chunk of
#: one bit is left to LUTs): the rule of yosys's ``mul2dsp`` techmap for ECP5.
DSP_MAX_WIDTH = 18
DSP_MIN_WIDTH = 2


def multiplier_tiles(a_width, b_width):
    """MULT18X18Ds yosys uses for an ``a_width`` x ``b_width`` product: each operand is cut
    into 18-bit chunks (the last one shorter); every pair of chunks both at least two bits
    wide takes one multiplier, the others go to LUTs. (Checked against yosys 0.70's
    ``synth_ecp5`` on lone products of 17 to 40 bits, signed and unsigned, and against
    every grid record in ``docs/results/grid-ecp5.json``.)"""
    def chunks(w):
        out = [DSP_MAX_WIDTH] * (w // DSP_MAX_WIDTH)
        if w % DSP_MAX_WIDTH:
            out.append(w % DSP_MAX_WIDTH)
        return out
    return sum(1 for ca in chunks(a_width) for cb in chunks(b_width)
               if ca >= DSP_MIN_WIDTH and cb >= DSP_MIN_WIDTH)


def grid_multipliers(widths, n_slots, *, macs=1, compare_bits=None):
    """Multipliers of a grid, from the operand widths the gateware gives its MACs: every
    nano processor's MACs and every selector's MAC (its eq. 3 limb plan)."""
    # the MAC negates operand a in front of the multiplier: one bit more (the operand
    # widths of NanoProcessor.mac_a_width / mac_b_width, without building one)
    per_np = macs * multiplier_tiles(max(widths.xp, widths.e) + 1, max(widths.xp, widths.d))
    limbs = GridTiming.plan(n_slots, widths, macs=macs, compare_bits=compare_bits).limbs
    # a selector's MAC takes limbs of a on one port and of b on the other; a limb is never
    # wider than its operand, and yosys trims the constant-zero top of a wider port
    op_a, op_b = compare_bits or widths.a, compare_bits or widths.b
    per_selector = 0 if limbs is None else multiplier_tiles(min(limbs.la, op_a),
                                                            min(limbs.lb, op_b))
    return n_slots * per_np + (n_slots - 1) * per_selector


def shader_multipliers(design):
    """Multipliers of the shader's two depth products (``a * M`` and ``O * b``), each on a
    split :class:`~crema_hw.gateware.mac.MAC` of its operands (17-bit pieces,
    :meth:`MAC.multipliers <crema_hw.gateware.mac.MAC.multipliers>`). Counted in 18-bit
    chunks instead, the 12-bit knot's 35-bit ``a`` and ``b`` came out three short of the
    nine placed."""
    w = design.config.widths
    return (MAC.multipliers(w.a + 1, design.m_width + 1)
            + MAC.multipliers(design.o_width + 1, w.b + 1))


def frame_multipliers(design):
    """Multipliers of the frame's pixel addresses: the ray generator's tag and the
    frame-buffer reader's address each multiply a row by the frame's width, a shift where
    the width is a power of two and one multiplier otherwise (measured: two more at
    320x240 than at 256x128)."""
    w = design.width
    return 0 if w & (w - 1) == 0 else 2


def multipliers(design):
    """Multipliers of a design: its grid (:func:`grid_multipliers`), the shader's
    (:func:`shader_multipliers`) and the frame's addresses (:func:`frame_multipliers`)."""
    return (grid_multipliers(design.config.widths, design.config.n_slots, macs=design.macs,
                             compare_bits=design.compare_bits)
            + shader_multipliers(design) + frame_multipliers(design))


def estimate(design):
    """LUTs, multipliers and block RAMs the design needs (``lut``, ``dsp``, ``ebr``)."""
    if design.engine == "stream":
        return stream_estimate(design)
    w = design.config.widths
    n = design.config.n_slots
    lut = LUT_FIXED + n * (LUT_PER_SLOT + LUT_PER_SLOT_PER_BIT * w.b)
    if design.macs == 3:
        # two more MACs' accumulators and the edge-term RAMs per component
        lut += n * MAC_LUTS_PER_BIT * 2 * w.s_acc
    if getattr(design, "frame_in", "bram") == "sdram":
        lut += SDRAM_FB_LUT
    ebr = scene_ebr(design) + frame_ebr(design)
    return {"lut": int(lut), "dsp": multipliers(design), "ebr": ebr}


#: LUTs of one ray unit of the streaming engine: ``UNIT_LUT + UNIT_LUT_PER_BIT * b``
#: (its MAC's accumulator, the sums and flags of eq. 2, the selector, the two rays and the
#: output chain all grow with the datapath). Fitted, rounded up, to nextpnr on LFE5U-85F:
#: 16 units at b = 29 took 21,342 LUTs in all, 32 units at b = 35 took 44,775
#: (``docs/design.md``, Streaming engine).
UNIT_LUT = 30
UNIT_LUT_PER_BIT = 36
#: Fixed logic of the streaming engine besides :data:`LUT_FIXED` (setup unit, stream
#: control), and the cull row's priority encoder per cluster.
STREAM_LUT_FIXED = 1300
STREAM_LUT_PER_CLUSTER = 6
#: What the shadow pass adds: fixed (the light's setup and movement, the shader's dark
#: colours; the shadow cull is :data:`SHADOW_CULL_LUT`) and per unit (the shadow
#: direction's registers, the shadow compare; the dividers are
#: :data:`DIVIDER_LUT_PER_BIT`) beyond the wider datapath :data:`UNIT_LUT_PER_BIT` already
#: counts. Fitted, rounded up, to nextpnr on LFE5U-85F: the knot on its ground took 23,991
#: LUTs at 8 units and 41,059 at 16 (``docs/design.md``, Shadows), with the ROM's shadow
#: table then.
SHADOW_LUT_FIXED = 2300
#: What a ray unit's two more MACs, the adds of their products and its hit queue (16
#: entries of LUT RAM, its pointers, ``hold`` and ``busy``) add to it: an estimate from
#: their parts (two accumulators and two adds of about 30 bits, about 20 LUT RAM blocks),
#: before the first three-MAC build.
THREE_MAC_UNIT_LUT = 300
#: The same for a four-MAC unit (a fourth MAC, its operand's multiplexer, ``s_4`` and its
#: sum with ``s_3``; the selector in LUTs, :class:`~crema_hw.gateware.selector.
#: SerialSelector`, instead of on a multiplier): the three-MAC unit's and the 66 LUTs more
#: that ``tools.unit_cost`` measured for a four-MAC unit at the knot's widths (1,211
#: against 1,145; its compare 331 LUTs against 360 and a multiplier), rounded up, before
#: the first four-MAC build.
FOUR_MAC_UNIT_LUT = 370
SHADOW_UNIT_LUT = 100
#: LUTs of the per-frame cull (:class:`~crema_hw.gateware.cullunit.CullUnit`: the box
#: accumulators, its two multipliers' sums, the two dividers, the interval bounds and the
#: line bits). Fitted, rounded up, to the first default build with it: 29,450 LUTs
#: against 25,989 before, less the cluster-count terms of the 73 more clusters.
CULL_LUT_FIXED = 3100
#: LUTs of the shadow cull (:class:`~crema_hw.gateware.shadowcull.ShadowCull`: the tile
#: box's fold, the six pair units' operand multiplexers and compares): an
#: estimate from its parts before its first build.
SHADOW_CULL_LUT = 1200
#: LUTs per bit of a ray unit's hit-point divider (the magnitude of ``Ds_c``, the trial
#: subtraction, the remainder's multiplexer), three a unit. Fitted, rounded up, to the
#: first default build with them: 35,387 LUTs placed against 30,826 estimated without.
DIVIDER_LUT_PER_BIT = 5


def stream_memories(design):
    """Block RAMs of the streaming engine's tables: vertices, edge terms, slot metadata,
    the cull table (none with the cull on the chip) or the per-frame cull's memories. Each is counted in the best of the DP16KD modes (:func:`~crema_hw.gateware.banks.
    ebr_blocks`), which the banked slot tables take exactly (``bank_words_for``)."""
    w = design.config.widths
    uw = unit_widths(w, design.shadow)
    t = 2 if design.shadow is not None else 1      # the light's tables beside the eye's
    s = design.config.n_slots
    vert = max(w.coord, w.id + 1, 2)
    # the cull table's rows: the tiles' masks (none with the cull on the chip)
    clusters = s // design.cluster
    planes = getattr(design, "planes", None)
    rows = 1 if design.masks is None or planes is not None else design.masks.shape[0]
    cull = 0
    if planes is not None:      # the per-frame cull: boxes, intervals, line memories
        cull = (ebr_blocks(clusters, 6 * w.coord + 1)
                + ebr_blocks(clusters, 8 * (planes.index_bits + 1) + 1)
                + ebr_blocks(max(2, planes.tile_rows), clusters)
                + ebr_blocks(max(2, planes.tile_cols), clusters))
    if design.macs != 1:      # three columns of eight words a slot (E_COLUMN_STRIDE)
        etab = 3 * ebr_blocks(s * E_COLUMN_STRIDE, uw.e)
        if design.macs == 4:  # and edge 4's column, four words a slot
            etab += ebr_blocks(s * E4_STRIDE, uw.e)
    else:
        etab = ebr_blocks(t * s * SLOT_STRIDE, uw.e)
    return (ebr_blocks(s * SLOT_STRIDE, vert) + etab
            + ebr_blocks(t * s, meta_layout(uw).size)
            + ebr_blocks(rows, clusters) + cull)


def unit_multipliers(design):
    """Multipliers of one ray unit of a streaming-engine design: its MAC (``E[k][c] *
    D[c]``, split into pieces for the shadow pass's wide operands), its selector's MAC
    (eq. 3 limbs; none with four MACs, whose selector is in LUTs) and, with shadows, its
    shadow compare's."""
    w = design.config.widths
    sw = design.shadow
    limbs = plan_limbs(w.a, w.b, CLOCKS_PER_SLOT)
    a_w, b_w, _, split = RayUnit.mac_shape(w, sw)
    if split:   # its own partial products (operand a one bit wider for ``sub``)
        mac = sum(1 for _, wa, _ in MAC.pieces(a_w + 1, True)
                  for _, wb, _ in MAC.pieces(b_w, True)
                  if wa >= DSP_MIN_WIDTH and wb >= DSP_MIN_WIDTH)
    else:
        mac = multiplier_tiles(a_w + 1, b_w)
    if sw is not None:      # the shadow compare's limb MAC (RayUnit)
        mac += multiplier_tiles(18, 18)
    mac *= design.macs if design.engine == "stream" else 1    # three MACs: one a component
    if design.macs == 4:
        return mac
    return mac + multiplier_tiles(min(limbs.la, w.a), min(limbs.lb, w.b))


def stream_multipliers(design):
    """Multipliers of the streaming engine: each ray unit's (:func:`unit_multipliers`),
    the setup unit's MAC, the shader's two, the frame's addresses
    (:func:`frame_multipliers`), the per-frame cull's two and, with shadows, the shadow
    cull's twelve (two a pair unit)."""
    uw = unit_widths(design.config.widths, design.shadow)
    setup = multiplier_tiles(max(uw.xp, uw.e) + 1, uw.xp)
    planes = getattr(design, "planes", None)
    cull = (2 * multiplier_tiles(planes.normal_bits, design.config.widths.coord + 1)
            if planes is not None else 0)
    return (design.units * unit_multipliers(design) + setup + shader_multipliers(design)
            + frame_multipliers(design) + cull + shadow_cull_multipliers(design))


def shadow_cull_multipliers(design):
    """Multipliers of the shadow cull (:class:`~crema_hw.gateware.shadowcull.ShadowCull`,
    with shadows and the per-frame cull): two for each of its six pair units."""
    if design.shadow is None or getattr(design, "planes", None) is None:
        return 0
    return 12 * multiplier_tiles(ShadowCull.m_width_for(design.config.widths.coord),
                                 ShadowCull.k_width_for(design.shadow))


def divider_width(design):
    """(shadows) Signed width of a ray unit's hit-point divider: the shadow direction or
    the divisor ``b`` shifted by the quotient's bits, whichever is wider, and a sign."""
    w = design.config.widths
    uw = unit_widths(w, design.shadow)
    return max(uw.d, w.b + design.shadow.offset) + 1


def unit_luts(design):
    """LUTs of one ray unit of a streaming-engine design: :data:`UNIT_LUT` and
    :data:`UNIT_LUT_PER_BIT` per bit of its denominators, and what shadows
    (:data:`SHADOW_UNIT_LUT`) or three or four MACs (:data:`THREE_MAC_UNIT_LUT`,
    :data:`FOUR_MAC_UNIT_LUT`) add."""
    uw = unit_widths(design.config.widths, design.shadow)
    return (UNIT_LUT + UNIT_LUT_PER_BIT * uw.b
            + (SHADOW_UNIT_LUT + 3 * DIVIDER_LUT_PER_BIT * divider_width(design)
               if design.shadow is not None else 0)
            + {1: 0, 3: THREE_MAC_UNIT_LUT, 4: FOUR_MAC_UNIT_LUT}[design.macs])


def stream_estimate(design):
    """LUTs, multipliers and block RAMs of a streaming-engine design."""
    n_clusters = design.config.n_slots // design.cluster
    lut = (LUT_FIXED + STREAM_LUT_FIXED + STREAM_LUT_PER_CLUSTER * n_clusters
           + design.units * unit_luts(design))
    if design.shadow is not None:
        lut += SHADOW_LUT_FIXED
        if getattr(design, "planes", None) is not None:
            lut += SHADOW_CULL_LUT
    if getattr(design, "planes", None) is not None:
        lut += CULL_LUT_FIXED
    if getattr(design, "frame_in", "bram") == "sdram":
        lut += SDRAM_FB_LUT
    ebr = scene_ebr(design) + frame_ebr(design) + stream_memories(design)
    return {"lut": int(lut), "dsp": stream_multipliers(design), "ebr": ebr}


def largest_stream_fit(design, variant):
    """Largest slot count of a streaming engine of this design's units and widths: its
    tables and the ROM in the variant's block RAMs (logic does not grow with slots but
    for the cull row)."""
    res = DEVICE_RESOURCES[variant]
    lo, hi = 0, 1 << 16
    while lo < hi:
        mid = (lo + hi + 1) // 2
        n = -(-mid // design.cluster) * design.cluster
        trial = dataclasses.replace(design, config=dataclasses.replace(design.config,
                                                                        n_slots=n),
                                    words=[0] * (len(design.words)
                                                 + 17 * (n - design.config.n_slots)))
        est = stream_estimate(trial)
        if est["ebr"] <= res["ebr"] and est["lut"] <= lut_budget(variant):
            lo = mid
        else:
            hi = mid - 1
    return lo


def largest_stream_units(design, variant):
    """The most ray units (a power of two, at most the design's) whose logic, LUTs and
    multipliers, fits the variant at this design's widths and slots; 0 when not even one
    does."""
    res = DEVICE_RESOURCES[variant]
    units = design.units
    while units >= 1:
        est = stream_estimate(dataclasses.replace(design, units=units))
        if est["lut"] <= lut_budget(variant) and est["dsp"] <= res["dsp"]:
            return units
        units //= 2
    return 0


def largest_fit(design, variant):
    """Largest slot count at this design's widths within the variant's LUT budget
    (:func:`~crema_hw.flow.lut_budget`: what nextpnr still routes) and its DSPs."""
    if design.engine == "stream":
        return largest_stream_fit(design, variant)
    res = DEVICE_RESOURCES[variant]
    per = estimate(design)
    n = design.config.n_slots
    per_slot_lut = (per["lut"] - LUT_FIXED) / n
    one = dataclasses.replace(design, config=dataclasses.replace(design.config, n_slots=1))
    fixed_dsp = multipliers(one) - (per["dsp"] - multipliers(one)) / max(1, n - 1) \
        if n > 1 else 0
    per_slot_dsp = (per["dsp"] - fixed_dsp) / n
    fit = min(int((lut_budget(variant) - LUT_FIXED) / per_slot_lut),
              int((res["dsp"] - fixed_dsp) / per_slot_dsp))
    return max(0, fit)


def _what_fits(design, variant):
    """The refusal's hint: the largest slot count that fits, or, for a streaming engine
    whose logic is what does not fit, the most ray units that do."""
    slots = largest_fit(design, variant)
    if design.engine != "stream":
        return f"at most {slots} slots fit at these widths"
    if slots:
        return f"at most {slots} slots fit at these widths with {design.units} ray units"
    units = largest_stream_units(design, variant)
    if units:
        return (f"the logic of at most {units} ray units fits at these widths "
                f"(--units {units})")
    return "not even one ray unit fits at these widths"


def check_fits(design, variant):
    """Raise :class:`CremaError` naming what fits when the design is too big."""
    res = DEVICE_RESOURCES[variant]
    est = estimate(design)
    over = [k for k in ("lut", "dsp", "ebr")
            if est[k] > (lut_budget(variant) if k == "lut" else res[k])]
    if over:
        bigger = [v for v, r in DEVICE_RESOURCES.items()
                  if est["lut"] <= lut_budget(v) and est["ebr"] <= r["ebr"]
                  and est["dsp"] <= r["dsp"]]
        hint = (f"; it fits the {', '.join(bigger)}" if bigger else "")
        raise CremaError(
            f"design does not fit ULX3S-{variant} ({res['device']}): needs about "
            f"{est['lut']} LUTs, {est['dsp']} multipliers and {est['ebr']} block RAMs, the "
            f"device routes {lut_budget(variant)} LUTs and has {res['dsp']} multipliers and "
            f"{res['ebr']} block RAMs; " + _what_fits(design, variant) + hint)
    return est
