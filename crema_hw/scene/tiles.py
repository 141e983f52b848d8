"""The streaming engine's tiles and the planes that bound them, fixed by the camera's
directions (the eye may move; the directions do not): the shape of a tile (a block of
``tile_w x tile_h`` pixels, not a strip), the order in which the ray generator visits the
pixels, and the two families of side planes the per-frame cull tests
(:class:`CullPlanes`).

A side plane passes through the eye and one image row (or column) just outside a tile;
every ray of the tile lies on its inner side. With ``G(x, y) = D0 + x DU + y DV`` the
plane through the eye and row ``k`` is spanned by ``DU`` and ``G(0, k)``, so its normal
``DU x G(0, k) = DU x D0 + k (DU x DV)`` is *linear in k*: a row family is two vectors
``A, B`` with ``n(k) = A + k B`` (the column family likewise with ``DV``). That is what
lets the chip cull for the current eye with multiply-adds and a divider per cluster, no
table per tile (:mod:`crema_hw.model.cull`). The normals are taken from the camera words
shifted right by :attr:`CullPlanes.shift`, to keep them narrow; each family's margin (the
distance in pixels from the tile to its planes) is the least of :data:`PLANE_MARGINS` at
which every quantised direction of every tile lies on the inner side of both planes of its
tile, checked exactly on the directions themselves (the truncation of ``>> F``
included)."""

from dataclasses import dataclass

import numpy as np

from ..spec import ray_directions

__all__ = ["tile_shape", "tile_pixels", "CullPlanes", "cull_planes", "PLANE_MARGINS",
           "NORMAL_BITS", "index_range"]

#: Pixel margins tried for a family's planes, nearest first.
PLANE_MARGINS = (1, 2, 4, 8, 16, 64, 256)

#: Signed bits kept of the camera's DU and DV before the normals are formed: the normals
#: of the planes are products of the camera words shifted until DU and DV fit.
NORMAL_BITS = 12


def tile_shape(units):
    """``(tile_w, tile_h)`` of a tile of ``units`` rays (a power of two): as square as
    a power of two allows, the wider side across (16: 4 x 4, 32: 8 x 4, 8: 4 x 2)."""
    if units < 1 or units & (units - 1):
        raise ValueError(f"units must be a power of two, not {units!r}")
    b = units.bit_length() - 1
    tw = 1 << ((b + 1) // 2)
    return tw, units // tw


def tile_pixels(width, height, tile_w, tile_h):
    """The pixel addresses (``y * width + x``) of every tile in stream order, shape
    ``(tiles, tile_w * tile_h)``: tiles row by row, and within a tile its rows top down,
    each left to right. Tile ``t`` is tile row ``t // (width // tile_w)``, tile column
    ``t % (width // tile_w)``; strips (``tile_h`` 1) are raster order."""
    if width % tile_w or height % tile_h:
        raise ValueError(f"a {width}x{height} frame is not a whole number of "
                         f"{tile_w}x{tile_h} tiles")
    ty, tx, yy, xx = np.meshgrid(np.arange(height // tile_h), np.arange(width // tile_w),
                                 np.arange(tile_h), np.arange(tile_w), indexing="ij")
    y, x = ty * tile_h + yy, tx * tile_w + xx
    return (y * width + x).reshape(-1, tile_w * tile_h).astype(np.int64)


@dataclass(frozen=True)
class CullPlanes:
    """The side planes of every tile of a design, two linear families.

    Row family: the plane through the eye and image row ``k`` has normal
    ``row_a + k row_b``. Tile row ``r`` (pixel rows ``r * tile_h ..``) is bounded by the
    planes at ``k = r * tile_h - row_margin`` (its first side, oriented by ``row_sign``) and
    at ``k = r * tile_h + tile_h - 1 + row_margin`` (its second, oriented by
    ``-row_sign``): every ray ``D`` of the tile row has ``s n(k) . D >= 0`` for both.
    The column family likewise (``col_*``, tile columns of ``tile_w`` pixels). A family
    whose margin is None has no planes that hold (it culls nothing).

    Members
    -------
    tile_w, tile_h, width, height : int
    shift : int
        Bits the camera words are shifted right by before the normals are formed.
    row_a, row_b, col_a, col_b : tuple of three int
    row_sign, col_sign : int (+1 or -1)
    row_margin, col_margin : int or None
    """
    tile_w: int
    tile_h: int
    width: int
    height: int
    shift: int
    row_a: tuple
    row_b: tuple
    col_a: tuple
    col_b: tuple
    row_sign: int
    col_sign: int
    row_margin: object
    col_margin: object

    @property
    def tile_rows(self):
        return self.height // self.tile_h

    @property
    def tile_cols(self):
        return self.width // self.tile_w

    def family(self, f):
        """``(a, b, sign, margin, span, lines)`` of family 0 (rows) or 1 (columns):
        ``span`` the pixels a tile covers across the family's lines, ``lines`` the tile
        rows (columns)."""
        if f == 0:
            return (self.row_a, self.row_b, self.row_sign, self.row_margin, self.tile_h,
                    self.tile_rows)
        return (self.col_a, self.col_b, self.col_sign, self.col_margin, self.tile_w,
                self.tile_cols)

    def plane_index(self, f, side, line):
        """``k`` of the plane on ``side`` (0 first, 1 second) of tile row or column
        ``line`` in family ``f`` (the margin taken as 0 where the family has none)."""
        _, _, _, margin, span, _ = self.family(f)
        m = margin or 0
        return line * span - m if side == 0 else line * span + span - 1 + m

    @property
    def index_bits(self):
        """Signed bits of every plane index (the divider's quotient range): ``k`` in
        ``-2**(bits-1) .. 2**(bits-1) - 1``."""
        most = 1
        for f in (0, 1):
            _, _, _, _, _, lines = self.family(f)
            for side in (0, 1):
                for line in (0, lines - 1):
                    most = max(most, abs(self.plane_index(f, side, line)))
        return (most + 1).bit_length() + 1

    @property
    def families(self):
        """The families with planes, 0 (rows) and 1 (columns); a family without a
        margin culls nothing."""
        return [f for f in (0, 1) if self.family(f)[3] is not None]

    @property
    def normal_bits(self):
        """Signed bits of the largest component of ``a`` and ``b`` of both families."""
        most = max(abs(int(v)) for v in self.row_a + self.row_b + self.col_a + self.col_b)
        return max(2, most.bit_length() + 1)

    def as_dict(self):
        """Every field (JSON types) and the derived widths."""
        return {"tile_w": self.tile_w, "tile_h": self.tile_h, "shift": self.shift,
                "row_a": list(self.row_a), "row_b": list(self.row_b),
                "col_a": list(self.col_a), "col_b": list(self.col_b),
                "row_sign": self.row_sign, "col_sign": self.col_sign,
                "row_margin": self.row_margin, "col_margin": self.col_margin,
                "index_bits": self.index_bits, "normal_bits": self.normal_bits}


def index_range(bits):
    """``(k_lo, k_hi)`` of signed ``bits``-bit plane indices."""
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _verify(a, b, sign, margin, span, coords, dirs):
    """Every direction of every line of tiles on the inner side of both its planes.
    ``coords`` are the directions' pixel rows (columns) in the family's sense."""
    line = coords // span
    dots_a = dirs @ np.array(a, dtype=object)
    dots_b = dirs @ np.array(b, dtype=object)
    for side, s in ((0, sign), (1, -sign)):
        k = line * span - margin if side == 0 else line * span + span - 1 + margin
        val = dots_a + k.astype(object) * dots_b
        if not all(s * v >= 0 for v in val):
            return False
    return True


def cull_planes(rays, tile_w, tile_h):
    """The :class:`CullPlanes` of a camera (``rays``, a :class:`~crema_hw.scene.RayBasis`)
    for tiles of ``tile_w x tile_h`` pixels, verified exactly on its quantised
    directions."""
    w, h = rays.width, rays.height
    if w % tile_w or h % tile_h:
        raise ValueError(f"a {w}x{h} frame is not a whole number of {tile_w}x{tile_h} tiles")
    d0, du, dv = (tuple(int(v) for v in x) for x in (rays.d0, rays.du, rays.dv))
    most = max(abs(v) for v in du + dv)
    shift = max(0, most.bit_length() + 1 - NORMAL_BITS)
    d0s, dus, dvs = (tuple(v >> shift for v in x) for x in (d0, du, dv))
    row_a, row_b = _cross(dus, d0s), _cross(dus, dvs)
    col_a, col_b = _cross(dvs, d0s), _cross(dvs, dus)
    dirs = ray_directions(rays).astype(object)
    ys, xs = np.divmod(np.arange(w * h), w)
    found = {}
    for name, a, b, span, coords in (("row", row_a, row_b, tile_h, ys),
                                     ("col", col_a, col_b, tile_w, xs)):
        found[name] = (1, None)
        for margin in PLANE_MARGINS:
            sign = next((s for s in (1, -1)
                         if _verify(a, b, s, margin, span, coords, dirs)), None)
            if sign is not None:
                found[name] = (sign, margin)
                break
    return CullPlanes(tile_w, tile_h, w, h, shift, row_a, row_b, col_a, col_b,
                      found["row"][0], found["col"][0], found["row"][1], found["col"][1])
