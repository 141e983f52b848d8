"""Send a scene (or a pose) to a running board over its USB serial port.

``python -m crema_hw.upload SCENE --bit BUILD/top.bit --port /dev/ttyUSB0`` makes the
scene's image for the design the board runs (the build's ``top.design.json`` beside its
bitstream, as ``tools.rom --swap`` does), and sends it over the link of
:mod:`crema_hw.link`: every frame acknowledged, retried on a bad or lost reply; the board
(:class:`crema_hw.gateware.linkport.LinkPort`, in every design built with ``--scene-in
flash``) stages it in its flash and checks the whole image before it replaces the scene
it shows. ``--pose EX EY EZ [LX LY LZ]`` moves the eye (and the light) instead, in grid
units from the scene's own.
"""

import argparse
import os
import struct
import time

from .errors import CremaError, progress, run_cli
from .link import (ACK, COMMIT, DATA, HELLO, LINK_BAUD, MAX_PAYLOAD, NAK, NAK_REASONS, POSE,
                   SECTOR, FrameDecoder, encode_frame)
from .rom import header_field
from .sidecar import read_sidecars
from .swap import fit_scene

__all__ = ["SerialLink", "open_port", "upload_image", "send_pose", "main"]

#: Baud rate of the FTDI's UART the gateware runs.
DEFAULT_BAUD = LINK_BAUD
#: Seconds a sector erase may take on the ULX3S's flash parts (W25Q128JV: 400 ms at most,
#: 45 typical), added to the wait for a chunk that starts a sector.
ERASE_S = 0.4


def open_port(path, baud):
    """A raw file descriptor on serial port ``path`` at ``baud`` (POSIX termios)."""
    import termios
    import tty
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise CremaError(f"--port {path}: cannot be opened ({exc.strerror})") from None
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise CremaError(f"--baud {baud}: this system's serial driver has no such rate")
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error as exc:
        os.close(fd)
        raise CremaError(f"--port {path}: not a serial port ({exc})") from None
    return fd


class SerialLink:
    """Stop-and-wait frames over file descriptor ``fd``: :meth:`request` sends a frame and
    returns the reply's payload, retrying up to ``retries`` times after ``timeout``
    seconds without a good reply."""

    def __init__(self, fd, *, timeout=0.25, retries=8):
        if timeout <= 0:
            raise CremaError(f"--timeout must be positive, not {timeout:g}")
        self.fd, self.timeout, self.retries = fd, timeout, retries
        self.decoder = FrameDecoder()
        self.seq = 0
        self.resent = 0

    def _read_reply(self, seq, deadline):
        import select
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.fd], [], [], left)
            if not ready:
                return None
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                continue
            for kind, rseq, payload in self.decoder.feed(data):
                if rseq == seq and kind in (ACK, NAK):
                    return kind, payload

    def request(self, kind, payload=b"", *, timeout=None):
        """``timeout``: this frame's wait for its reply (default the link's)."""
        timeout = self.timeout if timeout is None else timeout
        self.seq = (self.seq + 1) & 0xFF
        frame = encode_frame(kind, self.seq, payload)
        for attempt in range(self.retries + 1):
            if attempt:
                self.resent += 1
            view = memoryview(frame)
            while view:
                try:
                    n = os.write(self.fd, view)
                    view = view[n:]
                except BlockingIOError:
                    time.sleep(0.0005)
            reply = self._read_reply(self.seq, time.monotonic() + timeout)
            if reply is None:
                continue
            rkind, rpayload = reply
            if rkind == NAK:
                reason = NAK_REASONS.get(rpayload[0] if rpayload else 0, "unknown")
                if reason == "short frame":
                    continue
                raise CremaError(f"the board refused the upload: {reason}")
            return rpayload
        raise CremaError(f"no reply from the board after {self.retries + 1} tries "
                         f"(is it running a build with the serial link, at this baud?)")


def upload_image(link, words, tag, *, show=progress):
    """HELLO (the board's design must be ``tag`` with room for ``words`` words), the image
    in DATA frames, then COMMIT; returns the seconds it took."""
    t0 = time.monotonic()
    reply = link.request(HELLO)
    if len(reply) < 9:
        raise CremaError("the board's reply to HELLO is short")
    btag, bwords = struct.unpack("<II", reply[1:9])
    if btag != tag:
        raise CremaError(f"the board runs another design (format tag {btag:#010x}, the "
                         f"image is for {tag:#010x}): upload with that build's --bit")
    if bwords != len(words):
        raise CremaError(f"the board takes {bwords} words, the image has {len(words)}")
    data = struct.pack(f"<{len(words)}I", *words)
    for off in range(0, len(data), MAX_PAYLOAD):
        # a chunk that starts a flash sector waits for its erase too
        wait = link.timeout + (ERASE_S if off % SECTOR == 0 else 0)
        link.request(DATA, struct.pack("<I", off) + data[off:off + MAX_PAYLOAD], timeout=wait)
        if show and (off // MAX_PAYLOAD) % 32 == 31:
            show(f"[upload] {off + MAX_PAYLOAD:,} of {len(data):,} bytes")
    link.request(COMMIT, struct.pack("<I", len(words)))
    return time.monotonic() - t0


def send_pose(link, eye, light=(0, 0, 0)):
    link.request(POSE, struct.pack("<6i", *eye, *light))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m crema_hw.upload",
                                description="Send a scene or a pose to a running board "
                                            "over its serial port.")
    p.add_argument("scene", nargs="?", help="scene TOML or mesh file to show")
    p.add_argument("--bit", help="the bitstream the board runs (its top.design.json "
                                 "beside it says what the design takes)")
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD,
                   help=f"baud rate (default {DEFAULT_BAUD}, the gateware's)")
    p.add_argument("--pose", type=int, nargs="+", metavar="N",
                   help="eye offset EX EY EZ, then optionally the light's LX LY LZ, in grid "
                        "units, instead of a scene")
    p.add_argument("--retries", type=int, default=8, help="tries after a lost reply (8)")
    p.add_argument("--timeout", type=float, default=0.25,
                   help="seconds to wait for a reply before a retry (0.25; a chunk that "
                        f"starts a flash sector waits {ERASE_S:g} s more for its erase)")
    args = p.parse_args(argv)
    if args.retries < 0:
        raise CremaError(f"--retries must be 0 or more, not {args.retries}")
    if args.timeout <= 0:
        raise CremaError(f"--timeout must be positive, not {args.timeout:g}")
    if args.pose is not None:
        if args.scene is not None:
            raise CremaError("give a SCENE or --pose, not both")
        if len(args.pose) not in (3, 6):
            raise CremaError(f"--pose takes 3 or 6 numbers, not {len(args.pose)}")
        link = SerialLink(open_port(args.port, args.baud), retries=args.retries,
                          timeout=args.timeout)
        send_pose(link, args.pose[:3], args.pose[3:] or (0, 0, 0))
        print(f"pose sent ({link.resent} frames resent)")
        return 0
    if args.scene is None or args.bit is None:
        raise CremaError("an upload needs a SCENE and the --bit the board runs")
    if not os.path.exists(args.bit):
        raise CremaError(f"--bit {args.bit}: not found")
    built, _ = read_sidecars(args.bit)
    if built.scene_in != "flash":
        raise CremaError(f"--bit {args.bit}: that build keeps its scene in block RAM and has "
                         f"no serial link; uploads need a build with --scene-in flash (or "
                         f"swap the scene in: python -m tools.rom --swap)")
    words, design = fit_scene(built, args.scene)
    tag = header_field(words, "format_tag")
    link = SerialLink(open_port(args.port, args.baud), retries=args.retries,
                      timeout=args.timeout)
    seconds = upload_image(link, words, tag)
    print(f"{design.qscene.summary()}")
    print(f"uploaded {len(words):,} words in {seconds:.2f} s ({link.resent} frames resent)")
    return 0


if __name__ == "__main__":
    run_cli(main)
