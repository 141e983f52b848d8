"""The serial link between a host and the board: scene images and poses over the ULX3S's
FTDI UART (:mod:`crema_hw.gateware.uart`), framed so that a dropped or changed byte costs a
retry, not a wrong picture.

A frame is SLIP-framed (RFC 1055: ``END`` = 0xC0 before and after, ``END`` and ``ESC`` in the
body escaped) around ``kind, seq, payload, crc32`` (the CRC-32 of kind, seq and payload,
little-endian). The host sends one frame and waits for the board's ``ACK`` or ``NAK``
with the same ``seq``; a bad CRC, a frame cut short or a lost reply is a retry after a
timeout. The board stages the image in its flash and keeps the scene it shows until a ``COMMIT`` whose whole image passes
the same check as a ROM at load (magic, version, the design's format tag, the CRC-32 of
every word: :func:`crema_hw.rom.rom_error`); a bad image is refused and the old scene
stays.

Host to board: ``HELLO`` (board answers with its design tag and how many words it takes),
``DATA`` (byte offset u32, then up to :data:`MAX_PAYLOAD` bytes of the image), ``COMMIT``
(words u32), ``POSE`` (eye and light offsets, six int32). Board to host: ``ACK`` (status 0,
and for ``HELLO`` the tag u32 and the words u32), ``NAK`` (a reason code).
"""

import struct
import zlib

from .gateware.flashwriter import PAGE_BYTES, SECTOR_BYTES, erase_twin, program_twin
from .rom import rom_error
from .spec import ROM_OK

__all__ = ["LINK_BAUD", "END", "ESC", "HELLO", "DATA", "COMMIT", "POSE", "ACK", "NAK", "MAX_PAYLOAD", "PAGE", "SECTOR",
           "encode_frame", "FrameDecoder", "LinkBoard", "upload_seconds", "NAK_REASONS"]

END, ESC, ESC_END, ESC_ESC = 0xC0, 0xDB, 0xDC, 0xDD
HELLO, DATA, COMMIT, POSE = 0x01, 0x02, 0x03, 0x04
ACK, NAK = 0x81, 0x82
#: The line's rate (the FTDI's 3 Mbaud: 25 clocks a bit at 75 MHz).
LINK_BAUD = 3_000_000
#: Image bytes a DATA frame carries at most.
MAX_PAYLOAD = 1024
#: The flash's page (a DATA chunk starts on one) and sector (erased by its first chunk).
PAGE, SECTOR = PAGE_BYTES, SECTOR_BYTES
#: NAK reason codes.
NAK_UNKNOWN, NAK_BEYOND, NAK_BAD_IMAGE, NAK_SHORT, NAK_UNALIGNED = 1, 2, 3, 4, 5
NAK_REASONS = {NAK_UNKNOWN: "unknown kind", NAK_BEYOND: "data beyond the design's image",
               NAK_BAD_IMAGE: "bad image", NAK_SHORT: "short frame",
               NAK_UNALIGNED: "data not on a 256-byte page"}


def _crc(body):
    return zlib.crc32(bytes(body)) & 0xFFFFFFFF


def encode_frame(kind, seq, payload=b""):
    """The bytes on the line for one frame."""
    body = bytes([kind, seq & 0xFF]) + bytes(payload)
    body += struct.pack("<I", _crc(body))
    out = bytearray([END])
    for b in body:
        if b == END:
            out += bytes([ESC, ESC_END])
        elif b == ESC:
            out += bytes([ESC, ESC_ESC])
        else:
            out.append(b)
    out.append(END)
    return bytes(out)


class FrameDecoder:
    """Bytes in, whole frames out: ``feed(data)`` returns the ``(kind, seq, payload)`` of
    each frame completed with a good CRC; frames with a bad CRC or escape are counted in
    :attr:`bad` and dropped."""

    def __init__(self):
        self.buf = bytearray()
        self.escaped = False
        self.bad = 0

    def feed(self, data):
        frames = []
        for b in data:
            if b == END:
                if len(self.buf) >= 6:
                    body, crc = bytes(self.buf[:-4]), struct.unpack("<I", self.buf[-4:])[0]
                    if _crc(body) == crc:
                        frames.append((body[0], body[1], body[2:]))
                    else:
                        self.bad += 1
                elif self.buf:
                    self.bad += 1
                self.buf.clear()
                self.escaped = False
            elif self.escaped:
                self.escaped = False
                if b == ESC_END:
                    self.buf.append(END)
                elif b == ESC_ESC:
                    self.buf.append(ESC)
                else:
                    self.bad += 1
                    self.buf.clear()
            elif b == ESC:
                self.escaped = True
            else:
                self.buf.append(b)
        return frames


class LinkBoard:
    """The board's side of the link (twin of :class:`crema_hw.gateware.linkport.LinkPort`):
    a staging area of ``words`` words in flash (erased at the start) for the design of
    format ``tag``; ``receive(data)`` returns the reply bytes. A DATA chunk must start on
    a 256-byte page; one that starts a 4 KiB sector erases it first, and the bytes are
    programmed as flash is (ANDed in). :attr:`scene` is the image shown (replaced only by
    a good ``COMMIT``) and :attr:`pose` the last pose."""

    def __init__(self, tag, words, scene=None):
        self.tag, self.words = tag, words
        self.staging = bytearray(b"\xff" * (4 * words))
        self.scene = scene
        self.pose = (0, 0, 0, 0, 0, 0)
        self.decoder = FrameDecoder()
        self.commits = 0

    def receive(self, data):
        out = b""
        for kind, seq, payload in self.decoder.feed(data):
            out += self._handle(kind, seq, payload)
        return out

    def _handle(self, kind, seq, payload):
        def ack(extra=b""):
            return encode_frame(ACK, seq, bytes([0]) + extra)

        def nak(code):
            return encode_frame(NAK, seq, bytes([code]))
        if kind == HELLO:
            return ack(struct.pack("<II", self.tag, self.words))
        if kind == DATA:
            if len(payload) < 4:
                return nak(NAK_SHORT)
            offset = struct.unpack("<I", payload[:4])[0]
            chunk = payload[4:]
            if offset % PAGE:
                return nak(NAK_UNALIGNED)
            if len(chunk) > MAX_PAYLOAD or offset + len(chunk) > len(self.staging):
                return nak(NAK_BEYOND)
            if chunk:
                if offset % SECTOR == 0:
                    erase_twin(self.staging, offset)
                for p in range(0, len(chunk), PAGE):
                    program_twin(self.staging, offset + p, chunk[p:p + PAGE])
            return ack()
        if kind == COMMIT:
            if len(payload) < 4:
                return nak(NAK_SHORT)
            n = struct.unpack("<I", payload[:4])[0]
            words = list(struct.unpack(f"<{self.words}I", bytes(self.staging)))
            if n != self.words or rom_error(words, self.tag) != ROM_OK:
                return nak(NAK_BAD_IMAGE)
            self.scene = words
            self.commits += 1
            return ack()
        if kind == POSE:
            if len(payload) < 24:
                return nak(NAK_SHORT)
            self.pose = struct.unpack("<6i", payload[:24])
            return ack()
        return nak(NAK_UNKNOWN)


def upload_seconds(words, baud, *, reply_s=0.002, erase_s=0.045, program_s=0.0004,
                   check_s=None):
    """Modeled time to upload an image of ``words`` words: every frame's bytes (escapes
    counted for bytes uniform at random: 2 in 256 of them are doubled) at ten bits a byte,
    a reply's turnaround ``reply_s`` per frame (the FTDI's USB latency; 2 ms assumed, the
    driver's latency timer set to 1 ms), the board's flash writes (a sector erase
    ``erase_s`` per 4 KiB, a page program ``program_s`` per 256 bytes: the W25Q128JV's
    typical figures) and the check pass over the staged image (``check_s``; default 64
    clocks a word at 75 MHz, the flash loader's rate)."""
    nbytes = 4 * words
    frames = -(-nbytes // MAX_PAYLOAD) + 2                    # DATA..., HELLO, COMMIT
    wire = nbytes * (1 + 2 / 256) + frames * (2 + 2 + 4 + 4) + frames * 12  # + the ACKs
    flash = -(-nbytes // SECTOR) * erase_s + -(-nbytes // PAGE) * program_s
    check = 64 * words / 75e6 if check_s is None else check_s
    return wire * 10 / baud + frames * reply_s + flash + check
