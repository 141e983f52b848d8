"""Golden twins of the video path (``crema_hw.gateware.video``): the DVI 1.0 TMDS code
and the test pattern."""

from ..spec import PATTERN_BARS, TMDS_CONTROL

__all__ = ["TMDS_CONTROL", "PATTERN_BARS", "tmds_encode", "tmds_decode", "pattern_pixel"]

def tmds_encode(data, c, de, disparity):
    """One TMDS symbol: ``(word10, new_disparity)``. ``data`` 8 bits, ``c`` the two control
    bits (used when ``de`` is 0), ``disparity`` the running disparity (a signed count)."""
    if not de:
        return TMDS_CONTROL[c & 3], 0
    d = [(data >> i) & 1 for i in range(8)]
    n1 = sum(d)
    use_xnor = n1 > 4 or (n1 == 4 and d[0] == 0)
    q = [d[0]]
    for i in range(1, 8):
        q.append(1 - (q[-1] ^ d[i]) if use_xnor else q[-1] ^ d[i])
    q8 = 0 if use_xnor else 1
    ones = sum(q)
    zeros = 8 - ones
    qv = sum(b << i for i, b in enumerate(q))
    inv = (~qv) & 0xFF
    if disparity == 0 or ones == zeros:
        if q8:
            word, disparity = qv | (1 << 8), disparity + ones - zeros
        else:
            word, disparity = inv | (1 << 9), disparity + zeros - ones
    elif (disparity > 0 and ones > zeros) or (disparity < 0 and zeros > ones):
        word = inv | (q8 << 8) | (1 << 9)
        disparity += 2 * q8 + zeros - ones
    else:
        word = qv | (q8 << 8)
        disparity += -2 * (1 - q8) + ones - zeros
    return word, disparity


def tmds_decode(word):
    """Inverse of :func:`tmds_encode`: ``("data", byte)`` or ``("control", c)``."""
    if word in TMDS_CONTROL:
        return "control", TMDS_CONTROL.index(word)
    q = word & 0xFF
    if (word >> 9) & 1:
        q = ~q & 0xFF
    d = q & 1
    for i in range(1, 8):
        a, b = (q >> i) & 1, (q >> (i - 1)) & 1
        bit = a ^ b if (word >> 8) & 1 else 1 - (a ^ b)
        d |= bit << i
    return "data", d


#: The eight colour bars of the test pattern, left to right.


def pattern_pixel(x, y, frame, width=640, height=480):
    """The test pattern: eight colour bars, a grey ramp in the bottom eighth, and a 32x32
    square that moves 2 pixels a frame along the top and changes colour every 32 frames
    (so a frozen picture shows)."""
    bar = sum(1 for k in range(1, 8) if x >= (k * width) // 8)
    rgb = PATTERN_BARS[bar]
    if y >= height - height // 8:
        g = min(255, (x * 205) >> 9)
        rgb = (g, g, g)
    sx = (2 * frame) % (width - 32)
    if 16 <= y < 48 and sx <= x < sx + 32:
        rgb = (255, 255, 255) if (frame >> 5) & 1 == 0 else (255, 0, 255)
    return rgb
