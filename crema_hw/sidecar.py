"""The files a ray-tracer build writes beside ``top.bit``, read back by the ROM swap.

``top.design.json`` is a :class:`BuiltDesign` (what the bitstream's gateware was sized for:
slots, widths, image size, ROM size) and ``top.rom.hex`` the ROM words the bitstream
holds. ``python -m crema_hw.build`` writes both; ``python -m tools.rom --swap`` reads them
to check that a new scene fits and to find the old ROM in the bitstream.
"""

import dataclasses
import json
from dataclasses import dataclass, fields

from .errors import CremaError, atomic_write
from .rom import from_hex, to_hex
from .widths import Widths

__all__ = ["BuiltDesign", "sidecar_paths", "write_sidecars", "read_sidecars"]

#: Version of the ``.design.json`` format (a mismatch is refused, not guessed at).
SIDECAR_VERSION = 3


@dataclass(frozen=True)
class BuiltDesign:
    """What a built bitstream's gateware holds.

    Members
    -------
    slots, triangles : int
        Nano processors and their triangle capacity (two per slot).
    coord_bits, dir_bits : int
        Quantisation of the design (the widths below were derived for them).
    clocks_per_ray : int or float
        The grid's K, or the streaming engine's modeled clocks a ray (frame clocks over
        pixels).
    macs_per_np : int
    width, height : int
        Frame size of the ray generator and frame buffer.
    widths : dict
        The derived datapath widths (``crema_hw.widths.Widths``), by name.
    rom_words, triangle_ids : int
        Scene ROM size in words and the triangle ids its colour table holds.
    frac_bits : int
        Guard bits of the ray generator.
    shader_widths : dict
        ``{"m": bits, "o": bits}`` of the depth shader's constants.
    eye_range : int
        Grid units the camera buttons may move the eye.
    engine : str
        ``"grid"`` or ``"stream"``.
    units, cluster : int
        The streaming engine's ray units and slots per cluster (0 for a grid).
    culled : bool
        The built scene's cull table leaves clusters out (a capacity build's names every
        cluster); a swapped scene brings its own table in its ROM image.
    shadows : bool
        The design casts shadows (its ROM carries the scene's shadow table and dark table;
        such a build's scene is not swapped).
    rom_whitened : bool
        The block RAMs hold the ROM whitened (``crema_hw.rom.whiten``; every build since
        the whitening; False for an older bitstream's record).
    frame_cull : dict or None
        The per-frame cull's tiles and side planes (``CullPlanes.as_dict``), fixed by the
        built scene's camera: a swapped scene must give the same (None: no cull on the
        chip).
    scene_in : str
        Where the design reads its scene image: ``"rom"`` (block RAM in the bitstream) or
        ``"flash"`` (the configuration flash, ``python -m tools.rom SCENE --flash``).
    frame_in : str
        Where the design keeps its frame: ``"bram"`` (block RAM) or ``"sdram"``.
    scene : str or None
        The scene now in the ROM (None: the one it was built with).
    scene_triangles : int or None
    """
    slots: int
    triangles: int
    coord_bits: int
    dir_bits: int
    clocks_per_ray: int
    macs_per_np: int
    width: int
    height: int
    widths: dict
    rom_words: int
    triangle_ids: int
    frac_bits: int
    shader_widths: dict
    eye_range: int
    engine: str = "grid"
    units: int = 0
    cluster: int = 0
    culled: bool = False
    shadows: bool = False
    rom_whitened: bool = False
    frame_cull: object = None
    scene_in: str = "rom"
    frame_in: str = "bram"
    scene: object = None
    scene_triangles: object = None

    @classmethod
    def from_design(cls, design, *, scene=None):
        """The record of a :class:`crema_hw.design.Design`."""
        f = design.facts()
        return cls(**{k.name: f.get(k.name, k.default) for k in fields(cls)
                      if k.name not in ("scene", "scene_triangles")},
                   scene=scene, scene_triangles=int(design.qscene.n_used))

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def to_json(self):
        return json.dumps({"format": SIDECAR_VERSION, **dataclasses.asdict(self)}, indent=1)

    @classmethod
    def from_json(cls, text, where):
        """Parse ``.design.json`` text; one :class:`CremaError` line naming ``where`` and
        the field for anything malformed."""
        try:
            raw = json.loads(text)
        except ValueError as exc:
            raise CremaError(f"{where}: not JSON ({exc.msg}, line {exc.lineno})") from None
        if not isinstance(raw, dict):
            raise CremaError(f"{where}: not a design record (expected a JSON object)")
        if raw.pop("format", None) != SIDECAR_VERSION:
            raise CremaError(f"{where}: design record format is not {SIDECAR_VERSION}; "
                             f"rebuild the bitstream with python -m crema_hw.build")
        known = {f.name: f for f in fields(cls)}
        extra = sorted(set(raw) - set(known))
        if extra:
            raise CremaError(f"{where}: unknown field {extra[0]!r}")
        values = {}
        for name, f in known.items():
            if name not in raw:
                if f.default is dataclasses.MISSING:
                    raise CremaError(f"{where}: field {name!r} is missing")
                continue
            v = raw[name]
            if name in ("widths", "shader_widths"):
                ok = isinstance(v, dict) and all(
                    isinstance(x, int) and not isinstance(x, bool) and x > 0
                    for x in v.values())
                need = "an object of positive integers"
            elif name == "scene":
                ok, need = v is None or isinstance(v, str), "a string"
            elif name == "frame_cull":
                ok, need = v is None or isinstance(v, dict), "an object"
            elif name == "engine":
                ok, need = v in ("grid", "stream"), "'grid' or 'stream'"
            elif name == "scene_in":
                ok, need = v in ("rom", "flash"), "'rom' or 'flash'"
            elif name == "frame_in":
                ok, need = v in ("bram", "sdram"), "'bram' or 'sdram'"
            elif name in ("culled", "shadows", "rom_whitened"):
                ok, need = isinstance(v, bool), "true or false"
            elif name == "clocks_per_ray":
                ok = isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                need = "a positive number"
            else:
                ok = v is None and f.default is None or (
                    isinstance(v, int) and not isinstance(v, bool) and v >= 0)
                need = "a non-negative integer"
            if ok and name in ("widths", "shader_widths"):
                want = ({f.name for f in fields(Widths)} if name == "widths" else {"m", "o"})
                if set(v) != want:
                    ok, need = False, f"an object with the keys {', '.join(sorted(want))}"
            if not ok:
                raise CremaError(f"{where}: field {name!r} must be {need}, not {v!r}")
            values[name] = v
        return cls(**values)


def sidecar_paths(bit):
    """``(design.json, rom.hex)`` beside a bitstream path."""
    base = bit[:-4] if bit.endswith(".bit") else bit
    return base + ".design.json", base + ".rom.hex"


def write_sidecars(bit, built, words):
    """Write ``built`` (a :class:`BuiltDesign`) and the ROM ``words`` beside ``bit``."""
    meta, hexp = sidecar_paths(bit)
    with atomic_write(meta, "w") as f:
        f.write(built.to_json())
    with atomic_write(hexp, "w") as f:
        f.write(to_hex(words))


def read_sidecars(bit):
    """``(BuiltDesign, rom words)`` of a built bitstream; one-line errors when absent or
    malformed."""
    import os
    meta, hexp = sidecar_paths(bit)
    if not (os.path.exists(meta) and os.path.exists(hexp)):
        raise CremaError(f"{bit}: no {os.path.basename(meta)} / {os.path.basename(hexp)} "
                         f"beside it (build it with python -m crema_hw.build)")
    with open(meta) as f:
        built = BuiltDesign.from_json(f.read(), os.path.basename(meta))
    with open(hexp) as f:
        try:
            words = from_hex(f.read())
        except CremaError as exc:
            raise CremaError(f"{os.path.basename(hexp)}: {exc}") from None
    if len(words) != built.rom_words or any(not 0 <= w < 1 << 32 for w in words):
        raise CremaError(f"{os.path.basename(hexp)}: holds {len(words)} words, the design "
                         f"record says {built.rom_words}")
    return built, words
