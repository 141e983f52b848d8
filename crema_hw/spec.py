"""Definitions the gateware, the golden model and the scene ROM share.

Nothing here depends on Amaranth or on the golden model: both sides import these facts
from this one place, so the gateware never imports ``crema_hw.model`` (and vice versa
the model never imports gateware).

* the slot record (:data:`SLOT_RECORD`): the words of one slot as the scene ROM stores
  them and as the load bus carries them to a nano processor;
* the edge order of a slot (:data:`EDGES`), which fixes the setup program and eq. 1;
* the fold sign of a slot (:func:`slot_folds`), which the ROM carries for the pair choice;
* the ray generator's directions (:func:`ray_directions`), which the scene compiler's
  culling and the golden model both take;
* the shape of the selector tree (:func:`tree_shape`);
* the clocks a three-MAC streaming engine's hit queues depend on (:class:`QueueTiming`);
* the TMDS control symbols (:data:`TMDS_CONTROL`) and the test pattern's bars
  (:data:`PATTERN_BARS`) of the video path.
"""

from typing import NamedTuple

import numpy as np

__all__ = ["QueueTiming", "EDGES", "SLOT_RECORD", "SLOT_WORDS", "SLOT_COORD_WORDS", "SLOT_ID1", "SLOT_ID2",
           "SLOT_FOLD", "EMPTY_SLOT", "slot_word", "slot_folds", "tree_shape", "TMDS_CONTROL",
           "PATTERN_BARS", "crc32_step", "crc32_masks", "CRC32_RESIDUE", "ROM_OK",
           "ROM_BAD_FORMAT", "ROM_OTHER_DESIGN", "ROM_CORRUPT", "ERROR_PIXEL", "ray_directions"]

#: The five edges of a slot (two triangles ABC and CBD sharing the edge BC), as vertex
#: index pairs in the order AB, BC, CA, BD, DC. Triangle 1 uses edges 0, 1, 2; triangle 2
#: uses -1 (CB), 3, 4.
EDGES = ((0, 1), (1, 2), (2, 0), (1, 3), (3, 2))

#: The slot record, one 32-bit word per entry, in order: the four vertices A, B, C, D as
#: signed x, y, z grid coordinates; the ids of triangle 1 (ABC) and triangle 2 (CBD),
#: negative for none; the fold sign of the pair (-1, 0, +1, see :func:`slot_folds`).
SLOT_RECORD = tuple(f"{v}_{c}" for v in "abcd" for c in "xyz") + ("id1", "id2", "fold")

#: Words per slot record.
SLOT_WORDS = len(SLOT_RECORD)


def slot_word(name):
    """Word number of a field of the slot record (``"id1"``, ``"c_z"``, ...)."""
    try:
        return SLOT_RECORD.index(name)
    except ValueError:
        raise KeyError(f"no slot record field {name!r}") from None


#: The coordinates are the first words of the record (A, B, C, D; x, y, z).
SLOT_COORD_WORDS = 12
SLOT_ID1 = slot_word("id1")
SLOT_ID2 = slot_word("id2")
SLOT_FOLD = slot_word("fold")
assert SLOT_RECORD[:SLOT_COORD_WORDS] == tuple(f"{v}_{c}" for v in "abcd" for c in "xyz")

#: The record of an empty slot (loaded where the scene has fewer slots than the design):
#: zero coordinates, no triangles, no fold.
EMPTY_SLOT = tuple(-1 if n in ("id1", "id2") else 0 for n in SLOT_RECORD)


def slot_folds(slots):
    """Sign of the fold of each slot, ``V(A, B, C, D) = (D - A) . ((B - A) x (C - A))``:
    -1, 0 (coplanar pair) or +1. It does not depend on the eye, so the scene ROM carries it
    and the nano processor's pair choice reads it (``crema_hw.model.pair_choice``)."""
    v = np.asarray(slots, np.int64)
    ab, ac, ad = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], v[:, 3] - v[:, 0]
    n1 = np.cross(ab, ac)
    return np.sign((n1 * ad).sum(-1))


def tree_shape(n):
    """Selector tree of ``n`` leaves: per stage, the number of selectors and whether an odd
    record passes through (registered) to the next stage."""
    stages = []
    while n > 1:
        stages.append((n // 2, n % 2 == 1))
        n = n // 2 + n % 2
    return stages


#: TMDS control symbols for (c1, c0) = 0..3 (DVI 1.0 section 3.2.2), bit 0 sent first.
TMDS_CONTROL = (0b1101010100, 0b0010101011, 0b0101010100, 0b1010101011)

#: The eight colour bars of the video test pattern, left to right.
PATTERN_BARS = ((255, 255, 255), (255, 255, 0), (0, 255, 255), (0, 255, 0),
                (255, 0, 255), (255, 0, 0), (0, 0, 255), (0, 0, 0))


# --------------------------------------------------------------------------- ROM check

#: Reflected polynomial of the CRC-32 the scene ROM carries (the zlib / IEEE 802.3 one).
CRC32_POLY = 0xEDB88320


def crc32_step(reg, word):
    """One 32-bit ROM word into the raw CRC-32 register (its four bytes, least significant
    first, as the little-endian image holds them). zlib's ``crc32(data)`` is
    ``~reg`` after all words, starting from ``reg = 0xFFFFFFFF``."""
    for k in range(4):
        reg ^= (word >> (8 * k)) & 0xFF
        for _ in range(8):
            reg = (reg >> 1) ^ (CRC32_POLY if reg & 1 else 0)
    return reg


def crc32_masks():
    """The step as XORs: bit ``i`` of the next register is the parity of
    ``reg & reg_mask[i]`` and ``word & word_mask[i]`` (the step is linear over GF(2), so
    the masks are read off the images of single bits). Returns ``(reg_mask, word_mask)``."""
    reg_mask, word_mask = [0] * 32, [0] * 32
    for j in range(32):
        r = crc32_step(1 << j, 0)
        w = crc32_step(0, 1 << j)
        for i in range(32):
            if (r >> i) & 1:
                reg_mask[i] |= 1 << j
            if (w >> i) & 1:
                word_mask[i] |= 1 << j
    return reg_mask, word_mask


def _residue():
    """The raw register after an image whose last word is the CRC-32 of the words before
    it: the same constant for every image (a property of the CRC)."""
    import struct
    import zlib
    data = [0x12345678, 0x0BADF00D]
    crc = zlib.crc32(struct.pack("<2I", *data))
    reg = 0xFFFFFFFF
    for w in data + [crc]:
        reg = crc32_step(reg, w)
    return reg


#: A ROM reader checks the whole image by comparing its register with this constant.
CRC32_RESIDUE = _residue()

#: Error codes of the scene ROM check (the loader's ``error`` output and the board LEDs).
ROM_OK, ROM_BAD_FORMAT, ROM_OTHER_DESIGN, ROM_CORRUPT = 0, 1, 2, 3

#: The frame-buffer word of the error screen shown instead of a frame when the scene ROM
#: is refused (plain red, RGB565).
ERROR_PIXEL = 0xF800


class QueueTiming(NamedTuple):
    """The clocks of a three-MAC streaming engine that its hit queues depend on
    (:attr:`crema_hw.gateware.StreamEngine.queue_timing`), all in the stream source's
    clocks.

    Members
    -------
    clocks_per_slot : int
        Clocks between the starts of two slots of a cluster.
    cluster : int
        Slots of a cluster (a clock between clusters).
    reach : int
        From the issue of a slot's first word to the clock its candidate enters a queue.
    gather : int
        Register stages of the fan-in trees that bring ``hold`` and ``busy`` back.
    hold_level : int
        Queue entries at which a unit holds the stream.
    compare : int
        Clocks of one compare (a queued candidate is taken at most this often).
    drain : int
        Clocks after the one following a tile's last word issue before its swap may go.
    """
    clocks_per_slot: int
    cluster: int
    reach: int
    gather: int
    hold_level: int
    compare: int
    drain: int


def ray_directions(rays, xs=None, ys=None):
    """The RayGenerator: ``D(x, y) = (D0 + x*DU + y*DV) >> F`` (arithmetic shift).

    By default every pixel in raster order, shape (H*W, 3); or the given ``xs, ys``.
    """
    if xs is None:
        ys, xs = np.mgrid[0:rays.height, 0:rays.width]
    xs = np.asarray(xs, np.int64).reshape(-1, 1)
    ys = np.asarray(ys, np.int64).reshape(-1, 1)
    acc = (np.asarray(rays.d0, np.int64)[None] + xs * np.asarray(rays.du, np.int64)[None]
           + ys * np.asarray(rays.dv, np.int64)[None])
    return acc >> rays.frac_bits
