"""The camera: a ray generator with adders only."""

from amaranth import Module, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .records import CameraSignature, CAMERA_WIDTH, ray_stream

__all__ = ["RayGenerator", "tag_width"]


def tag_width(pixels):
    """Bits of a pixel address ``0 .. pixels - 1`` (the ray tag)."""
    return max(1, (pixels - 1).bit_length())


class RayGenerator(wiring.Component):
    """Ray directions ``D(x, y) = (D0 + x*DU + y*DV) >> F`` in raster order, adders only.

    Two accumulators walk the image: the row start ``D0 + y*DV`` and the pixel
    ``row + x*DU``. The camera (``d0``, ``du``, ``dv``) is an input, so the camera moves
    without re-synthesis. Golden twin: :func:`crema_hw.model.ray_directions`.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    frac_bits : int
        Guard bits ``F`` dropped by the arithmetic shift.
    dir_width : int
        Signed width of ``D`` (the derived ``widths.d``).

    Members
    -------
    start : In(1)
        Begin a frame at pixel (0, 0).
    camera : In(CameraSignature)
        D0, DU, DV (signed 32-bit components, the ROM's camera words).
    rays : Out(ray_stream(dir_width, tag_width(width * height)))
        The ray ``d`` of each pixel with its address ``tag = y * width + x``; a ray is
        taken when ``valid & ready``.
    busy : Out(1)
        A frame is in progress.
    """

    def __init__(self, width, height, frac_bits, dir_width):
        if width < 1 or height < 1:
            raise ValueError(f"image size must be positive, not {width}x{height}")
        if not 0 <= frac_bits < CAMERA_WIDTH:
            raise ValueError(f"frac_bits must be in 0..{CAMERA_WIDTH - 1}")
        self.width, self.height = width, height
        self.frac_bits, self.dir_width, self.acc_width = frac_bits, dir_width, CAMERA_WIDTH
        super().__init__({
            "start": In(1), "camera": In(CameraSignature()),
            "rays": Out(ray_stream(dir_width, tag_width(width * height))), "busy": Out(1),
        })

    @property
    def pixels(self):
        return self.width * self.height

    def elaborate(self, platform):
        m = Module()
        wa = self.acc_width + (self.width * self.height).bit_length() + 1
        row = [Signal(signed(wa), name=f"row{c}") for c in range(3)]
        pix = [Signal(signed(wa), name=f"pix{c}") for c in range(3)]
        x = Signal(range(self.width))
        y = Signal(range(self.height))
        cam, rays = self.camera, self.rays
        for c in range(3):
            m.d.comb += rays.payload.d[c].eq(pix[c] >> self.frac_bits)
        m.d.comb += [rays.payload.tag.eq(y * self.width + x), rays.valid.eq(self.busy)]
        with m.If(self.start):
            m.d.sync += [self.busy.eq(1), x.eq(0), y.eq(0)]
            m.d.sync += [row[c].eq(cam.d0[c]) for c in range(3)]
            m.d.sync += [pix[c].eq(cam.d0[c]) for c in range(3)]
        with m.Elif(self.busy & rays.ready):
            with m.If(x == self.width - 1):
                m.d.sync += x.eq(0)
                m.d.sync += [row[c].eq(row[c] + cam.dv[c]) for c in range(3)]
                m.d.sync += [pix[c].eq(row[c] + cam.dv[c]) for c in range(3)]
                with m.If(y == self.height - 1):
                    m.d.sync += [self.busy.eq(0), y.eq(0)]
                with m.Else():
                    m.d.sync += y.eq(y + 1)
            with m.Else():
                m.d.sync += x.eq(x + 1)
                m.d.sync += [pix[c].eq(pix[c] + cam.du[c]) for c in range(3)]
        return m
