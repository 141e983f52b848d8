"""Registers that carry a value beside a pipeline, and a memory with pipelined reads."""

from types import SimpleNamespace

from amaranth import Elaboratable, Module, Signal
from amaranth.lib.memory import Memory

__all__ = ["delay_line", "BankedMemory"]


def delay_line(m, value, n, *, name, en=None):
    """``n`` registers in a row behind ``value`` in the ``sync`` domain: element ``i`` of
    the returned list holds ``value`` as it was ``i + 1`` clocks ago (``i + 1`` clocks with
    ``en`` high, when ``en`` is given), so ``[-1]`` is ``value`` delayed ``n`` clocks. The
    flags, tags and operands that must arrive together with a pipelined result travel in
    these. ``n = 0`` gives an empty list."""
    if n < 0:
        raise ValueError(f"a delay line has at least 0 stages, not {n}")
    stages = [Signal.like(value, name=f"{name}{i}") for i in range(n)]
    feed = [value] + stages[:-1]
    moves = [s.eq(d) for s, d in zip(stages, feed)]
    if en is None:
        m.d.sync += moves
    else:
        with m.If(en):
            m.d.sync += moves
    return stages


class BankedMemory(Elaboratable):
    """A memory split by address into banks of ``bank_depth`` words, with registered reads.

    A memory of many block RAMs spread over the die needs a wide multiplexer after them;
    block RAM's clock-to-out (about 5.7 ns on the ECP5) plus that multiplexer's logic and
    wires was the critical path of the streaming engine (the slot tables into the bus, the
    scene ROM into the load bus). Here every bank's read data is registered beside its
    block RAMs, and one registered multiplexer over those registers picks the addressed
    bank: a read's data is on ``data`` :data:`READ_LATENCY` clocks after its ``addr``.
    Each bank is a :class:`~amaranth.lib.memory.Memory` holding a contiguous run of
    addresses, so a bank depth that is a multiple of the block RAM's depth leaves every
    block RAM's contents as they were in one memory (the ROM swap relies on it).

    Parameters
    ----------
    shape : shape-castable
    depth : int
    init : sequence of int
        The first words (the rest are 0).
    bank_depth : int
        Words per bank, a power of two.

    Members
    -------
    Ports are made before elaboration: :meth:`read_port` (``addr`` in, ``data`` out) and
    :meth:`write_port` (``addr``, ``data``, ``en`` in; one write port).
    """

    #: Clocks from a read's address to its data: the block RAM, the bank register, the
    #: multiplexer's register.
    READ_LATENCY = 3

    def __init__(self, *, shape, depth, init=(), bank_depth=1024):
        if depth < 1:
            raise ValueError(f"a memory has at least one word, not {depth!r}")
        if bank_depth < 1 or bank_depth & (bank_depth - 1):
            raise ValueError(f"bank_depth must be a power of two, not {bank_depth!r}")
        init = list(init)
        if len(init) > depth:
            raise ValueError(f"{len(init)} initial words for a depth of {depth}")
        self.shape = shape
        self.depth = depth
        self.init = init
        self.bank_depth = min(bank_depth, 1 << max(0, (depth - 1).bit_length()))
        self._reads = []
        self._write = None

    @property
    def read_latency(self):
        return self.READ_LATENCY

    @property
    def banks(self):
        """Banks: ``depth`` divided by ``bank_depth``, rounded up."""
        return -(-self.depth // self.bank_depth)

    def read_port(self):
        """A read port: set ``addr``; ``data`` follows :data:`READ_LATENCY` clocks later."""
        n = len(self._reads)
        port = SimpleNamespace(addr=Signal(range(self.depth), name=f"rd{n}_addr"),
                               data=Signal(self.shape, name=f"rd{n}_data"))
        self._reads.append(port)
        return port

    def write_port(self):
        """The write port (``en`` high writes ``data`` at ``addr`` this clock)."""
        if self._write is not None:
            raise ValueError("a BankedMemory has one write port")
        self._write = SimpleNamespace(addr=Signal(range(self.depth), name="wr_addr"),
                                      data=Signal(self.shape, name="wr_data"),
                                      en=Signal(name="wr_en"))
        return self._write

    def elaborate(self, platform):
        m = Module()
        bd, nb = self.bank_depth, self.banks
        low = (bd - 1).bit_length()
        banks = []
        for b in range(nb):
            words = self.init[b * bd:(b + 1) * bd]
            depth = min(bd, self.depth - b * bd)
            mem = Memory(shape=self.shape, depth=depth, init=words)
            m.submodules[f"bank{b}"] = mem
            banks.append(mem)
        if self._write is not None:
            wr = self._write
            for b, mem in enumerate(banks):
                p = mem.write_port()
                m.d.comb += [p.addr.eq(wr.addr[:low] if low else 0), p.data.eq(wr.data),
                             p.en.eq(wr.en & ((wr.addr >> low) == b if nb > 1 else 1))]
        for n, port in enumerate(self._reads):
            held = []
            for b, mem in enumerate(banks):
                p = mem.read_port()
                m.d.comb += p.addr.eq(port.addr[:low] if low else 0)
                r = Signal(self.shape, name=f"rd{n}_bank{b}")
                m.d.sync += r.eq(p.data)
                held.append(r)
            which = delay_line(m, port.addr >> low, 2, name=f"rd{n}_bank")
            out = Signal(self.shape, name=f"rd{n}_out")
            if nb == 1:
                m.d.sync += out.eq(held[0])
            else:
                with m.Switch(which[-1]):
                    for b, r in enumerate(held):
                        with m.Case(b):
                            m.d.sync += out.eq(r)
            m.d.comb += port.data.eq(out)
        return m
