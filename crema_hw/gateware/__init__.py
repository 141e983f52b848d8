"""Amaranth 0.5 gateware of the CREMA machine, one module per box of the paper's Figure 1.

==================  ======================================  ============================
module              class                                   golden twin (crema_hw.model)
==================  ======================================  ============================
``mac``             :class:`MAC`                            (arithmetic of eqs. 1-3)
``nano``            :class:`NanoProcessor`                  frame_setup, edge_volumes,
                                                            denominators, hit_flags,
                                                            pair_choice, nano_processor
``selector``        :class:`Selector`, :class:`SelectorTree` selector, tree_reduce
``grid``            :class:`Grid`                           trace
==================  ======================================  ============================
"""

from .records import hit_layout
from .mac import MAC
from .nano import NanoProcessor
from .selector import Selector, SelectorTree
from .grid import Grid

__all__ = ["hit_layout", "MAC", "NanoProcessor", "Selector", "SelectorTree", "Grid"]
