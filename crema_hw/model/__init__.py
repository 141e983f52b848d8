"""Bit-exact golden model of the CREMA machine, one function per hardware module.

Each function computes exactly what its gateware twin computes, on numpy int64 arrays:

==========================  ===============================  =========================
function                    hardware module                  paper
==========================  ===============================  =========================
:func:`frame_setup`         NanoProcessor, per-frame phase   eq. 1 edge terms, eq. 2 a
:func:`ray_directions`      RayGenerator                     camera
:func:`edge_volumes`        NanoProcessor, per-ray phase     eq. 1 (D . E)
:func:`denominators`        NanoProcessor                    eq. 2 (b = sum of s)
:func:`hit_flags`           NanoProcessor                    hit rule
:func:`closer`              Selector                         eq. 3
:func:`pair_choice`         NanoProcessor pair choice        eq. 3's outcome, no product
:func:`nano_processor`      NanoProcessor output             eqs. 1-3
:func:`selector`            Selector                         eq. 3
:func:`tree_reduce`         SelectorTree                     eq. 3, log2 stages
:func:`shade`               Shader                           depth / one light
:func:`shadow_directions`   ray unit, shadow pass            ``Ds = b (P - L) + a D``
:func:`trace_shadows`       StreamEngine, shadow pass        eq. 1-3 from the light
``shadowcull`` functions    ray unit dividers, ShadowCull    the shadow pass's cull
:func:`pack_pixel`          frame buffer word (RGB565)
==========================  ===============================  =========================

Exactness: all values up to the ``s``, ``b`` and ``a`` widths fit int64 for every precision
the scene pipeline accepts (``crema_hw.widths.MODEL_INT64_BITS``). The eq. 3 products
``a_i * b_j`` reach past 64 bits; :func:`wide_mul` forms them exactly as two int64 limbs
(split 31-bit arithmetic), and the depth shader's ``a * M`` uses Python integers.

Modules: :mod:`.nano` (the nano processor), :mod:`.select` (selectors, tree), :mod:`.render`
(camera, whole grid, shader, frame), :mod:`.shadow` (shadow rays from the point light),
:mod:`.video` (TMDS, test pattern); beside them the streaming engine's twins,
:mod:`.stream`, :mod:`.cull` (the per-frame cull) and :mod:`.shadowcull` (the shadow pass's
cull per tile), imported from their modules. Every name of the first list is
also available from ``crema_hw.model`` itself. Render a frame with
``python -m crema_hw.model [SCENE] --out frame.png [--ids frame.npz]`` (:mod:`.__main__`).
"""

from .nano import (denominators, edge_volumes, frame_setup, hit_flags, nano_processor,
                   normalise, pair_choice, slot_folds)
from .render import (Frame, depth_from_hits, pack_pixel, ray_directions, render, shade,
                     trace, unpack_pixel)
from .select import Hit, closer, narrow, nearest, selector, tree_reduce, tree_shape, wide_mul
from .shadow import lit_flags, occluded_by, shadow_directions, trace_shadows
from .video import PATTERN_BARS, TMDS_CONTROL, pattern_pixel, tmds_decode, tmds_encode

__all__ = ["Hit", "frame_setup", "ray_directions", "edge_volumes", "denominators",
           "hit_flags", "normalise", "slot_folds", "pair_choice", "wide_mul", "closer",
           "narrow", "nano_processor", "selector", "tree_reduce", "tree_shape", "nearest",
           "trace", "shade", "pack_pixel", "unpack_pixel", "render", "Frame",
           "depth_from_hits", "tmds_encode", "tmds_decode", "pattern_pixel", "TMDS_CONTROL",
           "PATTERN_BARS", "shadow_directions", "occluded_by", "trace_shadows", "lit_flags"]
