"""The per-frame cull (CullUnit) against its golden twin (crema_hw.model.cull): the same
masks for every tile, bit for bit, on random scenes and eyes, and its clocks as its
``cycles`` property says."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.cullunit import CullUnit
from crema_hw.model.cull import frame_masks
from crema_hw.scene import load_scene, quantise
from crema_hw.scene.cull import cluster_boxes, cluster_order
from crema_hw.scene.tiles import cull_planes, tile_shape
from crema_hw.spec import slot_folds

from conftest import star_mesh, write_scene
from simutil import run, slot_words


def run_cull(planes, slots, ids, cluster, coord_width, eyes):
    """Load the slots, then per eye: start, wait, read every tile's mask. Returns the
    unit and ``[(masks, cycles)]``."""
    n = len(slots) // cluster
    dut = CullUnit(planes, n, cluster, coord_width)
    out = []

    async def tb(ctx):
        folds = slot_folds(slots)
        for si in range(len(slots)):
            for i, word in enumerate(slot_words(slots[si], ids[si], folds[si])):
                ctx.set(dut.en, 1)
                ctx.set(dut.slot, si)
                ctx.set(dut.word, i)
                ctx.set(dut.data, word)
                await ctx.tick()
        ctx.set(dut.en, 0)
        for eye in eyes:
            for c in range(3):
                ctx.set(dut.eye[c], int(eye[c]))
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            cycles = 1
            while ctx.get(dut.busy):
                await ctx.tick()
                cycles += 1
            masks = np.zeros((planes.tile_rows * planes.tile_cols, n), bool)
            for r in range(planes.tile_rows):
                for q in range(planes.tile_cols):
                    ctx.set(dut.tile_row, r)
                    ctx.set(dut.tile_col, q)
                    await ctx.tick()
                    await ctx.tick()
                    row = ctx.get(dut.row)
                    masks[r * planes.tile_cols + q] = [(row >> c) & 1 for c in range(n)]
            out.append((masks, cycles))
    run(dut, tb)
    return dut, out


@functools.lru_cache(maxsize=None)
def _scene(seed, far):
    import tempfile
    eye = (0.5, -4.0, 1.8) if far else (0.2, -1.7, 0.4)
    return quantise(load_scene(write_scene(tempfile.mkdtemp(), star_mesh(seed), eye=eye,
                                           width=16, height=8, name=f"g{seed}")))


def _ordered(qs, cluster):
    order = cluster_order(qs.slots, qs.slot_ids)
    slots, ids = qs.slots[order], qs.slot_ids[order]
    pad = -len(slots) % cluster
    slots = np.concatenate([slots, np.zeros((pad, 4, 3), np.int64)])
    ids = np.concatenate([ids, np.full((pad, 2), -1, np.int64)])
    return slots, ids


@pytest.mark.parametrize("units, cluster", [(16, 4), (8, 8)])
def test_cull_unit_equals_its_twin(units, cluster):
    qs = _scene(1, False)
    slots, ids = _ordered(qs, cluster)
    planes = cull_planes(qs.rays, *tile_shape(units))
    boxes = cluster_boxes(slots, ids, cluster)
    lim = (1 << (qs.quant.coord_bits - 1)) - 1
    eyes = [qs.eye, np.clip(qs.eye + np.array([40, -90, 25]), -lim, lim)]
    dut, out = run_cull(planes, slots, ids, cluster, qs.quant.coord_bits, eyes)
    for eye, (masks, cycles) in zip(eyes, out):
        want = frame_masks(boxes, eye, planes)
        assert 0 < want.sum() < want.size          # the cull leaves some out, keeps some
        assert (masks == want).all()
        assert cycles == dut.cycles == CullUnit.cycles_for(planes, len(slots) // cluster)
