"""Data layouts shared by the geometry gateware."""

from amaranth.lib import data

__all__ = ["hit_layout", "vec3"]


def hit_layout(a_width, b_width, id_width):
    """A hit record (twin of :class:`crema_hw.model.Hit`).

    Members
    -------
    valid : 1 bit
    back : 1 bit, the ray met the slot normal from behind (original ``b > 0``)
    id : unsigned ``id_width``, triangle id
    a, b : unsigned ``a_width`` / ``b_width``, eq. 2 numerator and denominator after sign
        normalisation (``b > 0``, ``a > 0``), so ``t = a / b``
    """
    return data.StructLayout({
        "valid": 1, "back": 1, "id": id_width, "a": a_width, "b": b_width,
    })


def vec3(shape):
    """Three components x, y, z of ``shape``."""
    return data.ArrayLayout(shape, 3)
