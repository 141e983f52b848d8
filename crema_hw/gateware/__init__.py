"""Amaranth 0.5 gateware of the CREMA machine, one module per box of the paper's Figure 1.

===============  =============================================  ============================
module           class                                          golden twin (crema_hw.model)
===============  =============================================  ============================
``records``      layouts and bus signatures                     :class:`~crema_hw.model.Hit`
``scenerom``     :class:`SceneROM` (block-RAM banks behind a    the image (``crema_hw.rom``)
                 registered multiplexer; whitening)
``loader``       :class:`SceneLoader` (checks, loads the grid)  (``crema_hw.rom``)
``raygen``       :class:`RayGenerator` (camera)                 ray_directions
``mac``          :class:`MAC` (arithmetic of eqs. 1-3)          (exact integer products)
``pipeline``     ``delay_line`` (registers beside a pipeline),  (a delayed value),
                 :class:`StreamRegister` (a register slice)     (the identity)
``nano``         :class:`NanoProcessor`                         frame_setup, edge_volumes,
                                                                denominators, hit_flags,
                                                                pair_choice, nano_processor
``selector``     :class:`Selector`, :class:`SelectorTree`       selector, tree_reduce
``grid``         :class:`Grid`, :class:`GridTiming`             trace
``setup``        :class:`SlotSetup` (streaming engine)          frame_setup
``rayunit``      :class:`RayUnit`, ``fan_out``                  stream.stream_reduce
``stream``       :class:`StreamEngine`                          stream.trace_stream,
                                                                stream.cull_masks
``cullunit``     :class:`CullUnit` (per-frame cull, each eye)   cull.frame_masks
``shader``       :class:`Shader`                                shade, pack_pixel
``framebuffer``  :class:`FrameBuffer`                           (frame of pack_pixel words)
``video``        :class:`VideoPipeline`, :class:`VGATiming`,    tmds_encode, pattern_pixel,
                 :class:`FrameBufferReader`,                    unpack_pixel
                 :class:`TMDSEncoder`, :class:`DVIEncoder`,
                 :class:`TestPattern`, :class:`DVIPHY`
===============  =============================================  ============================

Data flows one way, as in Figure 1: loader -> ray generator -> grid (or streaming engine)
-> shader -> frame buffer -> video; the connections are the signatures of :mod:`.records`.
"""

from .records import hit_layout
from .mac import MAC
from .scenerom import SceneROM
from .loader import SceneLoader
from .raygen import RayGenerator
from .nano import NanoProcessor
from .selector import Selector, SelectorTree
from .grid import Grid, GridTiming
from .setup import SlotSetup
from .rayunit import RayUnit
from .cullunit import CullUnit
from .stream import StreamEngine
from .shader import Shader
from .framebuffer import FrameBuffer
from .video import FrameBufferReader, VideoPipeline

__all__ = ["hit_layout", "MAC", "SceneROM", "SceneLoader", "RayGenerator", "NanoProcessor", "Selector",
           "SlotSetup", "RayUnit", "StreamEngine", "CullUnit",
           "SelectorTree", "Grid", "GridTiming", "Shader", "FrameBuffer", "FrameBufferReader",
           "VideoPipeline"]
