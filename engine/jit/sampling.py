"""Sampling the grid: the trilinear stencil, values, central-difference gradients, the TF tables, lighting."""

import math

from numba import njit

from .layout import *  # noqa: F403  (the kernel's constants and records)

# -- sampling ---------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _corner(x, n):
    """(lower corner i, fraction f) of a position on an axis of n voxels: x clamped to 0 … n − 1, i at most n − 2
    (core.march.trilinear's stencil, so that a NaN voids the same samples)."""
    x = min(max(x, 0.0), n - 1.0)
    i = min(int(x), max(n - 2, 0))
    return i, x - i


@njit(inline="always", **_JIT)
def _stencil(grid, x, y, z):
    """(ix, iy, iz, fx, fy, fz): the lower corner and fractions of index point (x, y, z), clamp-to-edge
    (core.march.trilinear's stencil); interior points (the vast majority) skip the clamps."""
    ax, ay, az = grid.ax, grid.ay, grid.az
    if x >= 0.0 and y >= 0.0 and z >= 0.0 and x < ax.shape[0] - 4.0 and y < ay.shape[0] - 4.0 and z < az.shape[0] - 4.0:
        ix = int(x)
        iy = int(y)
        iz = int(z)
        fx, fy, fz = x - ix, y - iy, z - iz
    else:
        ix, fx = _corner(x, ax.shape[0] - 3)
        iy, fy = _corner(y, ay.shape[0] - 3)
        iz, fz = _corner(z, az.shape[0] - 3)
    return ix, iy, iz, fx, fy, fz


@njit(inline="always", **_JIT)
def _interpolate(flat, grid, st):
    """Trilinear value of ``flat`` (the grid's values, or an array laid out as them: the light pass's) on
    stencil ``st`` (:func:`_stencil`).

    ``flat`` holds a grid in bricks (see kernel.address_tables); voxel (i, j, k) sits at
    flat[ax[i + 1] + ay[j + 1] + az[k + 1]], the tables repeating the edge voxel one place beyond
    each end. NaN anywhere in the 8-voxel stencil gives NaN. Values are the stored ones (:func:`_value_at`
    adds the grid's value offset).
    """
    ax, ay, az = grid.ax, grid.ay, grid.az
    ix, iy, iz, fx, fy, fz = st
    x0 = ax[ix + 1]
    x1 = ax[ix + 2]
    y0 = ay[iy + 1]
    y1 = ay[iy + 2]
    z0 = az[iz + 1]
    z1 = az[iz + 2]
    c000 = float(flat[x0 + y0 + z0])
    c001 = float(flat[x0 + y0 + z1])
    c010 = float(flat[x0 + y1 + z0])
    c011 = float(flat[x0 + y1 + z1])
    c100 = float(flat[x1 + y0 + z0])
    c101 = float(flat[x1 + y0 + z1])
    c110 = float(flat[x1 + y1 + z0])
    c111 = float(flat[x1 + y1 + z1])
    c00 = c000 + fz * (c001 - c000)
    c01 = c010 + fz * (c011 - c010)
    c10 = c100 + fz * (c101 - c100)
    c11 = c110 + fz * (c111 - c110)
    c0 = c00 + fy * (c01 - c00)
    c1 = c10 + fy * (c11 - c10)
    return c0 + fx * (c1 - c0)


@njit(inline="always", **_JIT)
def _interpolate_row(rows, c, grid, st):
    """:func:`_interpolate` of row ``c`` of ``rows`` (C, n), each row laid out as the grid's values (a multichannel
    volume's channels: Grid.channels)."""
    ax, ay, az = grid.ax, grid.ay, grid.az
    ix, iy, iz, fx, fy, fz = st
    x0 = ax[ix + 1]
    x1 = ax[ix + 2]
    y0 = ay[iy + 1]
    y1 = ay[iy + 2]
    z0 = az[iz + 1]
    z1 = az[iz + 2]
    c00 = rows[c, x0 + y0 + z0] + fz * (rows[c, x0 + y0 + z1] - rows[c, x0 + y0 + z0])
    c01 = rows[c, x0 + y1 + z0] + fz * (rows[c, x0 + y1 + z1] - rows[c, x0 + y1 + z0])
    c10 = rows[c, x1 + y0 + z0] + fz * (rows[c, x1 + y0 + z1] - rows[c, x1 + y0 + z0])
    c11 = rows[c, x1 + y1 + z0] + fz * (rows[c, x1 + y1 + z1] - rows[c, x1 + y1 + z0])
    c0 = c00 + fy * (c01 - c00)
    c1 = c10 + fy * (c11 - c10)
    return float(c0 + fx * (c1 - c0))


@njit(inline="always", **_JIT)
def _value_at(grid, st):
    """The grid's value on stencil ``st``: the offset plus the stored trilinear value; for a grid sampled nearest
    (Grid.nearest: label maps) the value of the nearest voxel (core.march.nearest_voxel), its stencil's fractions
    rounded. Gradients stay trilinear (:func:`_gradient_at`): a label's surface shades smoothly."""
    if grid.nearest:
        ix, iy, iz, fx, fy, fz = st
        st = (ix, iy, iz, 1.0 if fx >= 0.5 else 0.0, 1.0 if fy >= 0.5 else 0.0, 1.0 if fz >= 0.5 else 0.0)
    return grid.offset + _interpolate(grid.values, grid, st)


@njit(inline="always", **_JIT)
def _label_at(grid, st):
    """The label index (Grid.labels) of the voxel nearest to stencil ``st`` (core.labelled.index_at)."""
    ix, iy, iz, fx, fy, fz = st
    x = grid.ax[ix + 1 + (1 if fx >= 0.5 else 0)]
    y = grid.ay[iy + 1 + (1 if fy >= 0.5 else 0)]
    z = grid.az[iz + 1 + (1 if fz >= 0.5 else 0)]
    return int(grid.labels[x + y + z])


@njit(inline="always", **_JIT)
def _value(grid, x, y, z):
    """The grid's trilinear value at index point (x, y, z), clamp-to-edge (core.march.trilinear)."""
    return _value_at(grid, _stencil(grid, x, y, z))


@njit(inline="always", **_JIT)
def _value_on_ray(grid, ray, t):
    """The grid's value at the ray's point at t."""
    return _value(grid, ray.ox + t * ray.dx, ray.oy + t * ray.dy, ray.oz + t * ray.dz)


@njit(inline="always", **_JIT)
def _derivative(flat, m, a0, a1, a2, b0, b1, c0, c1, fa, fb, fc):
    """Along axis a: the trilinear interpolation of the central differences (c[i + 1] − c[i − 1]) on the four lines
    through the cell (times 2), lerped along c (inner) and b (outer).

    m, a0, a1, a2 are the address-table entries of voxels i − 1 … i + 2 along a, b0/b1 and c0/c1 those of the
    cell's two voxels along the other axes; an address is the sum of one entry per axis, so one function serves
    x (b = y, c = z), y (b = x, c = z) and z (b = x, c = y).
    """
    l00 = (1.0 - fa) * (float(flat[a1 + b0 + c0]) - float(flat[m + b0 + c0])) + fa * (
        float(flat[a2 + b0 + c0]) - float(flat[a0 + b0 + c0])
    )
    l01 = (1.0 - fa) * (float(flat[a1 + b0 + c1]) - float(flat[m + b0 + c1])) + fa * (
        float(flat[a2 + b0 + c1]) - float(flat[a0 + b0 + c1])
    )
    l10 = (1.0 - fa) * (float(flat[a1 + b1 + c0]) - float(flat[m + b1 + c0])) + fa * (
        float(flat[a2 + b1 + c0]) - float(flat[a0 + b1 + c0])
    )
    l11 = (1.0 - fa) * (float(flat[a1 + b1 + c1]) - float(flat[m + b1 + c1])) + fa * (
        float(flat[a2 + b1 + c1]) - float(flat[a0 + b1 + c1])
    )
    l0 = l00 + fc * (l01 - l00)
    l1 = l10 + fc * (l11 - l10)
    return l0 + fb * (l1 - l0)


@njit(inline="always", **_JIT)
def _gradient_at(grid, st):
    """Index-space gradient of the grid on stencil ``st``: central differences of the voxels, trilinearly
    interpolated.

    Equal to core.march.GridField.gradient (clamp-to-edge differences at the borders): with the
    position clamped to 0 … n − 1 first, 0.5·(F(p + e) − F(p − e)) of the clamped trilinear field F
    is the trilinear interpolation of g[i] = (c[i + 1] − c[i − 1])/2 over the edge-extended grid,
    which the address tables provide; it reads the 32 voxels around the cell (the compiler loads each once).
    """
    flat, ax, ay, az = grid.values, grid.ax, grid.ay, grid.az
    ix, iy, iz, fx, fy, fz = st
    xm, x0, x1, x2 = ax[ix], ax[ix + 1], ax[ix + 2], ax[ix + 3]
    ym, y0, y1, y2 = ay[iy], ay[iy + 1], ay[iy + 2], ay[iy + 3]
    zm, z0, z1, z2 = az[iz], az[iz + 1], az[iz + 2], az[iz + 3]
    gx = _derivative(flat, xm, x0, x1, x2, y0, y1, z0, z1, fx, fy, fz)
    gy = _derivative(flat, ym, y0, y1, y2, x0, x1, z0, z1, fy, fx, fz)
    gz = _derivative(flat, zm, z0, z1, z2, x0, x1, y0, y1, fz, fx, fy)
    return 0.5 * gx, 0.5 * gy, 0.5 * gz


@njit(inline="always", **_JIT)
def _lut_pos(v, lo, scale, n):
    """(index, fraction) of value ``v`` in a table whose node i sits at lo + i/scale (clamped)."""
    u = (v - lo) * scale
    u = min(max(u, 0.0), n - 1.0)
    i = min(int(u), n - 2)
    return i, u - i


@njit(inline="always", **_JIT)
def _tf_pos(tables, v):
    """(index, fraction) of value ``v`` in the transfer function's tables."""
    return _lut_pos(v, tables.lo, tables.scale, tables.sigma.shape[0])


@njit(inline="always", **_JIT)
def _lut1(table, i, f):
    a = table[i]
    return a + f * (table[i + 1] - a)


@njit(inline="always", **_JIT)
def _lut_rgb(table, i, f):
    r = table[i, 0] + f * (table[i + 1, 0] - table[i, 0])
    g = table[i, 1] + f * (table[i + 1, 1] - table[i, 1])
    b = table[i, 2] + f * (table[i + 1, 2] - table[i, 2])
    return r, g, b


@njit(inline="always", **_JIT)
def _lights(shading, ray):
    """SHADED's and ISOSURFACE's :class:`Lights`: v = −w, l = the light (or v for a headlight), h = (l + v)/|l + v|."""
    vx, vy, vz = -ray.wx, -ray.wy, -ray.wz
    lx, ly, lz = vx, vy, vz
    if shading.headlight == 0:
        lx, ly, lz = shading.to_light[0], shading.to_light[1], shading.to_light[2]
    hx, hy, hz = lx + vx, ly + vy, lz + vz
    hl = math.sqrt(hx * hx + hy * hy + hz * hz)
    if hl > 0.0:
        hx, hy, hz = hx / hl, hy / hl, hz / hl
    else:
        hx, hy, hz = 0.0, 0.0, 0.0
    return Lights(lx, ly, lz, hx, hy, hz, vx, vy, vz)


@njit(inline="always", **_JIT)
def _power(base, exponent):
    """base**exponent for a whole exponent ≥ 0, by squaring (pow() costs ~40 ns)."""
    term = 1.0
    while exponent > 0:
        if exponent & 1:
            term *= base
        base *= base
        exponent >>= 1
    return term


@njit(inline="always", **_JIT)
def _gradient_magnitude(shading, grid, st):
    """|∇f| in scene units on stencil ``st``: the interpolated central differences (:func:`_gradient_at`) mapped to
    scene space (shading.gradient_to_world), as shading reads them."""
    gi, gj, gk = _gradient_at(grid, st)
    m = shading.gradient_to_world
    gx = gi * m[0] + gj * m[3] + gk * m[6]
    gy = gi * m[1] + gj * m[4] + gk * m[7]
    gz = gi * m[2] + gj * m[5] + gk * m[8]
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@njit(inline="always", **_JIT)
def _sigma_2d(tables, v, g):
    """σ of a 2D transfer function at value ``v`` and gradient magnitude ``g`` (value units per voxel): bilinear in
    Tables.opacity2d, clamped at its edges (core.transfer2d.TransferFunction2D.opacity)."""
    t = tables.opacity2d
    nv = t.shape[0]
    ng = t.shape[1]
    u = min(max((v - tables.lo2d) * tables.scale2d, 0.0), nv - 1.0)
    w = min(max(g * tables.gscale2d, 0.0), ng - 1.0)
    i = min(int(u), nv - 2)
    j = min(int(w), ng - 2)
    fu = u - i
    fw = w - j
    low = t[i, j] + fw * (t[i, j + 1] - t[i, j])
    high = t[i + 1, j] + fw * (t[i + 1, j + 1] - t[i + 1, j])
    return low + fu * (high - low)


@njit(inline="always", **_JIT)
def _lighting(shading, grid, st, lights, two_sided):
    """Blinn–Phong (factor, highlight) on stencil ``st`` (:func:`_stencil`): k_a + k_d·max(0, n·l), k_s·max(0, n·h)^p.

    n = −∇f/|∇f| (scene space) where |∇f| > ε, else 0; ``two_sided`` flips n toward the viewer v.
    """
    gi, gj, gk = _gradient_at(grid, st)
    m = shading.gradient_to_world
    gx = gi * m[0] + gj * m[3] + gk * m[6]
    gy = gi * m[1] + gj * m[4] + gk * m[7]
    gz = gi * m[2] + gj * m[5] + gk * m[8]
    mag = math.sqrt(gx * gx + gy * gy + gz * gz)
    nxw = 0.0
    nyw = 0.0
    nzw = 0.0
    if mag > shading.epsilon:
        inverse = -1.0 / mag
        nxw = gx * inverse
        nyw = gy * inverse
        nzw = gz * inverse
    if two_sided and (nxw * lights.vx + nyw * lights.vy + nzw * lights.vz) < 0.0:
        nxw = -nxw
        nyw = -nyw
        nzw = -nzw
    lambert = max(nxw * lights.lx + nyw * lights.ly + nzw * lights.lz, 0.0)
    spec = max(nxw * lights.hx + nyw * lights.hy + nzw * lights.hz, 0.0)
    highlight = 0.0
    if shading.specular != 0.0:
        if shading.shininess_int >= 0:
            term = _power(spec, shading.shininess_int)
        else:
            term = spec**shading.shininess
        highlight = shading.specular * term
    return shading.ambient + shading.diffuse * lambert, highlight
