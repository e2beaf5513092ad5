"""Walks rays through a volume: clipping to the cell box, camera range and cutting planes, trilinear sampling,
macrocells, stepping.

This is the "march and sample" half of the reference renderer (core.reference); what happens at
each sample is the caller's *visit* policy (core.composite), as in pbrt-v4's split between
walking a ray and handling an event.

Geometry. Rays are given in scene space (unit directions, so the ray parameter t is a length in
scene units) and carried into the volume's index space with the inverse of ``index_to_world``;
t keeps its meaning there. The volume occupies its box of voxel *cells*, index −0.5 … n − 0.5
on each axis (docs/CONVENTIONS.md). A ray keeps the part of [0, t_max] inside that box and on
the kept side of every cutting plane (``dot(x − point, normal) ≥ 0``); these sets are convex,
so what is left is one interval [t_enter, t_exit].

Stepping. Segment boundaries are b_0 = t_enter, b_j = t_enter + (j − 1 + u)·Δ (j ≥ 1), the last
segment ending at t_exit: every segment is Δ long except the first (u·Δ, u ∈ (0, 1] per ray,
u = 1 unless jittered) and the last (truncated). A segment is sampled at its midpoint
(``MIDPOINT``: the midpoint rule, one sample per segment) or at both ends (``ENDS``: for
pre-integration and isosurfaces; the back sample of one segment is the front of the next).

Sampling. Trilinear interpolation in index space with clamp-to-edge (positions are clamped to
0 … n − 1 per axis, so within half a voxel of the box faces the edge value holds). A sample
whose 8-voxel stencil holds a NaN or an infinity is *void* (NaN): compositors treat it as empty.

Empty-space skipping. Macrocells of ``size`` voxels keep the min and max of every voxel that can
influence a sample inside them (the cell grown by one voxel). When the caller says a macrocell
cannot contribute (its ``skip`` policy), the walk jumps to the first segment whose sample lies
beyond the macrocell along the ray; sample positions are not moved, so images do not change.
"""

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

MIDPOINT = "MIDPOINT"
ENDS = "ENDS"

STEP_TOLERANCE = 1e-4
"""Slack, in steps, of every marcher (this module, the kernel, the OSL shader): a ray whose length is within it
of a whole number of steps gets no extra sliver, and a segment within it of a whole step counts as one. One
rule for float64 and float32 alike: the OSL shader's step counts carry float32 rounding of ~1e-5 steps."""


# -- fields -----------------------------------------------------------------------------------------


def finite_or_nan(values):
    """float64 copy of ``values`` with ±inf replaced by NaN (NaN marks a void sample)."""
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(values), values, np.nan)


def trilinear(data, points):
    """Trilinear interpolation of ``data`` (nx, ny, nz) or (nx, ny, nz, C) at index-space ``points`` (N, 3).

    Clamp-to-edge. Returns float64 (N,) or (N, C); a stencil touching a non-finite voxel gives NaN.
    """
    shape = np.array(data.shape[:3])
    points = np.clip(points, 0.0, shape - 1)
    lower = np.minimum(np.floor(points).astype(np.intp), np.maximum(shape - 2, 0))
    frac = points - lower
    upper = np.minimum(lower + 1, shape - 1)
    flat = data.reshape((-1,) + data.shape[3:])
    stride_x, stride_y = shape[1] * shape[2], shape[2]
    ix = (lower[:, 0] * stride_x, upper[:, 0] * stride_x)
    iy = (lower[:, 1] * stride_y, upper[:, 1] * stride_y)
    iz = (lower[:, 2], upper[:, 2])
    fx, fy, fz = frac[:, 0], frac[:, 1], frac[:, 2]
    if flat.ndim == 2:
        fx, fy, fz = fx[:, None], fy[:, None], fz[:, None]

    def corner(a, b, c):
        return flat[ix[a] + iy[b] + iz[c]].astype(np.float64)

    def along_z(a, b):
        front = corner(a, b, 0)
        return front + fz * (corner(a, b, 1) - front)

    def along_y(a):
        front = along_z(a, 0)
        return front + fy * (along_z(a, 1) - front)

    with np.errstate(invalid="ignore"):  # inf − inf in a stencil: NaN, a void sample
        low = along_y(0)
        result = low + fx * (along_y(1) - low)
    if data.dtype.kind == "f":
        result = np.where(np.isfinite(result), result, np.nan)
    return result


def central_difference_gradient(data, dtype=np.float64):
    """Index-space gradient (nx, ny, nz, 3) of a grid by central differences, clamp-to-edge at the borders,
    computed in ``dtype`` (float64; core.prepare's gradient grid: float32).

    g_i = (f[i+1] − f[i−1]) / 2 with f[−1] = f[0] and f[n] = f[n−1] (so an axis of length 1 has g = 0).
    Non-finite voxels spread NaN to their neighbours' gradients.
    """
    values = finite_or_nan(data).astype(dtype, copy=False)
    gradient = np.empty(values.shape + (3,), dtype=dtype)
    for axis in range(3):
        padded = np.concatenate([np.take(values, [0], axis=axis), values, np.take(values, [-1], axis=axis)], axis=axis)
        upper = np.take(padded, np.arange(2, padded.shape[axis]), axis=axis)
        lower = np.take(padded, np.arange(0, padded.shape[axis] - 2), axis=axis)
        with np.errstate(invalid="ignore"):  # inf − inf: NaN, no normal there
            gradient[..., axis] = 0.5 * (upper - lower)
    return gradient


def nearest_voxel(data, points):
    """The value of the voxel nearest each index-space point of ``points`` (N, 3) in ``data`` (nx, ny, nz) or
    (nx, ny, nz, C): float64 (N,) or (N, C), NaN where that voxel is not finite. Clamp-to-edge, and the trilinear
    stencil's choice (lower corner, then the upper one from a fraction of ½ on), as the engine's Grid.nearest."""
    shape = np.array(data.shape[:3])
    points = np.clip(points, 0.0, shape - 1)
    lower = np.minimum(np.floor(points).astype(np.intp), np.maximum(shape - 2, 0))
    index = np.minimum(lower + (points - lower >= 0.5), shape - 1)
    flat = data.reshape((-1,) + data.shape[3:])
    return finite_or_nan(flat[index[:, 0] * shape[1] * shape[2] + index[:, 1] * shape[2] + index[:, 2]])


class GridField:
    """A voxel grid as a continuous field: trilinear values and interpolated central-difference gradients.

    ``data`` is (nx, ny, nz), or (nx, ny, nz, C) for C channels sampled together (pre-classified
    grids); ``shape`` is the spatial (nx, ny, nz). Gradients exist for scalar grids only. ``nearest``: each
    sample is the value of the voxel it lies nearest (label maps, core.labels); gradients stay trilinear, so that
    a label's surface shades smoothly (as the engine's Grid.nearest).
    """

    def __init__(self, data, nearest=False):
        data = np.asarray(data)
        if data.ndim not in (3, 4):
            raise ValueError(f"a volume grid must be 3D (nx, ny, nz) or (nx, ny, nz, C), found shape {data.shape}")
        if data.dtype.kind not in "fiub":
            raise ValueError(f"a volume grid must hold numbers, found dtype {data.dtype}")
        self.data = np.ascontiguousarray(data)
        self.shape = tuple(data.shape[:3])
        self._gradient = None
        self._sample = nearest_voxel if nearest else trilinear

    def sample(self, points):
        """Values at index-space ``points`` (N, 3): float64 (N,) or (N, C), NaN where void."""
        return self._sample(self.data, points)

    def gradient(self, points):
        """Index-space gradient (value per index unit) at ``points`` (N, 3), (N, 3)."""
        if self.data.ndim != 3:
            raise ValueError("gradients exist for scalar grids only")
        if self._gradient is None:
            self._gradient = central_difference_gradient(self.data)
        return trilinear(self._gradient, points)


class AnalyticField:
    """A continuous field given by a function of index-space points, over a box of ``shape`` voxel cells.

    ``function(points (N, 3)) -> values (N,)``. Used for ground truths that are not limited by a
    grid's resolution. Gradients are central differences of the function one index unit apart,
    the same stencil a grid uses.
    """

    def __init__(self, function: Callable, shape):
        self.function = function
        self.shape = tuple(int(n) for n in shape)

    def sample(self, points):
        return finite_or_nan(self.function(np.asarray(points, dtype=np.float64)))

    def gradient(self, points):
        points = np.asarray(points, dtype=np.float64)
        gradient = np.empty_like(points)
        for axis in range(3):
            offset = np.zeros(3)
            offset[axis] = 1.0
            gradient[:, axis] = 0.5 * (self.sample(points + offset) - self.sample(points - offset))
        return gradient


# -- clipping ---------------------------------------------------------------------------------------


@dataclass
class Rays:
    """Rays clipped to a volume: index-space origins/directions and the kept interval of t.

    ``ids`` index the caller's flat ray list; only rays with t_exit > t_enter are kept.
    ``directions_world`` are the unit scene-space directions (for shading).
    """

    ids: np.ndarray
    origins_index: np.ndarray
    directions_index: np.ndarray
    directions_world: np.ndarray
    t_enter: np.ndarray
    t_exit: np.ndarray

    def __len__(self):
        return len(self.ids)

    def points(self, rows, t):
        """Index-space points of rays ``rows`` (sorted, unique) at distances ``t``."""
        if len(rows) == len(self.ids):  # then rows is every ray, in order: no gather
            return self.origins_index + t[:, None] * self.directions_index
        return np.take(self.origins_index, rows, axis=0) + t[:, None] * np.take(self.directions_index, rows, axis=0)


def box_interval(origins, directions, lower, upper):
    """Slab test: (t_near, t_far) of rays against the box [lower, upper] (closed); empty when t_near > t_far."""
    t_near = np.full(len(origins), -np.inf)
    t_far = np.full(len(origins), np.inf)
    for axis in range(3):
        o, d = origins[:, axis], directions[:, axis]
        parallel = d == 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t_a = (lower[axis] - o) / d
            t_b = (upper[axis] - o) / d
        inside = (o >= lower[axis]) & (o <= upper[axis])
        near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t_a, t_b))
        far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t_a, t_b))
        t_near = np.maximum(t_near, near)
        t_far = np.minimum(t_far, far)
    return t_near, t_far


def plane_interval(origins, directions, point, normal, t_near, t_far):
    """Narrow (t_near, t_far) to the part of each ray on the kept side ``dot(x − point, normal) ≥ 0``."""
    side = (origins - point) @ normal
    rate = directions @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = -side / rate
    t_near = np.where(rate > 0, np.maximum(t_near, crossing), t_near)
    t_far = np.where(rate < 0, np.minimum(t_far, crossing), t_far)
    outside = (rate == 0) & (side < 0)
    return t_near, np.where(outside, -np.inf, t_far)


def clip_rays(origins, directions, t_max, index_to_world, shape, planes=()):
    """Clip scene-space rays (N, 3) to the cell box of a grid of ``shape``, to [0, t_max] and to ``planes``.

    ``planes`` is a sequence of (point, unit normal) in scene space. Returns :class:`Rays`.
    """
    world_to_index = np.linalg.inv(index_to_world)
    origins_index = origins @ world_to_index[:3, :3].T + world_to_index[:3, 3]
    directions_index = directions @ world_to_index[:3, :3].T
    upper = np.asarray(shape, dtype=np.float64) - 0.5
    t_near, t_far = box_interval(origins_index, directions_index, np.full(3, -0.5), upper)
    t_near = np.maximum(t_near, 0.0)
    t_far = np.minimum(t_far, t_max)
    for point, normal in planes:
        t_near, t_far = plane_interval(origins, directions, point, normal, t_near, t_far)
    keep = np.nonzero(t_far > t_near)[0]
    return Rays(keep, origins_index[keep], directions_index[keep], directions[keep], t_near[keep], t_far[keep])


# -- macrocells -------------------------------------------------------------------------------------


class Macrocells:
    """Min/max of the voxels that can influence samples inside each macrocell of ``size`` voxels.

    Macrocell m along an axis spans index m·size − 0.5 … (m + 1)·size − 0.5; a trilinear sample
    there reads voxels m·size − 1 … (m + 1)·size (clamped), whose finite min/max are kept.
    A macrocell with no finite voxel has min = +inf, max = −inf. ``minimum``/``maximum`` are flat,
    indexed by :meth:`ids`.
    """

    def __init__(self, data, size=8):
        size = int(size)
        if size < 1:
            raise ValueError(f"macrocell size must be >= 1 voxel, found {size}")
        self.size = size
        values = finite_or_nan(data)
        self.counts = tuple(-(-n // size) for n in values.shape)
        low, high = values, values
        for axis, count in enumerate(self.counts):
            low = self._reduce(low, axis, count, np.fmin)
            high = self._reduce(high, axis, count, np.fmax)
        self.minimum = np.where(np.isnan(low), np.inf, low).ravel()
        self.maximum = np.where(np.isnan(high), -np.inf, high).ravel()

    def _reduce(self, values, axis, count, reducer):
        n = values.shape[axis]
        pad = [(0, 0)] * 3
        pad[axis] = (1, count * self.size + 1 - n)
        padded = np.pad(values, pad, mode="edge")
        result = None
        for offset in range(self.size + 2):
            window = np.take(padded, np.arange(offset, offset + count * self.size, self.size), axis=axis)
            result = window if result is None else reducer(result, window)
        return result

    def ids(self, points):
        """Flat macrocell index of index-space ``points`` (N, 3)."""
        cell = np.floor((points + 0.5) / self.size).astype(np.intp)
        cell = np.clip(cell, 0, np.array(self.counts) - 1)
        return np.ravel_multi_index(cell.T, self.counts)

    def exit_distance(self, origins, directions, ids):
        """t at which rays (index-space origins/directions) leave the macrocells ``ids``."""
        cell = np.array(np.unravel_index(ids, self.counts)).T
        lower = cell * self.size - 0.5
        upper = lower + self.size
        t_far = np.full(len(ids), np.inf)
        for axis in range(3):
            d = directions[:, axis]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(d > 0, (upper[:, axis] - origins[:, axis]) / d, (lower[:, axis] - origins[:, axis]) / d)
            t_far = np.minimum(t_far, np.where(d == 0, np.inf, t))
        return t_far


# -- the walk ---------------------------------------------------------------------------------------


@dataclass
class Samples:
    """One step of many rays: the segment [t_front, t_back] of rays ``rows`` and its samples.

    ``points``/``values`` are at the segment midpoint (MIDPOINT) or its back end (ENDS);
    ``values_front`` is the value at the front end (ENDS only, else None).
    """

    rows: np.ndarray
    t_front: np.ndarray
    t_back: np.ndarray
    points: np.ndarray
    values: np.ndarray
    values_front: Optional[np.ndarray] = None

    @property
    def lengths(self):
        return self.t_back - self.t_front


def _segment_front(k, t_enter, phase, step):
    return np.where(k == 0, t_enter, t_enter + (k - 1 + phase) * step)


def walk(rays, field, step, visit, placement=MIDPOINT, phase=None, macrocells=None, skip=None):
    """March every ray of ``rays`` in steps of ``step`` (scene units), calling ``visit(Samples)`` per step.

    All active rays advance together, one segment per iteration. ``visit`` returns None or a
    boolean array over ``Samples.rows``: True stops that ray (early termination, a hit).
    ``phase`` (per ray, in (0, 1]) is the first segment's length in steps (1 when None).
    With ``macrocells`` and ``skip(rows, macrocell_ids) -> bool``, rays jump over macrocells
    that ``skip`` declares empty (see the module docstring). Returns the number of samples taken.
    """
    count = len(rays)
    if count == 0:
        return 0
    phase = np.ones(count) if phase is None else np.asarray(phase, dtype=np.float64)
    t_enter, t_exit = rays.t_enter, rays.t_exit
    beyond_first = (t_exit - t_enter) / step - phase
    segments = 1 + np.maximum(np.ceil(beyond_first - STEP_TOLERANCE), 0).astype(np.int64)
    k = np.zeros(count, dtype=np.int64)
    front_values = None
    samples_taken = 0
    if placement == ENDS:
        front_values = field.sample(rays.points(np.arange(count), t_enter))
        samples_taken += count
    alive = np.ones(count, dtype=bool)
    while True:
        active = np.nonzero(alive)[0]
        if active.size == 0:
            break
        ka = k[active]
        t_front = _segment_front(ka, t_enter[active], phase[active], step)
        t_back = np.minimum(_segment_front(ka + 1, t_enter[active], phase[active], step), t_exit[active])
        t_sample = 0.5 * (t_front + t_back) if placement == MIDPOINT else t_back
        if skip is not None:
            t_probe = t_sample if placement == MIDPOINT else t_front
            ids = macrocells.ids(rays.points(active, t_probe))
            skipping = np.asarray(skip(active, ids), dtype=bool)
            if np.any(skipping):
                rows = active[skipping]
                t_leave = macrocells.exit_distance(rays.origins_index[rows], rays.directions_index[rows], ids[skipping])
                steps_to_leave = (t_leave - t_enter[rows]) / step - phase[rows]
                if placement == MIDPOINT:
                    # first j >= 1 whose (untruncated) midpoint t_enter + (j − 0.5 + u)·Δ is past the exit
                    target = np.ceil(steps_to_leave + 0.5 - STEP_TOLERANCE).astype(np.int64)
                    target = np.maximum(target, k[rows] + 1)
                else:
                    # first j whose back end t_enter + (j + u)·Δ is past the exit; no jump if that is j = k
                    target = np.floor(steps_to_leave - STEP_TOLERANCE).astype(np.int64) + 1
                    moved = target > k[rows]
                    skipping[np.nonzero(skipping)[0][~moved]] = False
                    rows, target = rows[moved], target[moved]
                k[rows] = target
                alive[rows] = target < segments[rows]
                if placement == ENDS:
                    landed = rows[alive[rows]]
                    t_new = _segment_front(k[landed], t_enter[landed], phase[landed], step)
                    front_values[landed] = field.sample(rays.points(landed, t_new))
                    samples_taken += len(landed)
                keep = ~skipping
                active, t_front, t_back, t_sample = active[keep], t_front[keep], t_back[keep], t_sample[keep]
                if active.size == 0:
                    continue
        points = rays.points(active, t_sample)
        values = field.sample(points)
        samples_taken += len(active)
        batch = Samples(active, t_front, t_back, points, values, None if front_values is None else front_values[active])
        stop = visit(batch)
        if front_values is not None:
            front_values[active] = values
        k[active] += 1
        finished = k[active] >= segments[active]
        if stop is not None:
            finished |= stop
        alive[active[finished]] = False
    return samples_taken
