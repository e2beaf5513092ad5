"""TF-aware sparsity (empty-space skipping): which voxels a render can read, and which may become inactive.

A voxel may be dropped from the OpenVDB topology (made inactive, its value replaced by the grid's
background ``b``) when no visible sample can tell: Cycles, EEVEE and the OSL ray-marcher then skip
it, and Blender samples it as ``b``. The test is exact for trilinear interpolation (clamp-to-edge,
voxel centres at integer indices, docs/CONVENTIONS.md):

- Every trilinear *cell* (the 2×2×2 voxels c … c+1 on each axis) gets the min/max of its corners
  (:class:`CellRanges`, computed once per volume; NaN corners ignored, an all-NaN cell is void).
- The opacity is zero on a set of value intervals of the piecewise-linear TF
  (:func:`zero_intervals`, verified with the exact interval test
  :func:`core.transfer.max_opacity_over`). The background ``b`` lies in one of them, Z = [z0, z1].
- A cell is *safe* when its whole value range lies in Z as well: then any mix of its original
  values and ``b`` (what a sample reads once some corners are inactive) is a convex combination
  of values in Z, so it has zero opacity before and after. A voxel stays active when any cell it
  is a corner of is not safe; then the active set is *dilated by one voxel*, so that central-
  difference gradients (which read ±1 voxel) are unchanged wherever a sample is visible.

Hence the guarantee tested in tests/core/test_prepare.py: the reference renderer gives the same
pixels (to 1e-6) on the original array and on the masked array (inactive voxels = ``b``).

The background matters: a cell is safe only if the TF is zero *between* its values and ``b``.
With a TF that is zero on two separate bands (e.g. "ct_skin_bone": air and soft tissue both
clear, the skin band in between visible) only the band holding ``b`` can become inactive;
:func:`choose_background` picks the band that frees the most cells.

For ISOSURFACE the test is the sign of v − iso instead (:func:`iso_safe_cells`); MIP, MINIP and
AVERAGE read values, not opacity, and get no TF sparsity.

Everything is vectorised numpy on bool/compact arrays; the per-TF work (after the once-per-volume
cell ranges) is a few comparisons and shifted ORs.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from .geometry import plane_point_normal
from .transfer import max_opacity_over

DEFAULT_DILATE = 1
"""Voxels added around the active set: 1 keeps central-difference gradients exact (SHADED, ISOSURFACE)."""


# -- per-volume cell ranges ---------------------------------------------------------------------------


class CellRanges:
    """Min and max over the 8 corners of every trilinear cell of ``data`` (nx, ny, nz).

    ``low``/``high`` are shaped (max(nx − 1, 1), …): an axis of one voxel is its own cell. Integer
    data keep their dtype (fast comparisons); float data ignore NaN corners, and an all-NaN cell has
    low = +inf, high = −inf (void: safe whatever the TF). ``data_min``/``data_max`` are the finite
    extremes (floats). Computed once per volume and reused for every TF edit.
    """

    def __init__(self, data):
        data = np.asarray(data)
        if data.ndim != 3:
            raise ValueError(f"cell ranges need a 3D array, found shape {data.shape}")
        started = time.perf_counter()
        self.shape = tuple(data.shape)
        self.dtype = data.dtype
        floating = data.dtype.kind == "f"
        self.has_nan = bool(floating and not np.all(np.isfinite(data)))
        values = data
        if self.has_nan:
            values = np.where(np.isfinite(data), data, np.nan)
        lower, upper = (np.fmin, np.fmax) if self.has_nan else (np.minimum, np.maximum)
        low = high = values
        for axis in range(3):
            if values.shape[axis] > 1:
                a = _axis_slice(axis, slice(None, -1))
                b = _axis_slice(axis, slice(1, None))
                low = lower(low[a], low[b])
                high = upper(high[a], high[b])
        if self.has_nan:
            low = np.where(np.isnan(low), np.inf, low)
            high = np.where(np.isnan(high), -np.inf, high)
        self.low, self.high = low, high
        if data.size and not self.has_nan:
            self.data_min, self.data_max = float(data.min()), float(data.max())
        else:
            finite = data[np.isfinite(data)] if floating else data
            self.data_min = float(finite.min()) if finite.size else 0.0
            self.data_max = float(finite.max()) if finite.size else 0.0
        self.seconds = time.perf_counter() - started

    @property
    def cell_count(self):
        return int(self.low.size)


def _axis_slice(axis, s):
    index = [slice(None)] * 3
    index[axis] = s
    return tuple(index)


# -- the TF's zero set ----------------------------------------------------------------------------------


def zero_intervals(tf, lo, hi):
    """The closed value intervals within [lo, hi] on which ``tf``'s opacity is exactly 0, as [(z0, z1), …].

    Ends are control points or lo/hi; each interval is verified with the exact interval test
    (:func:`core.transfer.max_opacity_over`), so a [min, max] inside one has zero opacity
    everywhere. A single zero value (a V-shaped opacity touching 0) is the interval (v, v).
    """
    lo, hi = float(lo), float(hi)
    if hi < lo:
        lo, hi = hi, lo
    xs = tf.opacity_points[:, 0]
    candidates = np.unique(np.concatenate([[lo, hi], xs[(xs > lo) & (xs < hi)]]))
    point_zero = max_opacity_over(tf, candidates, candidates) <= 0.0
    pair_zero = (
        (max_opacity_over(tf, candidates[:-1], candidates[1:]) <= 0.0)
        if len(candidates) > 1
        else np.zeros(0, dtype=bool)
    )
    intervals = []
    k = 0
    while k < len(candidates):
        if not point_zero[k]:
            k += 1
            continue
        end = k
        while end < len(pair_zero) and pair_zero[end]:
            end += 1
        intervals.append((float(candidates[k]), float(candidates[end])))
        k = end + 1
    return intervals


def _representable(value, dtype):
    """``value`` converted to ``dtype`` and back equals itself (so a masked array can keep the dtype)."""
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        return float(value).is_integer() and info.min <= value <= info.max
    return float(np.asarray(value, dtype=dtype)) == float(value)


def pick_in_interval(interval, data_min, data_max, dtype=np.dtype(np.float32)):
    """A background value inside ``interval``: the data minimum or maximum when it lies there, else 0 when
    it lies there, else a value near the middle (rounded to an integer for integer data when that stays inside)."""
    z0, z1 = interval
    if z0 <= data_min <= z1:
        return float(data_min)
    if z0 <= data_max <= z1:
        return float(data_max)
    if z0 <= 0.0 <= z1:
        return 0.0
    middle = 0.5 * (z0 + z1)
    if np.dtype(dtype).kind in "iu":
        rounded = float(np.round(middle))
        if z0 <= rounded <= z1:
            return rounded
        for candidate in (np.ceil(z0), np.floor(z1)):
            if z0 <= candidate <= z1:
                return float(candidate)
    return float(middle)


def choose_background(ranges, tf):
    """(background, zero interval holding it, safe-cell count): the zero-opacity band freeing the most cells.

    ``ranges`` is a :class:`CellRanges` (or an array, from which one is made). Returns (None, None, 0)
    when the TF has no zero opacity within the data range (then nothing can be inactive).
    Ties go to the band holding the data minimum (CT air, MRI background).
    """
    background, interval, safe = _best_band(ranges if isinstance(ranges, CellRanges) else CellRanges(ranges), tf)
    return background, interval, 0 if safe is None else int(np.count_nonzero(safe))


def _best_band(ranges, tf, prefer=None):
    """(background, interval, safe cells) of the zero band freeing the most cells (None, None, None if none).

    ``prefer`` (e.g. the scan's outside value, the grids' value offset) is the background when it lies in
    that band."""
    intervals = zero_intervals(tf, ranges.data_min, ranges.data_max)
    best = best_safe = None
    best_count = -1
    for interval in intervals:
        safe = _in_interval(ranges, interval)
        count = int(np.count_nonzero(safe))
        holds_min = interval[0] <= ranges.data_min <= interval[1]
        if count > best_count or (count == best_count and holds_min):
            best, best_safe, best_count = interval, safe, count
    if best is None:
        return None, None, None
    if prefer is not None and best[0] <= float(prefer) <= best[1]:
        return float(prefer), best, best_safe
    return pick_in_interval(best, ranges.data_min, ranges.data_max, ranges.dtype), best, best_safe


def _in_interval(ranges, interval):
    z0, z1 = interval
    low, high = ranges.low, ranges.high
    if low.dtype.kind in "iu":
        # compare integers with integer bounds (no float64 temporaries): v >= z0 ⇔ v >= ceil(z0)
        info = np.iinfo(low.dtype)
        z0 = int(np.clip(np.ceil(z0), info.min - 1, info.max + 1)) if np.isfinite(z0) else (info.min - 1)
        z1 = int(np.clip(np.floor(z1), info.min - 1, info.max + 1)) if np.isfinite(z1) else (info.max + 1)
        if z0 <= info.min and z1 >= info.max:
            return np.ones(low.shape, dtype=bool)
        if z0 > info.max or z1 < info.min:
            return np.zeros(low.shape, dtype=bool)
        if z0 <= info.min:
            return high <= z1
        if z1 >= info.max:
            return low >= z0
        return (low >= z0) & (high <= z1)
    return (low >= z0) & (high <= z1)


# -- safe cells -----------------------------------------------------------------------------------------


def opacity_safe_cells(ranges, tf, background):
    """Bool per cell: every mix of its values and ``background`` has zero opacity (see the module docstring)."""
    b = float(background)
    if max_opacity_over(tf, np.array([b]), np.array([b]))[0] > 0.0:
        return np.zeros(ranges.low.shape, dtype=bool)
    holding = [iv for iv in zero_intervals(tf, min(b, ranges.data_min), max(b, ranges.data_max)) if iv[0] <= b <= iv[1]]
    if not holding:
        return np.zeros(ranges.low.shape, dtype=bool)
    return _in_interval(ranges, holding[0])


def iso_safe_cells(ranges, iso_value, background):
    """Bool per cell: its values and ``background`` all lie on one side of ``iso_value`` (v < iso or v ≥ iso),
    so no segment sampled there or across it can see a crossing that was not there, or miss one."""
    iso, b = float(iso_value), float(background)
    if b < iso:
        return ranges.high < iso
    return ranges.low >= iso


# -- from cells to voxels -------------------------------------------------------------------------------


def voxels_of_cells(unsafe_cells, shape, dilate=DEFAULT_DILATE):
    """Voxels that are a corner of an ``unsafe_cells`` cell, grown by ``dilate`` voxels (a (2d+1)³ box).

    Voxel v touches cells v − 1 and v on each axis; with the dilation, cells v − 1 − d … v + d: a
    sliding OR of width 2 + 2d along each axis, done by doubling shifts (log₂ of the width passes).
    """
    dilate = int(dilate)
    if dilate < 0:
        raise ValueError(f"dilate must be >= 0, found {dilate}")
    voxels = unsafe_cells
    for axis in range(3):
        if shape[axis] > 1:  # (an axis of one voxel is its own cell: voxel 0 ↔ cell 0)
            # output voxel v ↔ cells v − 1 − d … v + d: the cell axis padded by 1 + d on both sides
            voxels = _sliding_or(voxels, axis, 1 + dilate, 2 + 2 * dilate, shape[axis])
    return np.ascontiguousarray(voxels)


def _sliding_or(mask, axis, pad, width, n):
    """OR over a window of ``width`` along ``axis`` of ``mask`` padded by ``pad`` False on both sides: output i
    is the OR of padded i … i + width − 1, for i < n. Doubling shifts: log₂(width) passes."""
    spread = [(0, 0)] * 3
    spread[axis] = (pad, pad)
    run = np.pad(mask, spread)
    span = 1
    while span < width:
        step = min(span, width - span)
        length = run.shape[axis] - step
        run = run[_axis_slice(axis, slice(0, length))] | run[_axis_slice(axis, slice(step, step + length))]
        span += step
    return run[_axis_slice(axis, slice(0, n))]


def dilate_voxels(mask, dilate=DEFAULT_DILATE):
    """``mask`` grown by ``dilate`` voxels along every axis (a (2d+1)³ box), clipped to the grid."""
    dilate = int(dilate)
    out = mask
    for axis in range(3):
        if dilate > 0 and mask.shape[axis] > 1:
            out = _sliding_or(out, axis, dilate, 2 * dilate + 1, mask.shape[axis])
    return np.ascontiguousarray(out)


# -- the API --------------------------------------------------------------------------------------------


@dataclass
class Sparsity:
    """What :func:`tf_sparsity` found.

    mask         bool (nx, ny, nz): True = active (must be kept), False = may be inactive (= background).
    background   the value inactive voxels take (zero opacity), or None when nothing can be inactive.
    interval     the zero-opacity value band holding ``background`` (z0, z1), or None.
    rule         'opacity', 'iso' or 'none'.
    seconds      time of the per-TF part (cell ranges excluded: ``ranges_seconds``).
    """

    mask: np.ndarray
    background: float = None
    interval: tuple = None
    rule: str = "opacity"
    seconds: float = 0.0
    ranges_seconds: float = 0.0
    dilate: int = DEFAULT_DILATE
    info: dict = field(default_factory=dict)

    @property
    def active_count(self):
        return int(np.count_nonzero(self.mask))

    @property
    def active_fraction(self):
        return self.active_count / max(1, self.mask.size)

    def report(self):
        return {
            "rule": self.rule,
            "background": self.background,
            "zero_interval": None if self.interval is None else [float(v) for v in self.interval],
            "active_voxels": self.active_count,
            "voxels": int(self.mask.size),
            "active_fraction": self.active_fraction,
            "seconds": self.seconds,
            "ranges_seconds": self.ranges_seconds,
            "dilate": self.dilate,
            **self.info,
        }


def tf_sparsity(data, tf, background=None, dilate=DEFAULT_DILATE, ranges=None, iso_value=None, prefer=None):
    """The active mask of ``data`` under ``tf`` (or, with ``iso_value``, under an isosurface), with its background.

    ``background`` None picks one (:func:`choose_background`, taking ``prefer`` when it lies in the chosen
    band; for ISOSURFACE ``prefer`` when it is on the side of the data minimum, else the data minimum, or
    the maximum when the minimum is not below iso). A given background with non-zero opacity leaves every
    voxel active. ``ranges`` reuses a :class:`CellRanges` of ``data`` (recompute it only when the data
    change: a TF edit needs only this function's comparisons). NaN voxels of float data stay active for
    ISOSURFACE (a void sample must stay void there).
    """
    data = np.asarray(data)
    if ranges is None:
        ranges = CellRanges(data)
    elif ranges.shape != data.shape:
        raise ValueError(f"cell ranges are for shape {ranges.shape}, data has shape {data.shape}")
    started = time.perf_counter()
    interval = None
    if iso_value is not None:
        rule = "iso"
        if background is None:
            low_side = ranges.data_min < float(iso_value)
            if prefer is not None and (float(prefer) < float(iso_value)) == low_side:
                background = float(prefer)
            else:
                background = ranges.data_min if low_side else ranges.data_max
        safe = iso_safe_cells(ranges, iso_value, background)
    else:
        rule = "opacity"
        if background is None:
            background, interval, safe = _best_band(ranges, tf, prefer)
            if background is None:
                mask = np.ones(data.shape, dtype=bool)
                return Sparsity(
                    mask,
                    None,
                    None,
                    "none",
                    time.perf_counter() - started,
                    ranges.seconds,
                    dilate,
                    {"why": "the transfer function has no zero opacity within the data range"},
                )
        else:
            safe = opacity_safe_cells(ranges, tf, background)
            holding = [
                iv
                for iv in zero_intervals(tf, min(background, ranges.data_min), max(background, ranges.data_max))
                if iv[0] <= background <= iv[1]
            ]
            interval = holding[0] if holding else None
    mask = voxels_of_cells(~safe, data.shape, dilate)
    if iso_value is not None and ranges.has_nan:
        mask |= ~np.isfinite(data)
    return Sparsity(mask, float(background), interval, rule, time.perf_counter() - started, ranges.seconds, dilate)


def active_mask(data, tf, background=None, dilate=DEFAULT_DILATE, ranges=None, iso_value=None):
    """bool (nx, ny, nz): True where a voxel must stay active under ``tf`` (see :func:`tf_sparsity`)."""
    return tf_sparsity(data, tf, background, dilate, ranges, iso_value).mask


def masked(data, mask, background):
    """A copy of ``data`` with inactive voxels (``mask`` False) set to ``background``: what Blender samples.

    Keeps the dtype when ``background`` is representable in it, else float32 (float64 stays float64).
    """
    data = np.asarray(data)
    dtype = data.dtype
    if not _representable(background, dtype):
        dtype = np.float64 if dtype == np.float64 else np.float32
    out = np.array(data, dtype=dtype, copy=True)
    out[~mask] = background
    return out


# -- cutting planes and crop boxes ----------------------------------------------------------------------


def half_spaces(cutting_planes=(), crop=None):
    """Scene-space half-spaces (g, c) meaning g·x + c ≥ 0 is kept, from cutting planes and a crop box.

    Planes are (point, normal[, inverted]) tuples, dicts or objects (core.reference's forms); the side
    the normal points to is kept. ``crop`` is the 4×4 matrix of a crop-box Empty (its local cube
    |x|, |y|, |z| ≤ 1 is kept, as nodes.clip.box_mask) or None.
    """

    result = []
    for plane in cutting_planes:
        point, normal = plane_point_normal(plane)
        result.append((normal, -float(normal @ point)))
    if crop is not None:
        inverse = np.linalg.inv(np.asarray(crop, dtype=np.float64))
        for axis in range(3):
            row, offset = inverse[axis, :3], inverse[axis, 3]
            result.append((-row, 1.0 - offset))  # local ≤ 1
            result.append((row, 1.0 + offset))  # local ≥ −1
    return result


def cut_mask(shape, index_to_world, cutting_planes=(), crop=None, dilate=DEFAULT_DILATE):
    """bool (nx, ny, nz): voxels a sample on the kept side of every plane (and inside ``crop``) can read.

    A voxel v is read by trilinear samples within one voxel of it on each axis, and (with the
    gradient) by samples ``dilate`` voxels further: it is kept when the index box v ± (1 + dilate)
    meets every kept half-space (tested one half-space at a time: conservative). ``index_to_world``
    is the index → scene matrix the planes are given in.
    """
    shape = tuple(int(n) for n in shape)
    mask = np.ones(shape, dtype=bool)
    matrix = np.asarray(index_to_world, dtype=np.float64)
    reach = 1.0 + int(dilate)
    i, j = np.arange(shape[0], dtype=np.float64), np.arange(shape[1], dtype=np.float64)
    k = np.arange(shape[2], dtype=np.float64)
    for g_world, c_world in half_spaces(cutting_planes, crop):
        g = matrix[:3, :3].T @ g_world  # index-space gradient of the half-space function
        c = float(g_world @ matrix[:3, 3] + c_world) + reach * float(np.sum(np.abs(g)))
        plane2d = g[0] * i[:, None] + g[1] * j[None, :] + c
        if g[2] > 0:
            keep = k[None, None, :] >= (-plane2d / g[2])[:, :, None]
        elif g[2] < 0:
            keep = k[None, None, :] <= (plane2d / -g[2])[:, :, None]
        else:
            keep = np.broadcast_to((plane2d >= 0)[:, :, None], shape)
        mask &= keep
    return mask
