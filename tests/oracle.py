"""An independent exact oracle: Moller-Trumbore in rational arithmetic (Fractions).

It shares no code with the golden model's edge-volume formulation, so agreement between
the two is evidence that the model's integer test is right.
"""

from fractions import Fraction


def _sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b):
    return sum(a[i] * b[i] for i in range(3))


def hit_t(p, d, tri):
    """Exact ray parameter t of the hit of ray p + t d with the closed triangle, or None."""
    t = _hit_param([Fraction(int(v)) for v in p], [Fraction(int(v)) for v in d], tri)
    return t if t is not None and t > 0 else None


def nearest(p, d, triangles):
    """``(id, t)`` of the nearest hit among ``{id: (A, B, C)}``; ties go to the lower id."""
    best = None
    for tid in sorted(triangles):
        t = hit_t(p, d, triangles[tid])
        if t is not None and (best is None or t < best[1]):
            best = (tid, t)
    return best


def slot_triangles(slots, ids):
    """``{id: (A, B, C)}`` from slot arrays, in the slot winding."""
    out = {}
    for (a, b, c, d), (t1, t2) in zip(slots.tolist(), ids.tolist()):
        if t1 >= 0:
            out[t1] = (a, b, c)
        if t2 >= 0:
            out[t2] = (c, b, d)
    return out


def _hit_param(p, d, tri):
    """Exact parameter of the closed triangle's hit by ``p + t d`` (any rationals), or
    None when the line misses it or lies in its plane."""
    a, b, c = ([Fraction(v) for v in x] for x in tri)
    e1, e2 = _sub(b, a), _sub(c, a)
    pv = _cross(d, e2)
    det = _dot(e1, pv)
    if det == 0:
        return None
    tv = _sub(p, a)
    u = _dot(tv, pv) / det
    qv = _cross(tv, e1)
    v = _dot(d, qv) / det
    if u >= 0 and v >= 0 and u + v <= 1:
        return _dot(e2, qv) / det
    return None


def hit_point(p, d, a, b):
    """The exact point ``P + (a/b) D`` of a hit record."""
    t = Fraction(int(a), int(b))
    return [Fraction(int(p[i])) + t * int(d[i]) for i in range(3)]


def segment_blocked(light, x, triangles):
    """Some triangle of ``{id: (A, B, C)}`` meets the open segment from ``light`` to the
    point ``x`` (rationals) strictly between its ends: ``x`` is in shadow."""
    p = [Fraction(int(v)) for v in light]
    d = _sub(x, p)
    for tri in triangles.values():
        t = _hit_param(p, d, tri)
        if t is not None and 0 < t < 1:
            return True
    return False
