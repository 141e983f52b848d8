"""The scene ROM in block-RAM banks, read through a registered multiplexer tree."""

from amaranth import Cat, Const, Module
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..romformat import WHITEN_MAX_WORDS, WHITEN_RUN_BITS, whiten, whitening_terms
from .banks import BANK_WORDS, MUX_LEVELS, READ_LATENCY, bank_fan_in, read_tree

__all__ = ["SceneROM", "ROMReadSignature", "BANK_WORDS", "MUX_LEVELS", "READ_LATENCY",
           "whitening_value"]


def whitening_value(addr):
    """The ROM's whitening word at word address ``addr`` (an Amaranth value), as
    :func:`crema_hw.rom.whitening` (its golden twin) defines it: per bit, two parities, one
    product and a rotated bilinear term of the address's bits inside its 512-word run
    (``x``) and the run's number (``r``); two or three LUT levels, no multiplier."""
    n = WHITEN_RUN_BITS
    x = addr[:n]
    if len(x) < n:                  # a ROM of less than a block: the upper bits are 0
        x = Cat(x, Const(0, n - len(x)))
    r = addr[n:]
    bits = []
    for bit in range(32):
        xm, rm, (p, q), rot = whitening_terms(bit)
        terms = [(x & xm).xor(), x[p] & x[q]]
        if len(r):
            terms.append((r & (rm & ((1 << len(r)) - 1))).xor())
            terms += [r[s] & x[(s + rot) % n] for s in range(len(r))]
        v = terms[0]
        for t in terms[1:]:
            v = v ^ t
        bits.append(v)
    return Cat(*bits)


class ROMReadSignature(wiring.Signature):
    """A read port of the scene ROM (``Out`` is the reader's side).

    Members
    -------
    addr : Out(addr_width)
        Word address, taken every clock.
    data : In(32)
        The word at ``addr`` as the ROM image holds it (:data:`READ_LATENCY` clocks
        later).
    """

    def __init__(self, addr_width):
        super().__init__({"addr": Out(addr_width), "data": In(32)})


class SceneROM(wiring.Component):
    """The scene ROM image (``crema_hw.rom``) in block RAM, with read ports whose path
    from the block RAMs to the reader is cut by registers.

    The image is split into banks of ``bank_words`` words, each its own memory (a pair of
    block RAMs); the read address is registered before it fans out to the banks, every
    bank's output word is registered beside it, then a tree of
    :data:`MUX_LEVELS` registered multiplexer levels picks the addressed bank's word, with
    a fan-in of :attr:`fan_in` banks a level. So no path runs from a block RAM's output
    (whose clock-to-output delay is the ECP5's longest) through a multiplexer across the
    die: each level is one hop between flip-flops. The block RAMs hold the words
    whitened (:func:`crema_hw.rom.whiten`), and the last level XORs the whitening of the
    address (:func:`whitening_value`, computed from the address as it travels beside the
    tree) off the word, so that ``python -m tools.rom --swap`` finds any image. Reads
    take :attr:`latency` clocks and one may start every clock on every port.

    Golden twin: the ROM image itself (``words[addr]``, :attr:`latency` clocks later).

    Parameters
    ----------
    words : list of int
        The ROM image, 32-bit words (``crema_hw.rom.encode``).
    ports : int
        Read ports.
    bank_words : int
        Words of a bank (a power of two; :data:`BANK_WORDS` for the ECP5).

    Members
    -------
    read : In(ROMReadSignature(addr_width)).array(ports)
        The read ports.
    """

    def __init__(self, words, *, ports=2, bank_words=BANK_WORDS):
        self.words = [int(w) & 0xFFFFFFFF for w in words]
        if not self.words:
            raise ValueError("the scene ROM needs at least one word")
        if len(self.words) > WHITEN_MAX_WORDS:
            raise ValueError(f"the scene ROM holds at most {WHITEN_MAX_WORDS} words, not "
                             f"{len(self.words)}")
        if ports < 1:
            raise ValueError(f"the scene ROM needs at least one read port, not {ports!r}")
        if bank_words < 1 or bank_words & (bank_words - 1):
            raise ValueError(f"a bank holds a power of two of words, not {bank_words!r}")
        self.n_ports = ports
        self.bank_words = bank_words
        self.depth = len(self.words)
        self.addr_width = max(1, (self.depth - 1).bit_length())
        white = whiten(self.words)
        bw = bank_words
        #: The banks' memories (their contents: the whitened image, ``bank_words`` a bank).
        self.banks = [Memory(shape=32, depth=min(bw, self.depth - b * bw),
                             init=white[b * bw:(b + 1) * bw]) for b in range(self.n_banks)]
        super().__init__({"read": In(ROMReadSignature(self.addr_width)).array(ports)})

    @property
    def latency(self):
        """Clocks from a read's address to its word (:data:`READ_LATENCY`)."""
        return READ_LATENCY

    @property
    def n_banks(self):
        """Banks the image is split into (the last may be shorter)."""
        return -(-self.depth // self.bank_words)

    @property
    def fan_in(self):
        """Banks each multiplexer of the first level chooses between: a power of two,
        about the square root of :attr:`n_banks`, so that both levels are about equally
        wide (the second chooses between ``ceil(n_banks / fan_in)`` words)."""
        return bank_fan_in(self.n_banks)

    def elaborate(self, platform):
        m = Module()
        for b, mem in enumerate(self.banks):
            m.submodules[f"bank{b}"] = mem
        for p, port in enumerate(self.read):
            m.d.comb += port.data.eq(read_tree(m, self.banks, port.addr, self.bank_words,
                                               name=f"p{p}", mask=whitening_value))
        return m
