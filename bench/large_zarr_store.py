"""The large bench's synthetic OME-Zarr: a cell 2624 voxels wide (uint16, 33.6 GiB of raw voxels at level 0), too
large for this machine's 24 GiB of memory, written chunk by chunk by zarr-python (tools/ome_zarr_writer.py).

The field, in level-0 voxel units: a cell of radius 0.45 n — a thin membrane, a cytoplasm of fine ripples, twelve
nuclei — and nothing outside it; each pyramid level samples the same field at its own (doubled) voxel centres,
the membrane's and the nuclei's edges widened by the level's voxel (a low-passed field, as a pyramid holds).
Chunks that lie wholly outside the cell are all background and are not written (Zarr reads them as the fill value
0, as zarr-python's own default does); the bench reports how many were.
"""

import math
import os
import shutil
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIZE = 2624
QUICK_SIZE = 320
LEVELS = 6
CHUNK = 128
SPACING_UM = 0.5
DTYPE = np.uint16


def shapes(size=SIZE):
    """Each level's (z, y, x) shape: level 0 halved, rounding up."""
    return [tuple(-(-size // 2**level) for _ in range(3)) for level in range(LEVELS)]


def raw_bytes(size=SIZE):
    return math.prod(shapes(size)[0]) * np.dtype(DTYPE).itemsize


class Cell:
    """The field of a cell ``size`` voxels wide: ``Cell(size)(level, slices)`` is one chunk's values (picklable)."""

    def __init__(self, size=SIZE):
        self.radius = 0.45 * size
        self.centre = 0.5 * (size - 1)
        self.nuclei = np.random.default_rng(11).uniform(-0.55, 0.55, size=(12, 3)) * self.radius + self.centre
        self.nucleus_radius = 0.12 * self.radius

    def __call__(self, level, slices):
        return block(self, level, slices)


def block(cell, level, slices):
    """The field on one chunk of level ``level`` (None when the chunk lies wholly outside the cell)."""
    step = 2.0**level
    axes = [(np.arange(s.start, s.stop, dtype=np.float32) + 0.5) * step - 0.5 for s in slices]  # level-0 units
    lo = np.array([a[0] for a in axes]) - cell.centre
    hi = np.array([a[-1] for a in axes]) - cell.centre
    nearest = np.where(lo > 0, lo, np.where(hi < 0, hi, 0.0))
    if np.linalg.norm(nearest) > cell.radius * 1.02:
        return None
    z, y, x = (a.reshape(shape) - cell.centre for a, shape in zip(axes, [(-1, 1, 1), (1, -1, 1), (1, 1, -1)]))
    r = np.sqrt(z * z + y * y + x * x) / cell.radius
    inside = r < 1.0
    width = math.hypot(0.004, step / cell.radius)  # a coarse level sees the membrane low-passed: wider, fainter
    membrane = (0.004 / width) * np.exp(-(((r - 1.0) / width) ** 2))
    ripples = 0.18 * (1.2 + np.sin(z * 0.031) * np.sin(y * 0.029) * np.sin(x * 0.027)) * inside
    value = membrane + ripples
    for nucleus in cell.nuclei:
        near = [np.clip(c, a[0], a[-1]) for c, a in zip(nucleus, axes)]
        if np.linalg.norm(np.array(near) - nucleus) > cell.nucleus_radius * 1.3:
            continue
        d = np.sqrt(
            sum((a.reshape(shape) - c) ** 2 for a, c, shape in zip(axes, nucleus, [(-1, 1, 1), (1, -1, 1), (1, 1, -1)]))
        )
        value = value + 0.8 / (1.0 + np.exp((d - cell.nucleus_radius) / (2.0 + step)))
    return np.clip(value * 30000.0, 0, 65535).astype(DTYPE)


def write(path, size=SIZE, workers=2, progress=None):
    """Write the store of a cell ``size`` voxels wide at ``path``; returns {chunks, chunks_written, disk_bytes}."""
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import ome_zarr_writer

    chunks = ome_zarr_writer.write_by_chunks(
        path,
        shapes(size),
        DTYPE,
        Cell(size),
        scale=(SPACING_UM, SPACING_UM, SPACING_UM),
        units="micrometer",
        chunks=(CHUNK, CHUNK, CHUNK),
        workers=workers,
        progress=progress,
    )
    written, disk = 0, 0
    for folder, _, files in os.walk(path):
        for name in files:
            if not name.startswith(".") and name != "zarr.json":
                written += 1
            disk += os.path.getsize(os.path.join(folder, name))
    return {"chunks": chunks, "chunks_written": written, "disk_bytes": disk}


def remove(path):
    shutil.rmtree(path, ignore_errors=True)
