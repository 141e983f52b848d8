"""The board's end of the serial link's framing (twin: :class:`crema_hw.link.FrameDecoder`):
SLIP-framed bytes in, each frame's body bytes out as they arrive, and at the frame's end
whether its CRC-32 holds."""

from amaranth import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from ..link import END, ESC, ESC_END, ESC_ESC

__all__ = ["SLIPDecoder", "crc32_byte", "crc32_byte_logic", "CRC32_BYTE_RESIDUE"]

#: The CRC-32 register (reflected, from all ones, no final XOR) after a body followed by
#: its own CRC-32, little-endian: the same for every body.
CRC32_BYTE_RESIDUE = 0xDEBB20E3


def crc32_byte(crc, byte):
    """Twin of one step of the decoder's CRC register: ``byte`` into ``crc`` (LSB first,
    polynomial 0xEDB88320)."""
    crc ^= byte
    for _ in range(8):
        crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


def crc32_byte_logic(m, value, byte, *, in_name="crc_in", step_name="crc_step"):
    """``byte`` into the CRC-32 register ``value`` as logic (twin: :func:`crc32_byte`):
    eight XOR-shift steps unrolled, a signal a step (``in_name``, then ``step_name`` and
    the step's number) so that the tree stays linear; returns the next register."""
    c = Signal(32, name=in_name)
    m.d.comb += c.eq(value ^ byte)
    for i in range(8):
        n = Signal(32, name=f"{step_name}{i}")
        m.d.comb += n.eq((c >> 1) ^ (c[0].replicate(32) & 0xEDB88320))
        c = n
    return c


class SLIPDecoder(wiring.Component):
    """Un-escapes SLIP frames (RFC 1055) one byte a clock and checks their CRC-32.

    Members
    -------
    byte : In(8), byte_valid : In(1)
        The line's bytes (from :class:`~crema_hw.gateware.uart.UARTReceiver`).
    data : Out(8), valid : Out(1), index : Out(range(max_index + 1))
        Each body byte as it arrives, and its place in the body (saturating at
        ``max_index``): kind 0, sequence 1, payload from 2; the CRC's four bytes too.
    end : Out(1), good : Out(1)
        One clock after a frame's closing ``END``; ``good`` when its CRC-32 holds and it
        has at least a kind, a sequence and a CRC. A bad escape spoils the frame.
    """

    def __init__(self, *, max_index=2047):
        if not (isinstance(max_index, int) and max_index >= 6):
            raise ValueError(f"max_index must be 6 or more, not {max_index!r}")
        self.max_index = max_index
        super().__init__({"byte": In(8), "byte_valid": In(1), "data": Out(8), "valid": Out(1),
                          "index": Out(range(max_index + 1)), "end": Out(1), "good": Out(1)})

    def elaborate(self, platform):
        m = Module()
        crc = Signal(32, init=0xFFFFFFFF)
        count = Signal(range(self.max_index + 1))
        escaped = Signal()
        spoilt = Signal()

        m.d.sync += [self.valid.eq(0), self.end.eq(0)]
        with m.If(self.byte_valid):
            b = self.byte
            out = Signal(8)
            take = Signal()
            with m.If(b == END):
                with m.If(count != 0):
                    m.d.sync += [self.end.eq(1),
                                 self.good.eq(~spoilt & ~escaped & (count >= 6)
                                              & (crc == CRC32_BYTE_RESIDUE))]
                m.d.sync += [count.eq(0), crc.eq(0xFFFFFFFF), escaped.eq(0), spoilt.eq(0)]
            with m.Elif(escaped):
                m.d.sync += escaped.eq(0)
                with m.If(b == ESC_END):
                    m.d.comb += [out.eq(END), take.eq(1)]
                with m.Elif(b == ESC_ESC):
                    m.d.comb += [out.eq(ESC), take.eq(1)]
                with m.Else():
                    m.d.sync += spoilt.eq(1)
            with m.Elif(b == ESC):
                m.d.sync += escaped.eq(1)
            with m.Else():
                m.d.comb += [out.eq(b), take.eq(1)]
            with m.If(take):
                m.d.sync += [self.data.eq(out), self.valid.eq(1), self.index.eq(count),
                             crc.eq(crc32_byte_logic(m, crc, out))]
                with m.If(count != self.max_index):
                    m.d.sync += count.eq(count + 1)
        return m
