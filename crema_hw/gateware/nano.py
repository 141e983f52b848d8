"""The nano processor: one slot (two triangles sharing an edge), the whole ray test."""

from amaranth import Module, Signal, signed, unsigned, Mux
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from types import SimpleNamespace
from typing import NamedTuple

from ..spec import EDGES, SLOT_COORD_WORDS, SLOT_FOLD, SLOT_ID1, SLOT_ID2
from ..widths import Widths
from .mac import MAC
from .records import SlotLoadSignature, hit_layout, vec3
from .slottest import build_denominators, build_hit_rule, build_pair_choice

__all__ = ["NanoProcessor", "NanoTiming", "setup_program", "ray_program"]

#: Register stages between the setup step counter and the MAC's operand multiplexers (the
#: micro-program's tables are registered, so the counter never drives the vertex
#: multiplexers directly).
SETUP_DECODE = 1

#: Words of every LUT RAM of a nano processor: an ECP5 TRELLIS_DPR16X4 holds 16, so the
#: RAMs are that deep and every value of their 4-bit address ports is in range (even on
#: cycles that do not write; simulators check write addresses).
LUT_RAM_DEPTH = 16

#: Steps of the setup's first phase: ``X' = X - P`` for the 12 coordinates, one a clock.
XP_STEPS = SLOT_COORD_WORDS


class NanoTiming(NamedTuple):
    """Derived timing of a nano processor (:meth:`NanoProcessor.timing`).

    Members
    -------
    clocks_per_ray : int
        K, cycles between rays: 15 products over the MACs.
    latency : int
        Cycles from ``start`` to ``out`` holding that ray's record.
    setup_cycles : int
        Cycles from ``setup`` until ``busy`` falls.
    """
    clocks_per_ray: int
    latency: int
    setup_cycles: int


def setup_program():
    """Per-frame micro-program on MAC 0: ``(a_operand, b_operand, base, sub, dest)``.

    ``E_XY[c] = X'[c+1] Y'[c+2] - X'[c+2] Y'[c+1]`` for the five edges (eq. 1's edge terms,
    two products each), then ``a1 = E_AB . C'`` and ``a2 = E_BD . C'`` (eq. 2's numerators).
    Operands are ``("xp", vertex, component)`` or ``("e", edge, component)``.
    """
    prog = []
    for k, (i, j) in enumerate(EDGES):
        for c in range(3):
            c1, c2 = (c + 1) % 3, (c + 2) % 3
            prog.append((("xp", i, c1), ("xp", j, c2), MAC.ZERO, 0, None))
            prog.append((("xp", i, c2), ("xp", j, c1), MAC.SELF, 1, ("e", k, c)))
    for n, k in enumerate((0, 3)):
        for c in range(3):
            prog.append((("e", k, c), ("xp", 2, c), MAC.ZERO if c == 0 else MAC.SELF, 0,
                         ("a", n) if c == 2 else None))
    return prog


def ray_program(macs):
    """Per-ray micro-program: for each step, the ``(edge, component)`` each MAC multiplies.

    One MAC: 15 steps, accumulating ``D[c] * E[k][c]`` over ``c``. Three MACs in a cascade:
    5 steps, one edge volume ``s_k = D . E_k`` (eq. 1) per step.
    """
    if macs == 1:
        return [[(k, c)] for k in range(5) for c in range(3)]
    return [[(k, c) for c in range(3)] for k in range(5)]


class NanoProcessor(wiring.Component):
    """One nano processor (paper section II): a slot of triangles (A, B, C) and (C, B, D).

    Per frame (``setup``), for the eye ``P`` on ``eye``: ``X' = X - P`` for the 12
    coordinates, the five edge terms ``E_XY = X' x Y'`` and the numerators
    ``a1 = E_AB . C'``, ``a2 = E_BD . C'`` (the paper's first enhancement: terms of P
    alone, once per frame). Vertices, X' and E live in LUT RAM, so the RAMs' read ports
    are the operand multiplexers.

    Per ray (``start`` with ``d``): the edge volumes ``s = D . E`` (eq. 1, the shared edge
    BC once), ``b1 = s_AB + s_BC + s_CA`` and ``b2 = -s_BC + s_BD + s_DC`` (eq. 2, adds
    only), the hit rule, and the nearer of the two triangles by the fold rule (eq. 3's
    outcome, see :func:`crema_hw.model.pair_choice`). The record on ``out`` is updated
    :attr:`latency` cycles after ``start``; a new ray may start every
    :attr:`clocks_per_ray` cycles.

    Golden twin: :func:`crema_hw.model.nano_processor` with :func:`~crema_hw.model.frame_setup`
    and :func:`~crema_hw.model.edge_volumes`.

    Parameters
    ----------
    widths : Widths
        Derived widths of the scene (or capacity design).
    macs : int
        MACs per nano processor: 1 (15 clocks per ray) or 3 (a cascade, 5 clocks per ray).
    mac_pipeline : int
        Register stages of each MAC before its accumulator (1 or 2; 2 registers the
        operands, so the operand multiplexers and the multiplier are timed apart).


    Members
    -------
    load : In(SlotLoadSignature)
        Scene load: word ``load.word`` of this slot's record (``crema_hw.spec.SLOT_RECORD``).
    eye : In(vec3(signed(widths.coord)))
        The ray origin P.
    setup : In(1)
        Start the per-frame setup (takes :attr:`setup_cycles`).
    busy : Out(1)
        Setup in progress.
    start : In(1)
        A ray enters: ``d`` is sampled this cycle.
    d : In(vec3(signed(widths.d)))
        Ray direction D.
    out : Out(hit_layout)
        The slot's nearer hit for the last finished ray.
    out_stb : Out(1)
        ``out`` was updated this cycle.
    """

    def __init__(self, widths, *, macs=1, mac_pipeline=2):
        if not isinstance(widths, Widths):
            raise TypeError("widths must be a crema_hw.widths.Widths")
        if macs not in (1, 3):
            raise ValueError(f"macs per nano processor must be 1 or 3, not {macs!r}")
        self.widths = widths
        self.macs = macs
        self.mac_pipeline = mac_pipeline
        w = widths
        super().__init__({
            "load": In(SlotLoadSignature()),
            "eye": In(vec3(signed(w.coord))), "setup": In(1), "busy": Out(1),
            "start": In(1), "d": In(vec3(signed(w.d))),
            "out": Out(hit_layout(w.a, w.b, w.id)), "out_stb": Out(1),
        })

    # ----------------------------------------------------------- derived facts
    @staticmethod
    def timing(macs=1, mac_pipeline=2):
        """:class:`NanoTiming` of a configuration, without building the component."""
        k = len(ray_program(macs))
        lat = mac_pipeline + 1
        # rays: K issues, the MAC, the edge-volume register, the sums, the output
        # register; setup: one decode register in front of the MAC, then the MAC
        return NanoTiming(k, k + lat + 3,
                          XP_STEPS + len(setup_program()) + SETUP_DECODE + lat + 1)

    @property
    def mac_a_width(self):
        """MAC operand A: X' (setup) or E (setup of a, and every ray)."""
        return max(self.widths.xp, self.widths.e)

    @property
    def mac_b_width(self):
        """MAC operand B: X' or C' (setup) or D (every ray)."""
        return max(self.widths.xp, self.widths.d)

    @property
    def mac_acc_width(self):
        """The accumulator holds every sum of eq. 1 and eq. 2 (edge terms, a, s)."""
        w = self.widths
        return max(w.e, w.a_acc, w.s_acc, w.e_prod, w.s_prod)

    @property
    def mac_latency(self):
        return self.mac_pipeline + 1

    @property
    def clocks_per_ray(self):
        """K: cycles between rays (15 products over ``macs`` MACs)."""
        return self.timing(self.macs, self.mac_pipeline).clocks_per_ray

    @property
    def latency(self):
        """Cycles from ``start`` to ``out`` holding that ray's record."""
        return self.timing(self.macs, self.mac_pipeline).latency

    @property
    def setup_cycles(self):
        """Cycles from ``setup`` until ``busy`` falls (results usable from then)."""
        return self.timing(self.macs, self.mac_pipeline).setup_cycles

    # ----------------------------------------------------------- gateware
    def elaborate(self, platform):
        """The datapath, built in the order of its golden twins: slot storage, the setup
        program (:func:`~crema_hw.model.frame_setup`), the ray schedule
        (:func:`~crema_hw.model.edge_volumes`), the denominators
        (:func:`~crema_hw.model.denominators`), the hit rule
        (:func:`~crema_hw.model.hit_flags`) and the pair choice
        (:func:`~crema_hw.model.pair_choice`)."""
        m = Module()
        p = SimpleNamespace()
        self._macs(m, p)
        self._slot_storage(m, p)
        self._setup_program(m, p)
        self._ray_schedule(m, p)
        self._setup_results(m, p)
        self._denominators(m, p)
        self._hit_rule(m, p)
        self._pair_choice(m, p)
        return m

    def _macs(self, m, p):
        """The MACs; with three, a cascade (each adds its product to the previous sum)."""
        p.macs = []
        for i in range(self.macs):
            mac = MAC(self.mac_a_width, self.mac_b_width, self.mac_acc_width,
                      pipeline=self.mac_pipeline)
            m.submodules[f"mac{i}"] = mac
            p.macs.append(mac)
        for i in range(1, self.macs):
            m.d.comb += p.macs[i].chain.eq(p.macs[i - 1].sum)
        p.lat = self.mac_latency

    def _slot_storage(self, m, p):
        """Slot storage written by the load bus: the 12 coordinates in LUT RAM (the setup
        reads them one by one, so the RAM is the vertex multiplexer), X' (two read ports,
        one per MAC operand), the edge terms (one RAM, or one per component with three
        MACs), the ids and the fold sign in registers."""
        w = self.widths
        ld = self.load
        m.submodules.vert = v_mem = Memory(shape=signed(w.coord), depth=LUT_RAM_DEPTH, init=[])
        v_wr = v_mem.write_port()
        p.v_rd = v_mem.read_port(domain="comb")
        m.d.comb += [v_wr.addr.eq(ld.word), v_wr.data.eq(ld.data),
                     v_wr.en.eq(ld.en & (ld.word < SLOT_COORD_WORDS))]
        p.id1, p.id2 = Signal(w.id, name="id1"), Signal(w.id, name="id2")
        p.has1, p.has2 = Signal(name="has1"), Signal(name="has2")
        p.fold_pos, p.fold_neg = Signal(name="fold_pos"), Signal(name="fold_neg")
        with m.If(ld.en):
            with m.Switch(ld.word):
                with m.Case(SLOT_ID1):
                    m.d.sync += [p.id1.eq(ld.data), p.has1.eq(ld.data >= 0)]
                with m.Case(SLOT_ID2):
                    m.d.sync += [p.id2.eq(ld.data), p.has2.eq(ld.data >= 0)]
                with m.Case(SLOT_FOLD):
                    m.d.sync += [p.fold_pos.eq(ld.data > 0), p.fold_neg.eq(ld.data < 0)]

        m.submodules.xp = xp_mem = Memory(shape=signed(w.xp), depth=LUT_RAM_DEPTH, init=[])
        p.xp_wr = xp_mem.write_port()
        p.xa_rd = xp_mem.read_port(domain="comb")
        p.xb_rd = xp_mem.read_port(domain="comb")

        p.e_rd, p.e_wr = [], []
        for c in range(1 if self.macs == 1 else 3):
            mem = Memory(shape=signed(w.e), depth=LUT_RAM_DEPTH, init=[])
            m.submodules[f"e{c}"] = mem
            p.e_rd.append(mem.read_port(domain="comb"))
            p.e_wr.append(mem.write_port())

    def _e_store(self, p, k, c):
        """``(write port, address)`` of edge term ``E[k][c]``."""
        return (p.e_wr[0], 3 * k + c) if self.macs == 1 else (p.e_wr[c], k)

    def _setup_program(self, m, p):
        """Per-frame setup on MAC 0 (eq. 1's edge terms and eq. 2's numerators): phase 1
        forms ``X' = X - P`` (12 steps, a subtractor), phase 2 runs
        :func:`setup_program`, whose operand addresses come from small registered tables
        indexed by the step (the decode stage, :data:`SETUP_DECODE`)."""
        w = self.widths
        lat = p.lat
        prog = setup_program()
        n_steps = XP_STEPS + len(prog)
        p.sstep = sstep = Signal(range(n_steps + 1))
        srun = Signal()
        p.dest_codes = dest_codes = {None: 0}
        for op in prog:
            if op[4] is not None and op[4] not in dest_codes:
                dest_codes[op[4]] = len(dest_codes)
        p.sdest = [Signal(range(len(dest_codes)), name=f"sdest{i}") for i in range(lat)]
        draining = Signal(range(lat + SETUP_DECODE + 2))
        with m.If(self.setup):
            m.d.sync += [srun.eq(1), sstep.eq(0)]
        with m.Elif(srun):
            m.d.sync += sstep.eq(sstep + 1)
            with m.If(sstep == n_steps - 1):
                m.d.sync += [srun.eq(0), draining.eq(lat + SETUP_DECODE)]
        with m.If(~srun & (draining != 0)):
            m.d.sync += draining.eq(draining - 1)
        m.d.comb += self.busy.eq(srun | (draining != 0) | self.setup)

        eye_c = Signal(signed(w.coord))
        with m.Switch(sstep):
            for n in range(XP_STEPS):
                with m.Case(n):
                    m.d.comb += eye_c.eq(self.eye[n % 3])
        m.d.comb += [p.v_rd.addr.eq(sstep), p.xp_wr.addr.eq(sstep),
                     p.xp_wr.data.eq(p.v_rd.data - eye_c),
                     p.xp_wr.en.eq(srun & (sstep < XP_STEPS))]

        # ``sd_valid`` marks a decoded step, one cycle after ``sstep`` named it
        assert SETUP_DECODE == 1
        p.sd_valid = Signal(name="sd_valid")
        m.d.sync += p.sd_valid.eq(srun & (sstep >= XP_STEPS))

        def table(values, shape, name):
            """A constant per phase-2 step: a small registered ROM indexed by the step."""
            sig = Signal(shape, name=name)
            with m.Switch(sstep):
                for n, v in enumerate(values):
                    with m.Case(XP_STEPS + n):
                        m.d.sync += sig.eq(v)
            return sig

        def xp_index(op):
            return 3 * op[1] + op[2]
        p.a_is_e = table([int(op[0][0] == "e") for op in prog], 1, "a_is_e")
        a_vi = table([xp_index(op[0]) if op[0][0] == "xp" else 0 for op in prog], 4, "a_vi")
        p.a_ea = table([self._e_store(p, op[0][1], op[0][2])[1] if op[0][0] == "e" else 0
                        for op in prog], 4, "a_ea")
        b_vi = table([xp_index(op[1]) for op in prog], 4, "b_vi")
        p.s_base = table([op[2] for op in prog], 2, "s_base")
        p.s_sub = table([op[3] for op in prog], 1, "s_sub")
        p.s_dest = table([dest_codes[op[4]] for op in prog], range(len(dest_codes)), "s_dest")
        m.d.comb += [p.xa_rd.addr.eq(a_vi), p.xb_rd.addr.eq(b_vi)]
        if self.macs == 1:
            p.e_data = p.e_rd[0].data
        else:       # setup reads E[k][c] from the RAM of component c
            a_c = table([op[0][2] for op in prog], 2, "a_c")
            p.e_data = Signal(signed(w.e), name="e_data")
            with m.Switch(a_c):
                for c in range(3):
                    with m.Case(c):
                        m.d.comb += p.e_data.eq(p.e_rd[c].data)

    def _ray_schedule(self, m, p):
        """Per-ray schedule (eq. 1, ``s = D . E``): :func:`ray_program` issues the products
        of each edge volume; tags travel beside the MAC pipeline to say which edge volume
        completes. Setup and rays share MAC 0 (setup has priority; the grid never starts
        a ray while busy)."""
        w = self.widths
        lat = p.lat
        rprog = ray_program(self.macs)
        K = len(rprog)
        rstep = Signal(range(K + 1))
        rrun = Signal()
        d_reg = [Signal(signed(w.d), name=f"d{'xyz'[c]}") for c in range(3)]
        # one MAC: rstep is the edge-term address 3 k + c (the order of ray_program(1));
        # k and c also run as counters, for the tags and the operand D[c]
        r_k = Signal(3)
        r_c = Signal(2)
        assert self.macs != 1 or rprog == [[(k, c)] for k in range(5) for c in range(3)]
        with m.If(self.start):
            m.d.sync += [rrun.eq(1), rstep.eq(0), r_k.eq(0), r_c.eq(0)]
            m.d.sync += [d_reg[c].eq(self.d[c]) for c in range(3)]
        with m.Elif(rrun):
            m.d.sync += rstep.eq(rstep + 1)
            with m.If(r_c == 2):
                m.d.sync += [r_c.eq(0), r_k.eq(r_k + 1)]
            with m.Else():
                m.d.sync += r_c.eq(r_c + 1)
            with m.If(rstep == K - 1):
                m.d.sync += rrun.eq(0)
        p.rtag_valid = [Signal(name=f"rtv{i}") for i in range(lat)]
        p.rtag_k = [Signal(range(5), name=f"rtk{i}") for i in range(lat)]
        issue_valid = Signal()
        issue_k = Signal(range(5))
        issue_dest = Signal(range(len(p.dest_codes)))

        e_addr = Signal(range(15))
        for rd in p.e_rd:
            m.d.comb += rd.addr.eq(e_addr)
        mac0 = p.macs[0]
        with m.If(p.sd_valid):
            m.d.comb += [e_addr.eq(p.a_ea),
                         mac0.a.eq(Mux(p.a_is_e, p.e_data, p.xa_rd.data)),
                         mac0.b.eq(p.xb_rd.data),
                         mac0.base.eq(p.s_base), mac0.sub.eq(p.s_sub), mac0.valid.eq(1),
                         issue_dest.eq(p.s_dest)]
        with m.Elif(rrun):
            m.d.comb += e_addr.eq(rstep)
            if self.macs == 1:
                d_sel = Signal(signed(w.d))
                with m.Switch(r_c):
                    for c in range(3):
                        with m.Case(c):
                            m.d.comb += d_sel.eq(d_reg[c])
                m.d.comb += [mac0.a.eq(p.e_data), mac0.b.eq(d_sel), mac0.valid.eq(1),
                             mac0.base.eq(Mux(r_c == 0, MAC.ZERO, MAC.SELF)),
                             issue_valid.eq(r_c == 2), issue_k.eq(r_k)]
            else:
                for i, mac in enumerate(p.macs):
                    m.d.comb += [mac.a.eq(p.e_rd[i].data), mac.b.eq(d_reg[i]),
                                 mac.valid.eq(1),
                                 mac.base.eq(MAC.ZERO if i == 0 else MAC.CHAIN)]
                m.d.comb += [issue_valid.eq(1), issue_k.eq(rstep)]
        m.d.sync += [p.rtag_valid[0].eq(issue_valid), p.rtag_k[0].eq(issue_k),
                     p.sdest[0].eq(issue_dest)]
        for i in range(1, lat):
            m.d.sync += [p.rtag_valid[i].eq(p.rtag_valid[i - 1]),
                         p.rtag_k[i].eq(p.rtag_k[i - 1]), p.sdest[i].eq(p.sdest[i - 1])]

    def _setup_results(self, m, p):
        """Setup results: write E, or latch a with its magnitude and sign flags (a hit's a
        and b share one strict sign, so its normalised record holds ``|a|`` and ``|b|``)."""
        w = self.widths
        res0 = p.macs[0].acc
        p.a_abs = [Signal(unsigned(w.a), name=f"a{n + 1}_abs") for n in range(2)]
        p.a_pos = [Signal(name=f"a{n + 1}_pos") for n in range(2)]
        p.a_neg = [Signal(name=f"a{n + 1}_neg") for n in range(2)]
        for wr in p.e_wr:         # data unconditional: only address and enable depend on dest
            m.d.comb += wr.data.eq(res0)
        with m.Switch(p.sdest[-1]):
            for dest, code in p.dest_codes.items():
                if dest is None:
                    continue
                with m.Case(code):
                    if dest[0] == "e":
                        wr, addr = self._e_store(p, dest[1], dest[2])
                        m.d.comb += [wr.addr.eq(addr), wr.en.eq(1)]
                    else:
                        n = dest[1]
                        m.d.sync += [p.a_abs[n].eq(Mux(res0 < 0, -res0, res0)),
                                     p.a_pos[n].eq(res0 > 0), p.a_neg[n].eq(res0 < 0)]

    def _denominators(self, m, p):
        build_denominators(m, p, self.widths)

    def _hit_rule(self, m, p):
        build_hit_rule(m, p)

    def _pair_choice(self, m, p):
        build_pair_choice(m, p, self.out, self.out_stb)
