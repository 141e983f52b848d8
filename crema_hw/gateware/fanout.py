"""The registered fan-out tree: one source reaches many leaves (nano processors, ray
units) through flip-flop stages, no flip-flop driving more than a few others, so that no net
spans the die. The grid's ray broadcast and load bus and the streaming engine's bus use it."""

from amaranth import Cat, Signal

__all__ = ["fan_out", "fan_out_depth", "fan_out_branching", "fan_in_any", "fan_in_depth",
           "MAX_FAN_OUT_DEPTH"]


#: Flip-flop stages of a fan-out tree at most. Yosys 0.70 (``synth_ecp5``) stops on an
#: internal assertion (``GetSize(conn.first) == GetSize(conn.second)`` in
#: ABC_OPS_REINTEGRATE) on a grid whose broadcast is a three-stage tree of ``TRELLIS_FF``
#: instances (36 and 56 slots at branching 4; measured), and synthesises the same grid
#: with a two-stage tree (branching 8); so the tree widens instead of deepening.
MAX_FAN_OUT_DEPTH = 2


def fan_out_branching(n_leaves, branching=4):
    """The branching a fan-out tree of ``n_leaves`` uses: ``branching``, widened until
    :data:`MAX_FAN_OUT_DEPTH` stages reach every leaf."""
    b = max(2, branching)
    while b ** MAX_FAN_OUT_DEPTH < n_leaves:
        b += 1
    return b


def fan_out(m, source, n_leaves, *, branching=4, name="fan", platform=None):
    """A registered fan-out tree: ``n_leaves`` copies of ``source``, each behind the same
    number of flip-flop stages (:func:`fan_out_depth`), no flip-flop driving more than
    :func:`fan_out_branching` others (``branching``, widened so that the tree is at most
    :data:`MAX_FAN_OUT_DEPTH` stages deep). Returns the list of leaf signals.

    Synthesis merges flip-flops with the same input (yosys ``opt_merge``; a ``keep`` on the
    wire does not stop it), which would fold the tree back into one high-fanout net. On an
    ECP5 platform the copies are therefore ECP5 flip-flops instantiated directly
    (``TRELLIS_FF``, which ``opt_merge`` leaves alone); elsewhere (simulation) plain
    registers."""
    ecp5 = getattr(platform, "family", None) == "ecp5"
    level = [source]
    depth = fan_out_depth(n_leaves, branching)
    branching = fan_out_branching(n_leaves, branching)
    for s in range(depth):
        width = min(n_leaves, branching ** (s + 1))
        nxt = []
        for i in range(width):
            r = Signal.like(source, name=f"{name}{s}_{i}")
            d = level[i * len(level) // width]
            if ecp5:
                _ecp5_register(m, d, r, f"{name}{s}_{i}")
            else:
                m.d.sync += r.eq(d)
            nxt.append(r)
        level = nxt
    return [level[i * len(level) // n_leaves] for i in range(n_leaves)]


def _ecp5_register(m, d, q, name):
    """``q <= d`` in the ``sync`` domain as one TRELLIS_FF per bit (no reset, no enable:
    the configuration the ECP5 techmap gives a plain flip-flop)."""
    from amaranth import ClockSignal, Instance, Value
    dv, qv = Value.cast(d), Value.cast(q)
    for b in range(len(qv)):
        m.submodules[f"{name}_ff{b}"] = Instance(
            "TRELLIS_FF", p_GSR="DISABLED", p_CEMUX="1", p_CLKMUX="CLK", p_LSRMUX="LSR",
            p_REGSET="RESET", p_SRMODE="LSR_OVER_CE", i_CLK=ClockSignal("sync"), i_LSR=0,
            i_DI=dv[b], o_Q=qv[b])


def fan_out_depth(n_leaves, branching=4):
    """Register stages of :func:`fan_out` (at least one, at most
    :data:`MAX_FAN_OUT_DEPTH`)."""
    b = fan_out_branching(n_leaves, branching)
    depth = 1
    while b ** depth < n_leaves:
        depth += 1
    return depth


def fan_in_depth(n_leaves, branching=4):
    """Register stages of :func:`fan_in_any`: one per level of ``branching``-input ORs (at
    least one)."""
    depth, width = 1, -(-n_leaves // branching)
    while width > 1:
        width = -(-width // branching)
        depth += 1
    return depth


def fan_in_any(m, leaves, *, branching=4, name="any"):
    """The mirror of :func:`fan_out`: whether any of ``leaves`` (one-bit signals, one per
    unit) is high, gathered through a registered tree of ``branching``-input ORs, so that
    no net spans the die in one clock. The result is the OR as it was
    :func:`fan_in_depth` clocks ago."""
    if branching < 2:
        raise ValueError(f"a fan-in tree needs a branching of at least 2, not {branching}")
    level, s = list(leaves), 0
    while True:
        nxt = []
        for i in range(0, len(level), branching):
            r = Signal(name=f"{name}{s}_{i // branching}")
            m.d.sync += r.eq(Cat(*level[i:i + branching]).any())
            nxt.append(r)
        level, s = nxt, s + 1
        if len(level) == 1:
            assert s == fan_in_depth(len(leaves), branching)
            return level[0]
