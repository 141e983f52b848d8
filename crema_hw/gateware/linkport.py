"""The board's end of the serial link (twin: :class:`crema_hw.link.LinkBoard`): frames from
the FTDI UART, an uploaded scene image staged in the SPI flash, checked by the flash
loader before it replaces the scene shown, poses for the camera, and a reply to every
good frame."""

from amaranth import C, Cat, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..link import (ACK, COMMIT, DATA, END, ESC, ESC_END, ESC_ESC, HELLO, MAX_PAYLOAD, NAK,
                    NAK_BAD_IMAGE, NAK_BEYOND, NAK_SHORT, NAK_UNALIGNED, NAK_UNKNOWN, POSE)
from .flashloader import FlashPinsSignature
from .flashwriter import PAGE_BYTES, SECTOR_BYTES, SPIFlashWriter
from .records import vec3
from .slip import SLIPDecoder, crc32_byte_logic
from .uart import UARTReceiver, UARTTransmitter

__all__ = ["LinkPort", "FLASH_STAGING_OFFSET"]

#: Byte address of the staging area of uploaded images in the configuration flash: 4 MiB,
#: past the boot scene's 2 MiB (``flashloader.FLASH_SCENE_OFFSET``) and every image that
#: fits the LFE5U-85F's block RAM (under 1 MiB).
FLASH_STAGING_OFFSET = 0x400000

#: Body bytes of the longest frame the board takes: kind, sequence, offset, payload, CRC.
MAX_BODY = 2 + 4 + MAX_PAYLOAD + 4


class LinkPort(wiring.Component):
    """Takes the host's frames (:mod:`crema_hw.link`) and answers each good one.

    - ``HELLO``: ``ACK`` with the design's format tag and image words.
    - ``DATA``: its bytes programmed into the staging area of the flash at
      :data:`FLASH_STAGING_OFFSET` plus its offset (on a page, 256 bytes; a chunk that
      starts a 4 KiB sector erases the sector first), then ``ACK``.
    - ``COMMIT``: the flash loader checks the staged image as it checks a boot image
      (``check``); a good one is ``ACK``-ed and waits (``replace``) until the ray tracer
      takes it at the end of a frame; a bad one is ``NAK``-ed and the scene shown stays.
    - ``POSE``: the eye and light offsets, held (``pose_valid``) until the ray tracer
      takes them at the end of a frame, then ``ACK``.

    A frame is taken only while the port is idle, and wholly (a frame that began during
    a write is dropped): the host's retry after its timeout finds the port idle. No
    write starts while the flash loader reads (``flash_free`` low) or a checked image
    waits to be loaded.

    Parameters
    ----------
    tag, words : int
        The design's format tag and image words (``HELLO``'s answer, ``COMMIT``'s check).
    divisor : int
        Clocks a bit on the line (:func:`~crema_hw.gateware.uart.divisor_for`).
    half_period : int
        The flash clock's half, in clocks (the loader's).
    coord_width : int
        Width of the pose's offsets (as the ray tracer's).

    Members
    -------
    rx : In(1), tx : Out(1)
        The UART's lines (idle high).
    flash : Out(FlashPinsSignature)
        The writer's side of the flash pins (``cs`` high while it writes).
    flash_free : In(1)
        The flash loader is not reading.
    check : Out(1), checked : In(1), check_good : In(1)
        The staged image is to be checked (held until ``checked`` pulses with the
        verdict).
    replace : Out(1), replaced : In(1)
        A checked image waits; ``replaced`` pulses as the ray tracer starts loading it.
    pose_valid : Out(1), pose_taken : In(1), eye, light : Out(vec3(signed(32)))
        A pose waits (grid units from the scene's own), until ``pose_taken``.
    commits : Out(8)
        Images accepted so far.
    """

    def __init__(self, tag, words, *, divisor, half_period, coord_width,
                 staging=FLASH_STAGING_OFFSET):
        if not 0 <= tag < 1 << 32:
            raise ValueError(f"the format tag must be a 32-bit word, not {tag!r}")
        if words < 1 or staging % SECTOR_BYTES or staging + 4 * words > 1 << 24:
            raise ValueError(f"an image of {words} words at {staging:#x} does not fit the "
                             f"flash (the staging area must start on a 4 KiB sector)")
        self.tag, self.words, self.staging = tag, words, staging
        self.receiver = UARTReceiver(divisor)
        self.transmitter = UARTTransmitter(divisor)
        self.writer = SPIFlashWriter(half_period=half_period)
        self.decoder = SLIPDecoder(max_index=MAX_BODY)
        super().__init__({
            "rx": In(1, init=1), "tx": Out(1, init=1), "flash": Out(FlashPinsSignature()),
            "flash_free": In(1), "check": Out(1), "checked": In(1), "check_good": In(1),
            "replace": Out(1), "replaced": In(1), "pose_valid": Out(1), "pose_taken": In(1),
            "eye": Out(vec3(signed(32))), "light": Out(vec3(signed(32))),
            "commits": Out(8)})

    @property
    def image_bytes(self):
        return 4 * self.words

    def elaborate(self, platform):
        m = Module()
        m.submodules.receiver = urx = self.receiver
        m.submodules.transmitter = utx = self.transmitter
        m.submodules.writer = wr = self.writer
        m.submodules.decoder = dec = self.decoder
        m.d.comb += [urx.rx.eq(self.rx), self.tx.eq(utx.tx),
                     dec.byte.eq(urx.data), dec.byte_valid.eq(urx.valid),
                     self.flash.cs.eq(wr.cs), self.flash.sck.eq(wr.sck),
                     self.flash.copi.eq(wr.copi), wr.cipo.eq(self.flash.cipo)]

        # ------------------------------------------------ a frame's body as it arrives
        m.submodules.body = body = Memory(shape=8, depth=MAX_BODY, init=[])
        bw = body.write_port()
        idle = Signal()
        clean = Signal()                       # every byte of this frame came while idle
        kind, seq = Signal(8), Signal(8)
        field = Signal(32)                     # payload bytes 0-3: offset or words
        pose = Signal(192)                     # payload bytes 0-23: the pose
        length = Signal(range(MAX_BODY + 1))   # body bytes, the CRC's four included
        with m.If(dec.valid):
            i = dec.index
            m.d.sync += length.eq(i + 1)
            with m.If(i == 0):
                m.d.sync += [kind.eq(dec.data), clean.eq(idle)]
            with m.Elif(~idle):
                m.d.sync += clean.eq(0)
            with m.If(i == 1):
                m.d.sync += seq.eq(dec.data)
            with m.If((i >= 2) & (i < 6)):
                m.d.sync += field.eq(Cat(field[8:], dec.data))
            with m.If((i >= 2) & (i < 26)):
                m.d.sync += pose.eq(Cat(pose[8:], dec.data))
            m.d.comb += [bw.en.eq(idle & (i < MAX_BODY)), bw.addr.eq(i), bw.data.eq(dec.data)]
        payload = Signal(range(MAX_BODY + 1))
        m.d.comb += payload.eq(length - 6)

        # ------------------------------------------------ the reply: kind, seq, 9 bytes
        r_kind, r_seq, r_code = Signal(8), Signal(8), Signal(8)
        r_long = Signal()                      # HELLO's: the tag and the words too
        send = Signal()
        sending = Signal()
        self._transmit(m, utx, r_seq, r_kind, r_code, r_long, send, sending)

        # the sequence number of the frame being acted on (``seq`` follows every frame
        # that comes, even one dropped while a write runs)
        taken_seq = Signal(8)

        def reply(kind_, code, long=False, now=False):
            m.d.sync += [r_kind.eq(kind_), r_seq.eq(seq if now else taken_seq),
                         r_code.eq(code), r_long.eq(long)]
            m.d.comb += send.eq(1)

        # ------------------------------------------------ writes: sectors and pages
        br = body.read_port()
        offset = Signal(32)                    # the DATA frame's, held while it is written
        held = Signal(192)                     # the pose waiting
        page = Signal(range(MAX_PAYLOAD // PAGE_BYTES + 1))
        chunk = Signal(range(MAX_PAYLOAD + 1))
        pages = Signal(range(MAX_PAYLOAD // PAGE_BYTES + 1))
        m.d.comb += [br.addr.eq(6 + (page << 8) + wr.index), wr.data.eq(br.data),
                     wr.address.eq(self.staging + offset + (page << 8)),
                     wr.length.eq(Mux(chunk - (page << 8) >= PAGE_BYTES, PAGE_BYTES,
                                      chunk - (page << 8)))]
        for c in range(3):
            m.d.comb += [self.eye[c].eq(held.word_select(c, 32)),
                         self.light[c].eq(held.word_select(3 + c, 32))]
        with m.If(self.pose_taken):
            m.d.sync += self.pose_valid.eq(0)
        with m.If(self.replaced):
            m.d.sync += self.replace.eq(0)

        with m.FSM(name="link"):
            with m.State("IDLE"):
                # (a waiting pose does not stop frames: a newer one replaces it)
                m.d.comb += idle.eq(~sending & ~self.replace)
                with m.If(dec.end & dec.good & clean & idle):
                    m.d.sync += taken_seq.eq(seq)
                    with m.Switch(kind):
                        with m.Case(HELLO):
                            reply(ACK, 0, long=True, now=True)
                        with m.Case(DATA):
                            with m.If(length < 10):
                                reply(NAK, NAK_SHORT, now=True)
                            with m.Elif(field[:8] != 0):
                                reply(NAK, NAK_UNALIGNED, now=True)
                            with m.Elif((payload - 4 > MAX_PAYLOAD) | (
                                    field + payload - 4 > self.image_bytes)):
                                reply(NAK, NAK_BEYOND, now=True)
                            with m.Elif(length == 10):
                                reply(ACK, 0, now=True)
                            with m.Else():
                                m.d.sync += [chunk.eq(payload - 4), page.eq(0), offset.eq(field),
                                             pages.eq((payload - 4 + PAGE_BYTES - 1) >> 8)]
                                m.next = "WAIT_FLASH"
                        with m.Case(COMMIT):
                            with m.If(length < 10):
                                reply(NAK, NAK_SHORT, now=True)
                            with m.Elif(field != self.words):
                                reply(NAK, NAK_BAD_IMAGE, now=True)
                            with m.Else():
                                m.next = "CHECK"
                        with m.Case(POSE):
                            with m.If(length < 30):
                                reply(NAK, NAK_SHORT, now=True)
                            with m.Else():
                                m.d.sync += [self.pose_valid.eq(1), held.eq(pose)]
                                reply(ACK, 0, now=True)
                        with m.Default():
                            reply(NAK, NAK_UNKNOWN, now=True)
            with m.State("WAIT_FLASH"):
                with m.If(self.flash_free & ~wr.busy):
                    m.d.comb += wr.start.eq(1)
                    with m.If(offset[:12] == 0):       # a sector's first chunk: erase it
                        m.next = "ERASE"
                    with m.Else():
                        m.d.comb += wr.program.eq(1)
                        m.next = "PROGRAM"
            with m.State("ERASE"):
                with m.If(wr.done):
                    m.d.comb += [wr.start.eq(1), wr.program.eq(1)]
                    m.next = "PROGRAM"
            with m.State("PROGRAM"):
                with m.If(wr.done):
                    with m.If(page + 1 == pages):
                        reply(ACK, 0)
                        m.next = "IDLE"
                    with m.Else():
                        m.d.sync += page.eq(page + 1)
                        m.next = "NEXT_PAGE"
            with m.State("NEXT_PAGE"):
                m.d.comb += [wr.start.eq(1), wr.program.eq(1)]
                m.next = "PROGRAM"
            with m.State("CHECK"):
                m.d.comb += self.check.eq(1)
                with m.If(self.checked):
                    with m.If(self.check_good):
                        m.d.sync += [self.replace.eq(1), self.commits.eq(self.commits + 1)]
                        reply(ACK, 0)
                    with m.Else():
                        reply(NAK, NAK_BAD_IMAGE)
                    m.next = "IDLE"
        return m

    def _transmit(self, m, utx, seq, r_kind, r_code, r_long, send, sending):
        """The reply's frame onto the UART: ``END``, the body (kind, seq, the code, for a
        long reply the tag and the words) and its CRC-32, escaped, ``END``."""
        extra = Cat(C(self.tag, 32), C(self.words, 32))
        n_body = Mux(r_long, 11, 3)
        at = Signal(range(16))                  # body byte (then CRC byte) being sent
        crc = Signal(32, init=0xFFFFFFFF)
        escape = Signal()                       # the escaped byte's second half is due
        body_byte = Signal(8)
        with m.Switch(at):
            with m.Case(0):
                m.d.comb += body_byte.eq(r_kind)
            with m.Case(1):
                m.d.comb += body_byte.eq(seq)
            with m.Case(2):
                m.d.comb += body_byte.eq(r_code)
            for k in range(8):
                with m.Case(3 + k):
                    m.d.comb += body_byte.eq(extra.word_select(k, 8))
        crc_out = ~crc
        byte = Signal(8)
        m.d.comb += byte.eq(Mux(at < n_body, body_byte,
                                crc_out.word_select((at - n_body)[:2], 8)))
        special = (byte == END) | (byte == ESC)
        m.d.comb += utx.valid.eq(0)
        with m.FSM(name="reply"):
            with m.State("IDLE"):
                with m.If(send):
                    m.d.sync += [sending.eq(1), at.eq(0), crc.eq(0xFFFFFFFF), escape.eq(0)]
                    m.next = "OPEN"
            with m.State("OPEN"):
                m.d.comb += [utx.data.eq(END), utx.valid.eq(1)]
                with m.If(utx.ready):
                    m.next = "BODY"
            with m.State("BODY"):
                m.d.comb += utx.valid.eq(1)
                with m.If(escape):
                    m.d.comb += utx.data.eq(Mux(byte == END, ESC_END, ESC_ESC))
                with m.Elif(special):
                    m.d.comb += utx.data.eq(ESC)
                with m.Else():
                    m.d.comb += utx.data.eq(byte)
                with m.If(utx.ready):
                    with m.If(special & ~escape):
                        m.d.sync += escape.eq(1)
                    with m.Else():
                        m.d.sync += [escape.eq(0), at.eq(at + 1)]
                        with m.If(at < n_body):
                            m.d.sync += crc.eq(crc32_byte_logic(
                                m, crc, byte, in_name="reply_crc_in", step_name="reply_crc_"))
                        with m.If(at == n_body + 3):
                            m.next = "CLOSE"
            with m.State("CLOSE"):
                m.d.comb += [utx.data.eq(END), utx.valid.eq(1)]
                with m.If(utx.ready):
                    m.d.sync += sending.eq(0)
                    m.next = "IDLE"
