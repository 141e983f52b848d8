"""The serial link (crema_hw.link) and the upload tool (crema_hw.upload): frames round
trip, damaged frames are dropped, and the tool uploads a scene through a pseudo-terminal
to the board's twin while the line drops and flips bytes; a bad image leaves the old scene."""

import os
import pty
import random
import subprocess
import sys
import threading

import pytest
from hypothesis import given, settings, strategies as st

from crema_hw.design import design_for_scene
from crema_hw.link import (ACK, DATA, END, ESC, FrameDecoder, LinkBoard, encode_frame,
                           upload_seconds)
from crema_hw.scene import load_scene
from crema_hw.sidecar import BuiltDesign, write_sidecars
from conftest import TORUS


@settings(max_examples=50, deadline=None)
@given(kind=st.integers(0, 255), seq=st.integers(0, 255), payload=st.binary(max_size=300))
def test_frames_round_trip_and_any_changed_byte_is_caught(kind, seq, payload):
    frame = encode_frame(kind, seq, payload)
    assert frame[0] == END and frame[-1] == END and END not in frame[1:-1]
    d = FrameDecoder()
    assert d.feed(frame) == [(kind, seq, payload)]
    bad = bytearray(frame)
    i = random.Random(len(payload)).randrange(1, len(bad) - 1)
    bad[i] ^= 0x01 if bad[i] not in (ESC, END ^ 1) else 0x02
    d2 = FrameDecoder()
    got = d2.feed(bytes(bad))
    assert got != [(kind, seq, payload)] and (got == [] or d2.bad == 0)


def test_a_frame_split_anywhere_and_glued_to_noise_decodes():
    d = FrameDecoder()
    frames = encode_frame(DATA, 7, bytes([END, ESC, 1, 2, 3])) + encode_frame(ACK, 8)
    out = []
    for b in b"\x11\x22" + frames:
        out += d.feed(bytes([b]))
    assert out == [(DATA, 7, bytes([END, ESC, 1, 2, 3])), (ACK, 8, b"")]
    assert d.bad == 1                     # the noise before the first END


class LossyBoard(threading.Thread):
    """The board's twin on the far end of a pseudo-terminal, its line dropping and
    flipping bytes in both directions with probability ``loss``."""

    def __init__(self, fd, board, loss, seed=0):
        super().__init__(daemon=True)
        self.fd, self.board, self.loss = fd, board, loss
        self.rng = random.Random(seed)
        self.stop = False

    def _damage(self, data):
        out = bytearray()
        for b in data:
            r = self.rng.random()
            if r < self.loss / 2:
                continue                              # dropped
            out.append(b ^ 0x10 if r < self.loss else b)   # flipped
        return bytes(out)

    def run(self):
        import select
        while not self.stop:
            ready, _, _ = select.select([self.fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self.fd, 4096)
            except OSError:
                return
            reply = self.board.receive(self._damage(data))
            if reply:
                os.write(self.fd, self._damage(reply))


def built_torus(tmp_path):
    d = design_for_scene(load_scene(TORUS, width=16, height=8), scene_in="flash")
    bit = tmp_path / "top.bit"
    bit.write_bytes(b"")
    write_sidecars(str(bit), BuiltDesign.from_design(d), d.words)
    return d, bit


@pytest.mark.parametrize("loss", [0.0, 0.002])
def test_upload_through_a_pseudo_terminal_to_the_board_twin(tmp_path, loss):
    """The tool as a user runs it, on a pseudo-terminal: the board ends up showing
    exactly the image tools.rom would swap in, whatever the line drops or flips."""
    from crema_hw.swap import fit_scene
    d, bit = built_torus(tmp_path)
    master, slave = pty.openpty()
    board = LinkBoard(d.tag, len(d.words), scene=list(d.words))
    thread = LossyBoard(master, board, loss, seed=3)
    thread.start()
    try:
        r = subprocess.run([sys.executable, "-m", "crema_hw.upload", TORUS, "--bit", str(bit),
                            "--port", os.ttyname(slave), "--retries", "30"],
                           capture_output=True, text=True, timeout=120)
    finally:
        thread.stop = True
        thread.join()
    assert r.returncode == 0, r.stderr
    want, _ = fit_scene(BuiltDesign.from_design(d), TORUS)
    assert board.scene == want and board.commits == 1
    assert "uploaded" in r.stdout and "frames resent" in r.stdout


def test_a_bad_image_is_refused_and_the_old_scene_stays(tmp_path):
    from crema_hw.upload import SerialLink, upload_image
    from crema_hw.errors import CremaError
    d, _ = built_torus(tmp_path)
    old = list(d.words)
    board = LinkBoard(d.tag, len(d.words), scene=old)
    master, slave = pty.openpty()
    thread = LossyBoard(master, board, 0.0)
    thread.start()
    try:
        from crema_hw.upload import open_port
        link = SerialLink(open_port(os.ttyname(slave), 3_000_000), timeout=0.2, retries=2)
        bad = list(d.words)
        bad[40] ^= 1                              # one bit: the CRC no longer holds
        with pytest.raises(CremaError, match="refused the upload: bad image"):
            upload_image(link, bad, d.tag, show=None)
        other = list(d.words)
        with pytest.raises(CremaError, match="another design"):
            upload_image(link, other, d.tag ^ 1, show=None)
    finally:
        thread.stop = True
        thread.join()
    assert board.scene == old and board.commits == 0


def test_upload_time_modeled_for_1000_and_4000_triangles(tmp_path):
    """The modeled upload at 3 Mbaud of the images of closed meshes of 1,000 and 4,000
    triangles (their streaming designs' ROM words), replies 2 ms each, the flash's
    erases and programs at their typical times: under a second for 1,000 triangles, the
    4,000 about four times as long (the erases dominate)."""
    from crema_hw.meshes import bumpy_sphere
    times = {}
    for n in (1000, 4000):
        p = tmp_path / f"b{n}.obj"
        bumpy_sphere(seed=0, bumpiness=0.2, triangles=n).export(p)
        d = design_for_scene(load_scene(str(p)), engine="stream")
        times[n] = upload_seconds(len(d.words), 3_000_000)
    assert 0.3 < times[1000] < 1.0 and 1.5 < times[4000] < 3.5
    assert times[4000] > 3 * times[1000]


def test_upload_cli_errors_are_one_line(tmp_path):
    d = design_for_scene(load_scene(TORUS, width=16, height=8))
    rom_bit = tmp_path / "rom.bit"
    rom_bit.write_bytes(b"")
    write_sidecars(str(rom_bit), BuiltDesign.from_design(d), d.words)
    for args, msg in ((["--port", "/nonexistent/tty", "--pose", "1", "2", "3"], "cannot be opened"),
                      (["--port", "/dev/null", "--pose", "1", "2"], "3 or 6 numbers"),
                      (["--port", "/dev/null", TORUS], "needs a SCENE and the --bit"),
                      (["--port", "/dev/null", TORUS, "--bit", str(tmp_path / "no.bit")], "not found"),
                      (["--port", "/dev/null", TORUS, "--bit", str(rom_bit)], "block RAM"),
                      (["--port", "/dev/null", "--pose", "1", "2", "3", "--timeout", "0"],
                       "--timeout must be positive")):
        r = subprocess.run([sys.executable, "-m", "crema_hw.upload", *args],
                           capture_output=True, text=True)
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0], r.stderr
