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
    """Ray directions ``D(x, y) = (D0 + x*DU + y*DV) >> F`` tile by tile, adders only.

    The pixels come in the streaming engine's order
    (:func:`crema_hw.scene.tiles.tile_pixels`): tiles of ``tile_w x tile_h`` pixels row by
    row, inside a tile its rows top down, each left to right (tiles of one pixel, the
    default, are raster order). Four accumulators walk it: the tile row's start
    ``D0 + ty*tile_h*DV``, the tile's ``+ tx*tile_w*DU``, the line's ``+ yy*DV`` and the
    pixel's ``+ xx*DU`` (the steps of a tile are shifts of DU and DV, tile sides being
    powers of two). The camera (``d0``, ``du``, ``dv``) is an input, so the camera moves
    without re-synthesis. Golden twin: :func:`crema_hw.model.ray_directions` in the order
    of ``tile_pixels``.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    frac_bits : int
        Guard bits ``F`` dropped by the arithmetic shift.
    dir_width : int
        Signed width of ``D`` (the derived ``widths.d``).
    tile_w, tile_h : int
        A tile's pixels across and down (powers of two dividing the image's sides).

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

    def __init__(self, width, height, frac_bits, dir_width, *, tile_w=1, tile_h=1):
        if width < 1 or height < 1:
            raise ValueError(f"image size must be positive, not {width}x{height}")
        for side, n in (("tile_w", tile_w), ("tile_h", tile_h)):
            if n < 1 or n & (n - 1):
                raise ValueError(f"{side} must be a power of two, not {n!r}")
        if width % tile_w or height % tile_h:
            raise ValueError(f"a {width}x{height} image is not a whole number of "
                             f"{tile_w}x{tile_h} tiles")
        self.tile_w, self.tile_h = tile_w, tile_h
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
        tw, th = self.tile_w, self.tile_h
        wa = self.acc_width + (self.width * self.height).bit_length() + 1
        acc = {n: [Signal(signed(wa), name=f"{n}{c}") for c in range(3)]
               for n in ("trow", "tile", "line", "pix")}
        trow, tile, line, pix = (acc[n] for n in ("trow", "tile", "line", "pix"))
        xx = Signal(range(tw))
        yy = Signal(range(th))
        tx = Signal(range(self.width // tw))
        ty = Signal(range(self.height // th))
        cam, rays = self.camera, self.rays
        du_tile = [cam.du[c] << (tw.bit_length() - 1) for c in range(3)]
        dv_tile = [cam.dv[c] << (th.bit_length() - 1) for c in range(3)]
        for c in range(3):
            m.d.comb += rays.payload.d[c].eq(pix[c] >> self.frac_bits)
        m.d.comb += [rays.payload.tag.eq((ty * th + yy) * self.width + tx * tw + xx),
                     rays.valid.eq(self.busy)]

        def start(accs, value):
            return [a[c].eq(value[c]) for a in accs for c in range(3)]
        with m.If(self.start):
            m.d.sync += [self.busy.eq(1), xx.eq(0), yy.eq(0), tx.eq(0), ty.eq(0)]
            m.d.sync += start((trow, tile, line, pix), cam.d0)
        with m.Elif(self.busy & rays.ready):
            with m.If(xx != tw - 1):                      # the next pixel of the line
                m.d.sync += xx.eq(xx + 1)
                m.d.sync += [pix[c].eq(pix[c] + cam.du[c]) for c in range(3)]
            with m.Elif(yy != th - 1):                    # the tile's next line
                nxt = [line[c] + cam.dv[c] for c in range(3)]
                m.d.sync += [xx.eq(0), yy.eq(yy + 1)]
                m.d.sync += start((line, pix), nxt)
            with m.Elif(tx != self.width // tw - 1):      # the next tile of the row
                nxt = [tile[c] + du_tile[c] for c in range(3)]
                m.d.sync += [xx.eq(0), yy.eq(0), tx.eq(tx + 1)]
                m.d.sync += start((tile, line, pix), nxt)
            with m.Else():                                # the next row of tiles
                nxt = [trow[c] + dv_tile[c] for c in range(3)]
                m.d.sync += [xx.eq(0), yy.eq(0), tx.eq(0)]
                m.d.sync += start((trow, tile, line, pix), nxt)
                with m.If(ty == self.height // th - 1):
                    m.d.sync += [self.busy.eq(0), ty.eq(0)]
                with m.Else():
                    m.d.sync += ty.eq(ty + 1)
        return m
