"""The scene ROM's format, as both its writer (:mod:`crema_hw.rom`) and the gateware that
reads it (the loader, the scene ROM's banks, the streaming engine's cull table) know it:
the header's fields, the cull table's shape and the whitening of the words in block RAM.
The page for users is ``docs/rom-format.md``."""

import struct
import zlib
from dataclasses import fields

import numpy as np

from .widths import Widths

__all__ = ["MAGIC", "VERSION", "HEADER_FIELDS", "HEADER_WORDS", "SHADING_CODES",
           "BLOCK_WORDS", "ECPBRAM_RUN", "cull_row_words", "cull_table_rows",
           "WHITEN_RUN_BITS", "WHITEN_MAX_WORDS", "whitening_terms", "whitening", "whiten"]

MAGIC = 0x414D5243          # b"CRMA" little-endian
VERSION = 5
#: Header fields in order; each is one 32-bit word ("s" signed, "u" unsigned).
HEADER_FIELDS = (
    ("magic", "u"), ("version", "u"), ("format_tag", "u"), ("header_words", "u"),
    ("n_slots", "u"),
    ("n_triangles", "u"), ("cull_rows", "u"), ("cull_row_words", "u"), ("cull_units", "u"),
    ("cull_cluster", "u"), ("coord_bits", "u"), ("dir_bits", "u"), ("frac_bits", "u"),
    ("width", "u"), ("height", "u"), ("shading", "u"), ("background", "u"),
    ("depth_m_lo", "u"), ("depth_m_hi", "u"), ("depth_o_lo", "u"), ("depth_o_hi", "u"),
    ("depth_g", "u"),
    ("eye_x", "s"), ("eye_y", "s"), ("eye_z", "s"),
    ("d0_x", "s"), ("d0_y", "s"), ("d0_z", "s"),
    ("du_x", "s"), ("du_y", "s"), ("du_z", "s"),
    ("dv_x", "s"), ("dv_y", "s"), ("dv_z", "s"),
    ("shadows", "u"), ("light_x", "s"), ("light_y", "s"), ("light_z", "s"), ("dark_at", "u"),
    ("shadow_rows", "u"),
) + tuple((f"w_{f.name}", "u") for f in fields(Widths))
HEADER_WORDS = len(HEADER_FIELDS)
SHADING_CODES = {"diffuse": 0, "depth": 1}


#: Words of one block RAM as the ROM is mapped (512 x 36); ROM sizes in a design are
#: rounded up to whole blocks.
BLOCK_WORDS = 512


#: ecpbram finds an image by the pattern of each bit over each run of this many words.
ECPBRAM_RUN = 512


def cull_row_words(n_clusters):
    """32-bit ROM words per cull-table row (one bit per cluster)."""
    return -(-n_clusters // 32)


def cull_table_rows(tiles, clusters, shadows):
    """Rows of a streaming engine's cull table: one per tile, then with shadows one per
    cluster (the shadow table's)."""
    return tiles + (clusters if shadows else 0)


#: Address bits inside one run of :data:`ECPBRAM_RUN` words (the word's place in its
#: block RAM); the bits above number the run.
WHITEN_RUN_BITS = (ECPBRAM_RUN - 1).bit_length()
#: The largest ROM the whitening keeps distinct: as many runs as a run has words' address
#: bits can tell apart (2**9 runs of 512 words; the LFE5U-85F has 208 block RAMs).
WHITEN_MAX_WORDS = ECPBRAM_RUN << WHITEN_RUN_BITS


def whitening_terms(bit):
    """The terms of whitening bit ``bit`` (0-31) of a word at address ``a = 512 r + x``:
    ``(x_mask, r_mask, (p, q), rotation)`` for
    ``parity(x & x_mask) ^ parity(r & r_mask) ^ (x_p & x_q) ^ XOR_s (r_s & x_(s + bit) % 9)``.

    Why these terms make every bit slice of a run distinct for *any* repeated contents
    (ecpbram's condition, :func:`ecpbram_clash`): two runs ``r != r'`` of the same bit
    differ in their mask by a non-constant affine function of ``x`` (the rotated
    ``r ^ r'``), which is balanced, so neither equal nor complementary; two different bits
    differ by ``x_p x_q ^ x_p' x_q'`` plus affine terms (distinct pairs), which is not
    affine at all. So equal contents never give equal slices; contents that happen to
    differ by exactly such a function are left to :func:`ecpbram_clash` to find."""
    if not 0 <= bit < 32:
        raise ValueError(f"a ROM word has bits 0 to 31, not {bit!r}")
    n = WHITEN_RUN_BITS
    seed = zlib.crc32(struct.pack("<I", bit) + b"crema-hw rom whitening")
    pairs = [(p, q) for p in range(n) for q in range(p + 1, n)]
    return seed & ((1 << n) - 1), (seed >> n) & ((1 << n) - 1), pairs[bit], bit % n


def whitening(addresses):
    """The whitening words at ROM word addresses ``addresses`` (a numpy array of
    ``uint32``; golden twin of :func:`crema_hw.gateware.scenerom.whitening_value`)."""
    a = np.asarray(addresses, np.int64)
    if a.size and (a.min() < 0 or a.max() >= WHITEN_MAX_WORDS):
        raise ValueError(f"ROM addresses run from 0 to {WHITEN_MAX_WORDS - 1}")
    n = WHITEN_RUN_BITS
    x, r = a & ((1 << n) - 1), a >> n
    xb = [(x >> i) & 1 for i in range(n)]
    out = np.zeros(a.shape, np.int64)
    for bit in range(32):
        xm, rm, (p, q), rot = whitening_terms(bit)
        v = np.bitwise_count(x & xm) ^ np.bitwise_count(r & rm) ^ (xb[p] & xb[q])
        for s in range(n):
            v = v ^ (((r >> s) & 1) & xb[(s + rot) % n])
        out |= (v & 1) << bit
    return out.astype(np.uint32)


def whiten(words):
    """The words as the scene ROM's block RAMs hold them: each ROM word XOR the
    :func:`whitening` of its address (its own inverse: the loader XORs it off on every
    read). Slot records repeat bit patterns over whole block RAMs (their sign bits), which
    ``ecpbram`` cannot tell apart; whitened, every block's slices differ, so a finished
    bitstream's ROM of any size can be swapped."""
    w = np.asarray([int(v) & 0xFFFFFFFF for v in words], np.int64)
    return [int(v) for v in (w ^ whitening(np.arange(len(w))).astype(np.int64))]
