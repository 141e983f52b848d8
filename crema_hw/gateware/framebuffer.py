"""The frame buffer: one RGB565 word per pixel in block RAM, between two clock domains."""

from amaranth import Module
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In

from .raygen import tag_width
from .records import PIXEL_BITS, PixelReadSignature, PixelWriteSignature

__all__ = ["FrameBuffer"]


class FrameBuffer(wiring.Component):
    """A ``width`` x ``height`` frame of RGB565 words, written by the shader in the ray
    tracer's clock and read by the video path in the pixel clock (true dual port block
    RAM: the two sides never wait for each other).

    Parameters
    ----------
    width, height : int
        Frame size; the address of pixel (x, y) is ``y * width + x``.
    write_domain, read_domain : str
        Clock domains of the two ports.

    Members
    -------
    write : In(PixelWriteSignature)
        A word is written in a cycle with ``write.en``.
    read : In(PixelReadSignature)
        Synchronous read: ``read.data`` is the word at the address of the previous cycle.
    """

    def __init__(self, width, height, *, write_domain="sync", read_domain="pixel"):
        if width < 1 or height < 1:
            raise ValueError(f"frame size must be positive, not {width}x{height}")
        self.width, self.height = width, height
        self.write_domain, self.read_domain = write_domain, read_domain
        aw = tag_width(width * height)
        super().__init__({"write": In(PixelWriteSignature(aw)),
                          "read": In(PixelReadSignature(aw))})

    @property
    def pixels(self):
        return self.width * self.height

    def elaborate(self, platform):
        m = Module()
        m.submodules.mem = mem = Memory(shape=PIXEL_BITS, depth=self.pixels, init=[])
        wp = mem.write_port(domain=self.write_domain)
        rp = mem.read_port(domain=self.read_domain)
        m.d.comb += [wp.addr.eq(self.write.addr), wp.data.eq(self.write.data),
                     wp.en.eq(self.write.en), rp.addr.eq(self.read.addr),
                     self.read.data.eq(rp.data)]
        return m
