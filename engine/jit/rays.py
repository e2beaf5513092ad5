"""Ray geometry: camera rays, clipping to the box, the camera range and the cutting planes, the per-pixel phase, and
the macrocell DDA (a :class:`Dda` state: start, next, exit, inside) and the exit of a box of cells."""

import math

from numba import njit

from .layout import *  # noqa: F403  (the kernel's constants and records)

# -- ray geometry -------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _linear(m, stride, x, y, z):
    """M·(x, y, z) for the 3×3 part of a row-major matrix of ``stride`` columns (3: a rotation, 4: rows 0..2 of a
    4×4)."""
    return (
        m[0] * x + m[1] * y + m[2] * z,
        m[stride] * x + m[stride + 1] * y + m[stride + 2] * z,
        m[2 * stride] * x + m[2 * stride + 1] * y + m[2 * stride + 2] * z,
    )


@njit(inline="always", **_JIT)
def _affine(m, x, y, z):
    """M·(x, y, z, 1) for rows 0..2 of a row-major 4×4 matrix."""
    px, py, pz = _linear(m, 4, x, y, z)
    return px + m[3], py + m[7], pz + m[11]


@njit(inline="always", **_JIT)
def _camera_ray(view, row, col):
    """Scene-space origin, unit direction and clip length of pixel (row, col), as core.camera.Camera.rays()."""
    size = view.pixel_size
    fit = view.fit_px
    x = (col + 0.5 - 0.5 * view.width + view.shift_x * fit) * size
    y = (0.5 * view.height - (row + 0.5) + view.shift_y * fit) * size
    cs = view.clip_start
    span = view.clip_end - cs
    if view.perspective != 0:
        norm = math.sqrt(x * x + y * y + 1.0)
        ocx, ocy, ocz = x * cs, y * cs, -cs
        dcx, dcy, dcz = x / norm, y / norm, -1.0 / norm
        t_max = span * norm
    else:
        ocx, ocy, ocz = x, y, -cs
        dcx, dcy, dcz = 0.0, 0.0, -1.0
        t_max = span
    ox, oy, oz = _linear(view.rotation, 3, ocx, ocy, ocz)
    loc = view.location
    dx, dy, dz = _linear(view.rotation, 3, dcx, dcy, dcz)
    return ox + loc[0], oy + loc[1], oz + loc[2], dx, dy, dz, t_max


@njit(inline="always", **_JIT)
def _slab(o, d, lo, hi, t_near, t_far):
    """One axis of the slab test (core.march.box_interval)."""
    if d == 0.0:
        if o >= lo and o <= hi:
            return t_near, t_far
        return math.inf, -math.inf
    ta = (lo - o) / d
    tb = (hi - o) / d
    return max(t_near, min(ta, tb)), min(t_far, max(ta, tb))


@njit(inline="always", **_JIT)
def _clip(view, planes, grid, ox, oy, oz, dx, dy, dz, t_max, u):
    """The :class:`Ray` of scene-space origin o and unit direction d, clipped to the box, [0, t_max] and the
    cutting planes (t1 <= t0: missed), as core.march.clip_rays; u is its jitter."""
    nx = grid.ax.shape[0] - 3
    ny = grid.ay.shape[0] - 3
    nz = grid.az.shape[0] - 3
    oix, oiy, oiz = _affine(view.world_to_index, ox, oy, oz)
    dix, diy, diz = _linear(view.world_to_index, 4, dx, dy, dz)
    t0, t1 = -math.inf, math.inf
    t0, t1 = _slab(oix, dix, -0.5, nx - 0.5, t0, t1)
    t0, t1 = _slab(oiy, diy, -0.5, ny - 0.5, t0, t1)
    t0, t1 = _slab(oiz, diz, -0.5, nz - 0.5, t0, t1)
    t0 = max(t0, 0.0)
    t1 = min(t1, t_max)
    for p in range(planes.shape[0]):
        side = (
            (ox - planes[p, 0]) * planes[p, 3] + (oy - planes[p, 1]) * planes[p, 4] + (oz - planes[p, 2]) * planes[p, 5]
        )
        rate = dx * planes[p, 3] + dy * planes[p, 4] + dz * planes[p, 5]
        if rate > 0.0:
            t0 = max(t0, -side / rate)
        elif rate < 0.0:
            t1 = min(t1, -side / rate)
        elif side < 0.0:
            t1 = -math.inf
    rix = 1.0 / dix if dix != 0.0 else 0.0
    riy = 1.0 / diy if diy != 0.0 else 0.0
    riz = 1.0 / diz if diz != 0.0 else 0.0
    return Ray(oix, oiy, oiz, dix, diy, diz, rix, riy, riz, dx, dy, dz, t0, t1, u)


@njit(inline="always", **_JIT)
def _phase(seed, pixel):
    """Deterministic jitter u ∈ (0, 1] of a pixel (a 32-bit integer hash of its index and the seed)."""
    h = (pixel * 747796405 + 2891336453 + seed * 277803737) & 0xFFFFFFFF
    h = ((h >> ((h >> 28) + 4)) ^ h) * 277803737 & 0xFFFFFFFF
    h = ((h >> 22) ^ h) & 0xFFFFFFFF
    return ((h >> 8) + 1) / 16777216.0


@njit(inline="always", **_JIT)
def _box_exit(o, d, r, lo, hi, t):
    """min(t, the ray's exit of [lo, hi] on one axis); r = 1/d (unused where d = 0)."""
    if d > 0.0:
        return min(t, (hi - o) * r)
    if d < 0.0:
        return min(t, (lo - o) * r)
    return t


@njit(inline="always", **_JIT)
def _cell_exit(ray, cells, cx, cy, cz, reach):
    """t at which the ray leaves the box of macrocells within ``reach`` cells of (cx, cy, cz).

    Macrocell (cx, cy, cz) spans index c·s − 0.5 … (c + 1)·s − 0.5 per axis (s = sx, sy, sz voxels);
    reach 0 is the cell itself (core.march.Macrocells.exit_distance), reach r the (2r + 1)³ cells
    around it.
    """
    sx, sy, sz = cells.sx, cells.sy, cells.sz
    t = math.inf
    t = _box_exit(ray.ox, ray.dx, ray.rx, (cx - reach) * sx - 0.5, (cx + reach + 1) * sx - 0.5, t)
    t = _box_exit(ray.oy, ray.dy, ray.ry, (cy - reach) * sy - 0.5, (cy + reach + 1) * sy - 0.5, t)
    t = _box_exit(ray.oz, ray.dz, ray.rz, (cz - reach) * sz - 0.5, (cz + reach + 1) * sz - 0.5, t)
    return t


# -- the macrocell DDA -------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _dda_start(ray, cells, t):
    """The :class:`Dda` of the macrocell that holds the ray's point at t (clamped to the grid)."""
    sx, sy, sz = cells.sx, cells.sy, cells.sz
    ccx, ccy, ccz = cells.minimum.shape
    cx = min(max(int(math.floor((ray.ox + t * ray.dx + 0.5) / sx)), 0), ccx - 1)
    cy = min(max(int(math.floor((ray.oy + t * ray.dy + 0.5) / sy)), 0), ccy - 1)
    cz = min(max(int(math.floor((ray.oz + t * ray.dz + 0.5) / sz)), 0), ccz - 1)
    return Dda(
        cx,
        cy,
        cz,
        _box_exit(ray.ox, ray.dx, ray.rx, cx * sx - 0.5, (cx + 1) * sx - 0.5, math.inf),
        _box_exit(ray.oy, ray.dy, ray.ry, cy * sy - 0.5, (cy + 1) * sy - 0.5, math.inf),
        _box_exit(ray.oz, ray.dz, ray.rz, cz * sz - 0.5, (cz + 1) * sz - 0.5, math.inf),
        1 if ray.dx > 0.0 else -1,
        1 if ray.dy > 0.0 else -1,
        1 if ray.dz > 0.0 else -1,
        sx * abs(ray.rx) if ray.dx != 0.0 else math.inf,
        sy * abs(ray.ry) if ray.dy != 0.0 else math.inf,
        sz * abs(ray.rz) if ray.dz != 0.0 else math.inf,
    )


@njit(inline="always", **_JIT)
def _dda_next(d):
    """The walk one cell on: into the next cell along the axis whose boundary comes first."""
    cx, cy, cz, tx, ty, tz = d.cx, d.cy, d.cz, d.tx, d.ty, d.tz
    if tx <= ty and tx <= tz:
        cx, tx = cx + d.step_x, tx + d.dt_x
    elif ty <= tz:
        cy, ty = cy + d.step_y, ty + d.dt_y
    else:
        cz, tz = cz + d.step_z, tz + d.dt_z
    return Dda(cx, cy, cz, tx, ty, tz, d.step_x, d.step_y, d.step_z, d.dt_x, d.dt_y, d.dt_z)


@njit(inline="always", **_JIT)
def _dda_exit(d):
    """t at which the walk leaves its cell."""
    return min(d.tx, min(d.ty, d.tz))


@njit(inline="always", **_JIT)
def _dda_inside(d, cells):
    """Whether the walk's cell is on the grid."""
    ccx, ccy, ccz = cells.minimum.shape
    return 0 <= d.cx < ccx and 0 <= d.cy < ccy and 0 <= d.cz < ccz
