"""Data layouts and bus signatures shared by the gateware.

The data flow is the paper's Figure 1, one direction only::

    SceneLoader --load--> Grid --hits--> Shader --pixels--> FrameBuffer --read--> video
         |                 ^                ^
         +--camera--> RayGenerator --rays--+ (Grid)
         +--shading / colours -------------> Shader

Every arrow is a :class:`wiring.Signature` declared here and joined with
:func:`wiring.connect`; the signatures are written from the producer's side (``Out``
flows from the producer to the consumer, ``In`` back).

Layouts
-------
:func:`hit_layout` (a hit record), :func:`ray_layout` (a ray and its tag),
:func:`result_layout` (a hit record and the tag of its ray), :func:`vec3`.

Signatures
----------
:class:`SceneLoadSignature` (slot records, the eye and the setup handshake),
:class:`SlotLoadSignature` (one nano processor's share of it), :func:`ray_stream`,
:func:`hit_stream`, :class:`CameraSignature`, :class:`ShadingSignature`,
:class:`ColourReadSignature`, :class:`PixelWriteSignature`, :class:`PixelReadSignature`.
"""

from amaranth import signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from ..spec import SLOT_WORDS
from .banks import READ_LATENCY

__all__ = ["hit_layout", "vec3", "ray_layout", "result_layout", "SceneLoadSignature",
           "SlotLoadSignature", "ray_stream", "hit_stream", "CameraSignature",
           "ShadingSignature", "ColourReadSignature", "PixelWriteSignature",
           "PixelReadSignature", "CAMERA_WIDTH", "PIXEL_BITS"]

#: Width of the camera vectors D0, DU, DV (one signed 32-bit ROM word per component).
CAMERA_WIDTH = 32

#: Bits of a frame-buffer word (RGB565).
PIXEL_BITS = 16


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


def ray_layout(d_width, tag_width):
    """A ray: its direction ``d`` (signed ``d_width`` per component) and ``tag`` (for example
    the pixel address), which travels with the ray to its result."""
    return data.StructLayout({"d": vec3(signed(d_width)), "tag": tag_width})


def result_layout(a_width, b_width, id_width, tag_width):
    """The nearest hit of a ray (``hit``, a :func:`hit_layout`), ``lit`` (the hit point is
    not in shadow; equal to ``hit.valid`` where no shadows are cast) and the ray's
    ``tag``."""
    return data.StructLayout({"hit": hit_layout(a_width, b_width, id_width), "lit": 1,
                              "tag": tag_width})


def ray_stream(d_width, tag_width):
    """Rays from the camera to a geometry engine: a valid/ready stream of
    :func:`ray_layout`. A ray is taken in a cycle with ``valid & ready``."""
    return stream.Signature(ray_layout(d_width, tag_width))


def hit_stream(a_width, b_width, id_width, tag_width):
    """Results from a geometry engine, in ray order: a stream of :func:`result_layout` that
    cannot be stalled (``always_ready``); ``valid`` is high for one cycle per ray."""
    return stream.Signature(result_layout(a_width, b_width, id_width, tag_width),
                            always_ready=True)


class SceneLoadSignature(wiring.Signature):
    """The scene load bus from the loader to the grid, with the per-frame setup.

    Members
    -------
    en : Out(1)
        A slot-record word is on the bus.
    slot : Out(range(n_slots))
        Which slot (nano processor) takes it.
    word : Out(range(SLOT_WORDS))
        Word number in the slot record (``crema_hw.spec.SLOT_RECORD``).
    data : Out(signed(32))
        The word.
    eye : Out(vec3(signed(coord_width)))
        The ray origin P for the per-frame setup.
    setup : Out(1)
        Pulse: every nano processor computes its per-frame terms for ``eye``.
    busy : In(1)
        The grid's setup is running (results are usable when it falls).
    cull_en : Out(1)
        Word ``cull_addr`` of the streaming engine's cull table is on ``data`` (a grid
        ignores it).
    cull_addr : Out(range(cull_words))
    light : Out(vec3(signed(coord_width)))
        The point light L, the origin of the shadow rays' setup (a design without
        shadows ignores it).
    shadows : Out(1)
        Cast shadows in this frame (the board's toggle; a design without them ignores it).
    """

    def __init__(self, n_slots, coord_width, cull_words=0):
        self.n_slots, self.coord_width = n_slots, coord_width
        self.cull_words = cull_words
        super().__init__({
            "en": Out(1), "slot": Out(range(max(2, n_slots))),
            "word": Out(range(SLOT_WORDS)), "data": Out(signed(32)),
            "eye": Out(vec3(signed(coord_width))), "setup": Out(1), "busy": In(1),
            "cull_en": Out(1), "cull_addr": Out(range(max(2, cull_words))),
            "light": Out(vec3(signed(coord_width))), "shadows": Out(1),
        })


class SlotLoadSignature(wiring.Signature):
    """One nano processor's share of the load bus (the grid decodes the slot number).

    Members
    -------
    en : Out(1)
    word : Out(range(SLOT_WORDS))
    data : Out(signed(32))
    """

    def __init__(self):
        super().__init__({"en": Out(1), "word": Out(range(SLOT_WORDS)),
                          "data": Out(signed(32))})


class CameraSignature(wiring.Signature):
    """The camera from the scene ROM to the ray generator:
    ``D(x, y) = (D0 + x*DU + y*DV) >> F``.

    Members
    -------
    d0, du, dv : Out(vec3(signed(32)))
    """

    def __init__(self):
        v = vec3(signed(CAMERA_WIDTH))
        super().__init__({"d0": Out(v), "du": Out(v), "dv": Out(v)})


class ShadingSignature(wiring.Signature):
    """Shading constants from the scene ROM to the shader.

    Members
    -------
    depth_mode : Out(1)
        Grey by depth (1) or the triangles' lit colours (0).
    background : Out(16)
        RGB565 word of pixels without a hit.
    depth_m, depth_o : Out(m_width), Out(o_width)
    depth_g : Out(6)
        The depth code ``((a*M)//b - O) >> g``.
    """

    def __init__(self, m_width, o_width):
        self.m_width, self.o_width = m_width, o_width
        super().__init__({"depth_mode": Out(1), "background": Out(PIXEL_BITS),
                          "depth_m": Out(m_width), "depth_o": Out(o_width),
                          "depth_g": Out(6)})


#: Clocks from a colour read's address to its data: the table's address register (the
#: ROM's block RAMs lie across the die from the shader) and the scene ROM's read
#: (:data:`crema_hw.gateware.scenerom.READ_LATENCY`; :attr:`SceneLoader.colour_latency`).
COLOUR_READ_LATENCY = 1 + READ_LATENCY


class ColourReadSignature(wiring.Signature):
    """The shader's read of the triangle table (``Out`` is the shader's side).

    Members
    -------
    addr : Out(id_width)
        Triangle id.
    dark : Out(1)
        Read the dark table (the colour in shadow, bits 0-15) instead.
    data : In(32)
        :data:`COLOUR_READ_LATENCY` clocks later: front colour in bits 0-15, back colour
        in bits 16-31.
    """

    def __init__(self, id_width):
        super().__init__({"addr": Out(id_width), "dark": Out(1), "data": In(32)})


class PixelWriteSignature(wiring.Signature):
    """Frame-buffer writes: one RGB565 word per cycle with ``en``.

    Members
    -------
    en : Out(1)
    addr : Out(addr_width)
        Pixel address ``y * width + x``.
    data : Out(16)
    """

    def __init__(self, addr_width):
        self.addr_width = addr_width
        super().__init__({"en": Out(1), "addr": Out(addr_width), "data": Out(PIXEL_BITS)})


class PixelReadSignature(wiring.Signature):
    """A synchronous frame-buffer read (``Out`` is the reader's side).

    Members
    -------
    addr : Out(addr_width)
    data : In(16)
        The word at the address of the previous cycle.
    """

    def __init__(self, addr_width):
        self.addr_width = addr_width
        super().__init__({"addr": Out(addr_width), "data": In(PIXEL_BITS)})
