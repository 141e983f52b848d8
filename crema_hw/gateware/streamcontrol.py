"""Two pieces of the streaming engine's control (:class:`~crema_hw.gateware.StreamEngine`):
the tile a tile's first ray starts, and the slots' metadata address behind their words."""

from amaranth import Mux, Signal

from .pipeline import delay_line
from .rayunit import RayUnit

__all__ = ["next_tile", "metadata_address"]


def next_tile(m, engine, row_col, ntile):
    """At a tile's first ray: with the cull on the chip, its tile row and column
    ``row_col`` (tag 0 is the frame's first tile, each further tile the next column,
    then row); else its row of the cull table, ``ntile``, from the tag."""
    tag = engine.rays.payload.tag
    if row_col:
        n_row, n_col = row_col
        with m.If(tag == 0):
            m.d.sync += [n_row.eq(0), n_col.eq(0)]
        with m.Elif(n_col == engine.planes.tile_cols - 1):
            last_row = n_row == engine.planes.tile_rows - 1
            m.d.sync += [n_row.eq(Mux(last_row, 0, n_row + 1)), n_col.eq(0)]
        with m.Else():
            m.d.sync += n_col.eq(n_col + 1)
    else:
        tile = tag >> (engine.units - 1).bit_length()
        m.d.sync += ntile.eq(Mux(tile < engine.tile_rows, tile, 0)
                             if engine.tile_rows > 1 else 0)


def metadata_address(m, engine, tables, src, issue, step, slot):
    """The slots' metadata onto the bus: its address register takes the slot
    ``META_DELAY - 1`` clocks after the slot's first word was issued and holds it
    until the next slot's, so the slot's metadata is on the bus from ``META_DELAY``
    clocks after that word (both reads take ``TABLE_LATENCY`` clocks) until the next
    slot's."""
    first_word = Signal()
    m.d.comb += first_word.eq(issue & (step == 0))
    meta_delay = RayUnit.meta_delay(engine.config.widths, engine.shadow, engine.macs)
    req = delay_line(m, first_word, meta_delay - 1, name="meta_req")
    req_slot = delay_line(m, slot, meta_delay - 1, name="meta_slot")
    meta_addr = Signal.like(tables.meta_addr)
    with m.If(req[-1]):
        m.d.sync += meta_addr.eq(req_slot[-1])
    m.d.comb += [tables.meta_addr.eq(meta_addr), src.meta.eq(tables.meta)]
