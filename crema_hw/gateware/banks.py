"""Memories in block-RAM banks, read through a registered multiplexer tree.

A memory deeper than one block RAM is many blocks; read as one memory, yosys puts a
multiplexer over all their outputs behind the blocks, and that path (the ECP5 block RAM's
clock-to-output delay, the longest of the die, then the multiplexer's LUTs and wires across
the die) was the critical path of every large design. Here each bank is its own memory,
its output word is registered beside it, and :data:`MUX_LEVELS` registered levels pick the
addressed bank's word: every level is one hop between flip-flops. A read takes
:data:`READ_LATENCY` clocks, whatever the depth, and one may start every clock.
"""

import math

from amaranth import Array, Const, Module, Shape, Signal, Value
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

__all__ = ["BankedMemory", "BANK_WORDS", "EBR_MODES", "MUX_LEVELS", "READ_LATENCY",
           "WRITE_LATENCY", "bank_fan_in", "bank_words_for", "ebr_blocks", "read_tree"]

#: Words of one bank of the scene ROM: a pair of DP16KD block RAMs in their 1024 x 18
#: mode holds 1024 32-bit words with both ports reading.
BANK_WORDS = 1024

#: Modes of an ECP5 DP16KD block RAM as (depth, width) (the 512 x 36 mode is pseudo dual
#: port, which is how a one-write one-read table uses it).
EBR_MODES = ((16384, 1), (8192, 2), (4096, 4), (2048, 9), (1024, 18), (512, 36))

#: Registered levels of the multiplexer that picks the addressed bank's word.
MUX_LEVELS = 2

#: Clocks from a read's address to its word: the address register (the address fans out
#: to every bank's block RAMs from a flip-flop, not from the reader's logic), the block
#: RAM's address register, the bank's data register, and one per multiplexer level.
READ_LATENCY = 3 + MUX_LEVELS

#: Clocks from a write on :class:`BankedMemory`'s port to the bank's write (its address,
#: data and enable are registered once on their way to the banks).
WRITE_LATENCY = 1


def _mode_blocks(depth, width, mode):
    """Block RAMs of a ``depth`` x ``width`` memory in one DP16KD ``mode`` (depth, width)."""
    return math.ceil(width / mode[1]) * math.ceil(depth / mode[0])


def ebr_blocks(depth, width):
    """Block RAMs of a ``depth`` x ``width`` memory in the best of the DP16KD modes."""
    return min(_mode_blocks(depth, width, mode) for mode in EBR_MODES)


def bank_words_for(depth, width):
    """The bank of a ``depth`` x ``width`` :class:`BankedMemory`: the depth of the DP16KD
    mode that holds the memory in the fewest blocks (:func:`ebr_blocks`; of equals, the
    deepest, for the fewest banks), so that banking costs no block RAM; a bank is then a
    column of ``ceil(width / mode width)`` blocks."""
    return min(EBR_MODES, key=lambda mode: (_mode_blocks(depth, width, mode), -mode[0]))[0]


def bank_fan_in(n_banks):
    """Banks a multiplexer of the tree's first level chooses between: a power of two,
    about the square root of ``n_banks``, so that both levels are about equally wide (the
    second chooses between ``ceil(n_banks / fan_in)`` words)."""
    return 1 << math.ceil(math.log2(n_banks) / 2) if n_banks > 1 else 1


def read_tree(m, banks, addr, bank_words, *, name, mask=None):
    """One read port over the memories ``banks`` (``bank_words`` words each, the last one
    possibly shorter): drives a new read port of each bank from ``addr`` and returns the
    addressed word, :data:`READ_LATENCY` clocks after its address.

    ``mask``, if given, is a function of the address (as it travels two clocks behind
    ``addr``) returning a word that the tree registers twice and XORs into the last level
    (the scene ROM's whitening, :class:`~crema_hw.gateware.scenerom.SceneROM`)."""
    width = Shape.cast(banks[0].shape).width
    lb = bank_words.bit_length() - 1
    fan = bank_fan_in(len(banks))
    lf = fan.bit_length() - 1
    groups = -(-len(banks) // fan)
    # the address as it travels beside the tree: a1 into the block RAMs, a2 with their
    # words, a3 with the banks' registers, a4 with the first level's words
    a1, a2, a3, a4 = (Signal.like(addr, name=f"{name}_a{i}") for i in (1, 2, 3, 4))
    m.d.sync += [a1.eq(addr), a2.eq(a1), a3.eq(a2), a4.eq(a3)]
    held = []
    for b, mem in enumerate(banks):
        rp = mem.read_port()
        m.d.comb += rp.addr.eq(a1[:lb] if lb else 0)
        q = Signal(width, name=f"{name}_bank{b}")
        m.d.sync += q.eq(Value.cast(rp.data))
        held.append(q)
    bank3 = a3[lb:] if len(a3) > lb else Const(0, 1)
    bank4 = a4[lb:] if len(a4) > lb else Const(0, 1)
    level1 = []
    for g in range(groups):
        s = Signal(width, name=f"{name}_group{g}")
        part = held[g * fan:(g + 1) * fan]
        m.d.sync += s.eq(part[0] if len(part) == 1 else Array(part)[bank3[:lf]])
        level1.append(s)
    word = level1[0] if groups == 1 else Array(level1)[bank4[lf:]]
    out = Signal(width, name=f"{name}_word")
    if mask is not None:
        w3 = Signal(width, name=f"{name}_mask3")
        w4 = Signal(width, name=f"{name}_mask4")
        m.d.sync += [w3.eq(mask(a2)), w4.eq(w3)]
        word = word ^ w4
    m.d.sync += out.eq(word)
    return out


class BankedReadSignature(wiring.Signature):
    """A read port of a :class:`BankedMemory` (``Out`` is the reader's side).

    Members
    -------
    addr : Out(addr_width)
        Word address, taken every clock.
    data : In(shape)
        The word at ``addr``, :data:`READ_LATENCY` clocks later.
    """

    def __init__(self, addr_width, shape):
        super().__init__({"addr": Out(addr_width), "data": In(shape)})


class BankedWriteSignature(wiring.Signature):
    """The write port of a :class:`BankedMemory` (``Out`` is the writer's side).

    Members
    -------
    en : Out(1)
    addr : Out(addr_width)
    data : Out(shape)
        Written :data:`WRITE_LATENCY` clocks later.
    """

    def __init__(self, addr_width, shape):
        super().__init__({"en": Out(1), "addr": Out(addr_width), "data": Out(shape)})


class BankedMemory(wiring.Component):
    """A memory of ``depth`` words of ``shape`` in banks of ``bank_words`` words, with one
    write port and read ports whose path from the block RAMs is cut by registers
    (:func:`read_tree`).

    Writes reach the banks :data:`WRITE_LATENCY` clocks after the port (registered once,
    so the write bus does not fan out from the writer's logic to every bank); a read
    returns its word :data:`READ_LATENCY` clocks after its address. A read sees a write
    issued :data:`WRITE_LATENCY` or more clocks before it (the write and the read's
    address both reach the block RAMs a clock late; a block RAM read in the clock of a
    write gives the old word).

    Golden twin: a list of words (``words[addr] = data`` on a write; ``words[addr]``,
    :attr:`read_latency` clocks after the address, on a read).

    Parameters
    ----------
    shape : shape-castable
        A word (a signed or unsigned shape, or a ``lib.data`` layout).
    depth : int
    ports : int
        Read ports.
    bank_words : int or None
        Words of a bank (a power of two); None: :func:`bank_words_for` the depth and width.

    Members
    -------
    write : In(BankedWriteSignature(addr_width, shape))
    read : In(BankedReadSignature(addr_width, shape)).array(ports)
    """

    def __init__(self, shape, depth, *, ports=1, bank_words=None):
        if not isinstance(depth, int) or depth < 1:
            raise ValueError(f"a banked memory needs at least one word, not {depth!r}")
        if ports < 1:
            raise ValueError(f"a banked memory needs at least one read port, not {ports!r}")
        if bank_words is None:
            bank_words = bank_words_for(depth, Shape.cast(shape).width)
        if not isinstance(bank_words, int) or bank_words < 1 or bank_words & (bank_words - 1):
            raise ValueError(f"a bank holds a power of two of words, not {bank_words!r}")
        self.shape = shape
        self.width = Shape.cast(shape).width
        self.depth = depth
        self.n_ports = ports
        self.bank_words = bank_words
        self.addr_width = max(1, (depth - 1).bit_length())
        super().__init__({
            "write": In(BankedWriteSignature(self.addr_width, shape)),
            "read": In(BankedReadSignature(self.addr_width, shape)).array(ports),
        })

    @property
    def read_latency(self):
        """Clocks from a read's address to its word (:data:`READ_LATENCY`)."""
        return READ_LATENCY

    @property
    def write_latency(self):
        """Clocks from a write on the port to the bank's write (:data:`WRITE_LATENCY`)."""
        return WRITE_LATENCY

    @property
    def n_banks(self):
        """Banks the memory is split into (the last may be shorter)."""
        return -(-self.depth // self.bank_words)

    @property
    def fan_in(self):
        """Banks each multiplexer of the first level chooses between (:func:`bank_fan_in`)."""
        return bank_fan_in(self.n_banks)

    def elaborate(self, platform):
        m = Module()
        bw = self.bank_words
        lb = bw.bit_length() - 1
        banks = []
        for b in range(self.n_banks):
            # a short last bank rounded up to a power of two, so that every address of
            # the bank's width is in it (the bank still fits its mode's blocks)
            rest = min(bw, self.depth - b * bw)
            mem = Memory(shape=self.width, depth=1 << (rest - 1).bit_length(), init=[])
            m.submodules[f"bank{b}"] = mem
            banks.append(mem)
        en = Signal()
        addr = Signal(self.addr_width)
        wdata = Signal(self.width)
        m.d.sync += [en.eq(self.write.en), addr.eq(self.write.addr),
                     wdata.eq(Value.cast(self.write.data))]
        for b, mem in enumerate(banks):
            wp = mem.write_port()
            hit = (addr[lb:] == b) if len(addr) > lb else Const(1, 1)
            m.d.comb += [wp.en.eq(en & hit), wp.addr.eq(addr[:lb] if lb else 0),
                         wp.data.eq(wdata)]
        for p, port in enumerate(self.read):
            m.d.comb += port.data.eq(read_tree(m, banks, port.addr, bw, name=f"p{p}"))
        return m
