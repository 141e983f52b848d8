"""Refuse designs that cannot fit before synthesis, from measured per-slot costs.

The coefficients are upper bounds fitted to place-and-route results of this project
(``docs/results/grid-ecp5.json``): LUTs and DSPs grow linearly with the slot count; the
frame buffer and the scene ROM take block RAM.
"""

import math

from .errors import CremaError
from .flow import DEVICE_RESOURCES, lut_budget

__all__ = ["estimate", "check_fits", "largest_fit"]

#: LUTs per slot (nano processor and its selector): ``LUT_PER_SLOT + LUT_PER_SLOT_PER_BIT
#: * b``. Fitted (rounded up) to nextpnr on LFE5U-85F: the 8-bit grid takes 1,013 LUTs per
#: slot at b = 22 (8 and 16 slots, ``docs/results/grid-ecp5.json``), the default ray
#: tracer about 1,280 per slot at b = 30 (34,235 LUTs for 24 slots).
LUT_PER_SLOT = 290
LUT_PER_SLOT_PER_BIT = 34
#: Fixed logic: loader, ray generator, shader, video, control.
LUT_FIXED = 3500
#: 18 Kbit block RAMs (DP16KD) for ``words`` 32-bit words / ``pixels`` 16-bit pixels.


def _ebr(words, pixels):
    rom = 2 * math.ceil(words / 512)        # 512 x 36 mode; two read ports (loader, shader)
    fb = math.ceil(pixels / 1024)           # 1K x 18 mode
    return rom + fb


def estimate(design):
    w = design.config.widths
    n = design.config.n_slots
    lut = LUT_FIXED + n * (LUT_PER_SLOT + LUT_PER_SLOT_PER_BIT * w.b)
    # the nano processor's MAC: (max(xp, e) + 1) x max(xp, d) signed; a selector: one 18x18
    np_mult = math.ceil((max(w.xp, w.e) + 1) / 18) * math.ceil(max(w.xp, w.d) / 18)
    dsp = n * np_mult + (n - 1) + 6
    ebr = _ebr(len(design.words), design.width * design.height)
    return {"lut": int(lut), "dsp": dsp, "ebr": ebr}


def largest_fit(design, variant):
    """Largest slot count at this design's widths within the variant's LUT budget
    (:func:`~crema_hw.flow.lut_budget`: what nextpnr still routes) and its DSPs."""
    res = DEVICE_RESOURCES[variant]
    per = estimate(design)
    n = design.config.n_slots
    per_slot_lut = (per["lut"] - LUT_FIXED) / n
    per_slot_dsp = (per["dsp"] - 5) / n
    fit = min(int((lut_budget(variant) - LUT_FIXED) / per_slot_lut),
              int((res["dsp"] - 5) / per_slot_dsp))
    return max(0, fit)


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
            f"{res['ebr']} block RAMs; at most "
            f"{largest_fit(design, variant)} slots fit at these widths{hint}")
    return est
