"""The engine's other two ways through a structured grid (core.modes.METHODS): shear-warp and splatting.

Both work in the object-aligned frame of engine/methods.py: the grid is permuted so that its slices across the
principal axis (the index axis most along the view) are ``volume[k]`` (nc, na, nb), and an *intermediate image*
lies on the base slice's voxel lattice. Slice k meets the ray of intermediate pixel (u, v) at slice coordinates
(scale[k]·u + shift[k, 0], scale[k]·v + shift[k, 1]): a constant translation per slice for an orthographic camera
(the shear), a scale and a translation for a perspective one. Every intermediate pixel is independent of the
others, so rows of the intermediate image are the parallel work items; engine/methods.py warps the finished
intermediate image to the camera's pixels (:func:`warp`).

    shear_warp  each slice resampled bilinearly at the sheared lattice, post-classified and composited front to
                back; per cell row the span of cells the transfer function can make visible (the run-length
                skipping of Lacroute & Levoy, as spans), and pixels that are opaque are skipped.
    splat       each visible voxel pre-classified and thrown as a Gaussian footprint (a footprint table) into a
                sheet buffer, one sheet per slice, and the sheet composited into the intermediate image before the
                next (Westover's sheet buffers, which keep one slice's footprints from bleeding through another's).

out[u, v] holds (r, g, b, transmittance) for the optical modes and (value, covered, 0, 0) for MIP/MINIP.
"""

import math

import numpy as np
from numba import njit, prange

from .layout import _JIT, M_EA, M_EMISSION, M_MINIP, M_MIP, M_XRAY
from .sampling import _lut1, _lut_pos, _lut_rgb

BAND = 8
"""Intermediate rows per splatting work item (each owns its rows of the sheet buffer)."""


@njit(inline="always", **_JIT)
def _cut(planes, a, b, c):
    """True when (a, b, c) lies on the removed side of a cutting plane (rows a, b, c, d: kept where ≥ 0)."""
    for p in range(planes.shape[0]):
        if planes[p, 0] * a + planes[p, 1] * b + planes[p, 2] * c + planes[p, 3] < 0.0:
            return True
    return False


@njit(inline="always", **_JIT)
def _start(row, mode):
    for v in range(row.shape[0]):
        if mode == M_MIP:
            row[v, 0] = -np.inf
        elif mode == M_MINIP:
            row[v, 0] = np.inf
        else:
            row[v, 0] = 0.0
        row[v, 1] = 0.0
        row[v, 2] = 0.0
        row[v, 3] = 1.0


@njit(inline="always", **_JIT)
def _segment(pixel, mode, r, g, b, tau):
    """Composite one segment of optical depth tau and colour (r, g, b) behind what the pixel holds."""
    if mode == M_EMISSION:
        pixel[0] += r * tau
        pixel[1] += g * tau
        pixel[2] += b * tau
        pixel[3] *= math.exp(-tau)
    elif mode == M_EA:
        weight = pixel[3] * -math.expm1(-tau)
        pixel[0] += r * weight
        pixel[1] += g * weight
        pixel[2] += b * weight
        pixel[3] *= math.exp(-tau)
    else:  # M_XRAY
        pixel[3] *= math.exp(-tau)


@njit(inline="always", **_JIT)
def _extremum(pixel, mode, value):
    if mode == M_MIP:
        pixel[0] = max(pixel[0], value)
    else:
        pixel[0] = min(pixel[0], value)
    pixel[1] = 1.0


@njit(parallel=True, **_JIT)
def shear_warp(volume, slices, scale, shift, spans, steps, planes, mode, lo, lut_scale, color, sigma, t_stop, out):
    """Composite the slices ``slices`` (front to back) into ``out`` (nu, nv, 4); returns the samples per row.

    spans (nc, na − 1, 2): the b range of the cells of cell row a0 (between voxel rows a0 and a0 + 1) whose values
    can be visible, lo > hi for none; steps (nu, nv) the scene length of one slice along each pixel's ray; planes
    (p, 4) in (a, b, c) index coordinates; t_stop: a pixel whose transmittance falls below it is finished."""
    nc, na, nb = volume.shape
    nu, nv = out.shape[0], out.shape[1]
    n = sigma.shape[0]
    projection = mode == M_MIP or mode == M_MINIP
    samples = np.zeros(nu, dtype=np.int64)
    for u in prange(nu):
        row = out[u]
        _start(row, mode)
        alive = nv
        count = 0
        for kk in range(slices.shape[0]):
            if alive == 0:
                break
            k = slices[kk]
            s = scale[k]
            a = s * u + shift[k, 0]
            if a < -0.5 or a > na - 0.5:
                continue
            ac = min(max(a, 0.0), na - 1.0)
            a0 = min(int(ac), na - 2)
            fa = ac - a0
            b_lo, b_hi = spans[k, a0, 0], spans[k, a0, 1]
            if b_lo > b_hi:
                continue
            v_lo = max(int(math.ceil((b_lo - shift[k, 1]) / s)), 0)
            v_hi = min(int(math.floor((b_hi - shift[k, 1]) / s)), nv - 1)
            p0, p1 = volume[k, a0], volume[k, a0 + 1]
            for v in range(v_lo, v_hi + 1):
                pixel = row[v]
                if pixel[3] < t_stop:
                    continue
                bb = s * v + shift[k, 1]
                bc = min(max(bb, 0.0), nb - 1.0)
                b0 = min(int(bc), nb - 2)
                fb = bc - b0
                low = p0[b0] + fb * (p0[b0 + 1] - p0[b0])
                high = p1[b0] + fb * (p1[b0 + 1] - p1[b0])
                value = low + fa * (high - low)
                if value != value:
                    continue  # a void (NaN) voxel in the stencil
                if planes.shape[0] > 0 and _cut(planes, a, bb, k):
                    continue
                count += 1
                if projection:
                    _extremum(pixel, mode, value)
                    continue
                i, f = _lut_pos(value, lo, lut_scale, n)
                tau = _lut1(sigma, i, f) * steps[u, v]
                if tau <= 0.0:
                    continue
                r, g, b = _lut_rgb(color, i, f)
                _segment(pixel, mode, r, g, b, tau)
                if pixel[3] < t_stop:
                    alive -= 1
        samples[u] = count
    return samples


@njit(inline="always", **_JIT)
def _footprint(table, table_scale, distance):
    """The footprint table's weight at ``distance`` voxels from a voxel's centre (0 past its radius)."""
    x = distance * table_scale
    i = int(x)
    if i >= table.shape[0] - 1:
        return 0.0
    return table[i] + (x - i) * (table[i + 1] - table[i])


@njit(parallel=True, **_JIT)
def splat(
    volume, slices, scale, shift, spans, steps, planes, mode, lo, lut_scale, color, sigma, t_stop, table, radius, out
):
    """Splat the slices ``slices`` (front to back) into ``out`` (nu, nv, 4), one sheet buffer per slice; returns
    the voxels looked at per band of BAND rows (a voxel is looked at by every band its footprint reaches).

    spans (nc, na, 2): the b range of the voxels of row a that can be visible (pre-classified: σ > 0 at the voxel's
    value; every finite voxel for MIP/MINIP); table: the Gaussian footprint's weight against distance in voxels,
    ``table.shape[0] - 1`` entries over ``radius`` voxels. A voxel's weights over the pixels it reaches are
    normalised to sum 1 (each voxel gives all its extinction), and MIP/MINIP take each sheet's footprint-weighted
    mean value."""
    nc, na, nb = volume.shape
    nu, nv = out.shape[0], out.shape[1]
    n = sigma.shape[0]
    table_scale = (table.shape[0] - 1) / radius
    projection = mode == M_MIP or mode == M_MINIP
    bands = (nu + BAND - 1) // BAND
    samples = np.zeros(bands, dtype=np.int64)
    for band in prange(bands):
        u0 = band * BAND
        u1 = min(u0 + BAND, nu)
        sheet = np.zeros((u1 - u0, nv, 4), dtype=np.float32)  # Σwσ, Σwσr, Σwσg, Σwσb (MIP: Σw, Σwv)
        for u in range(u0, u1):
            _start(out[u], mode)
        count = 0
        taps = int(2.0 * radius / scale.min()) + 3
        weights_u = np.empty(taps, dtype=np.float64)
        weights_v = np.empty(taps, dtype=np.float64)
        for kk in range(slices.shape[0]):
            k = slices[kk]
            s = scale[k]
            reach = radius / s  # the footprint's radius in intermediate pixels
            touched = False
            a_first = max(int(math.ceil(s * (u0 - reach) + shift[k, 0])), 0)
            a_last = min(int(math.floor(s * (u1 - 1 + reach) + shift[k, 0])), na - 1)
            for a in range(a_first, a_last + 1):
                b_lo, b_hi = int(spans[k, a, 0]), int(spans[k, a, 1])
                if b_lo > b_hi:
                    continue
                uc = (a - shift[k, 0]) / s
                ua = max(int(math.ceil(uc - reach)), u0)
                ub = min(int(math.floor(uc + reach)), u1 - 1)
                if ua > ub:
                    continue
                for b in range(b_lo, b_hi + 1):
                    value = volume[k, a, b]
                    count += 1  # (voxels looked at: what the spans save)
                    if value != value:
                        continue
                    if planes.shape[0] > 0 and _cut(planes, a, b, k):
                        continue
                    if projection:
                        strength, r, g, bl = 1.0, value, 0.0, 0.0
                    else:
                        i, f = _lut_pos(value, lo, lut_scale, n)
                        strength = _lut1(sigma, i, f)
                        if strength <= 0.0:
                            continue
                        r, g, bl = _lut_rgb(color, i, f)
                    vc = (b - shift[k, 1]) / s
                    va = max(int(math.ceil(vc - reach)), 0)
                    vb = min(int(math.floor(vc + reach)), nv - 1)
                    if va > vb:
                        continue
                    # the footprint over the whole reach, normalised to 1, even where the band shows part of it
                    total_u = 0.0
                    for uu in range(int(math.ceil(uc - reach)), int(math.floor(uc + reach)) + 1):
                        w = _footprint(table, table_scale, abs(uu - uc) * s)
                        total_u += w
                        if ua <= uu <= ub:
                            weights_u[uu - ua] = w
                    total_v = 0.0
                    for vv in range(va, vb + 1):
                        w = _footprint(table, table_scale, abs(vv - vc) * s)
                        weights_v[vv - va] = w
                        total_v += w
                    for vv in range(int(math.ceil(vc - reach)), va):
                        total_v += _footprint(table, table_scale, abs(vv - vc) * s)
                    for vv in range(vb + 1, int(math.floor(vc + reach)) + 1):
                        total_v += _footprint(table, table_scale, abs(vv - vc) * s)
                    if total_u <= 0.0 or total_v <= 0.0:
                        continue
                    norm = 1.0 / (total_u * total_v)
                    touched = True
                    for uu in range(ua, ub + 1):
                        wu = weights_u[uu - ua] * norm
                        if wu == 0.0:
                            continue
                        for vv in range(va, vb + 1):
                            w = wu * weights_v[vv - va]
                            cell = sheet[uu - u0, vv]
                            cell[0] += w * strength
                            cell[1] += w * strength * r
                            cell[2] += w * strength * g
                            cell[3] += w * strength * bl
            if not touched:
                continue
            for uu in range(u0, u1):  # composite the sheet behind what the rows hold, and clear it
                for vv in range(nv):
                    cell = sheet[uu - u0, vv]
                    weight = cell[0]
                    if weight <= 0.0:
                        continue
                    pixel = out[uu, vv]
                    if projection:
                        _extremum(pixel, mode, cell[1] / weight)
                    elif pixel[3] >= t_stop:
                        r, g, bl = cell[1] / weight, cell[2] / weight, cell[3] / weight
                        _segment(pixel, mode, r, g, bl, weight * steps[uu, vv])
                    cell[0] = 0.0
                    cell[1] = 0.0
                    cell[2] = 0.0
                    cell[3] = 0.0
        samples[band] = count
    return samples


@njit(parallel=True, **_JIT)
def warp(inter, pu, pv, hits, mode, lo, lut_scale, color, background, image, alpha):
    """The camera's pixels from the intermediate image by bilinear interpolation at intermediate coordinates
    (pu, pv) (NaN: the ray misses the base slice). image (P, 3), alpha (P,) flat. MIP/MINIP show the transfer
    function's colour where the ray meets the volume's box (hits), at the covered corners' weighted value."""
    nu, nv = inter.shape[0], inter.shape[1]
    n = color.shape[0]
    projection = mode == M_MIP or mode == M_MINIP
    for p in prange(pu.shape[0]):
        u, v = pu[p], pv[p]
        inside = u >= 0.0 and v >= 0.0 and u <= nu - 1.0 and v <= nv - 1.0  # (False for NaN)
        if not inside:
            alpha[p] = 0.0
            for c in range(3):
                image[p, c] = 1.0 if mode == M_XRAY else background[c]
            continue
        u0 = min(int(u), max(nu - 2, 0))
        v0 = min(int(v), max(nv - 2, 0))
        u1, v1 = min(u0 + 1, nu - 1), min(v0 + 1, nv - 1)
        fu, fv = u - u0, v - v0
        w00, w01 = (1 - fu) * (1 - fv), (1 - fu) * fv
        w10, w11 = fu * (1 - fv), fu * fv
        if projection:
            covered = w00 * inter[u0, v0, 1] + w01 * inter[u0, v1, 1] + w10 * inter[u1, v0, 1] + w11 * inter[u1, v1, 1]
            if hits[p] == 0 or covered <= 0.0:
                alpha[p] = 0.0
                for c in range(3):
                    image[p, c] = background[c]
                continue
            total = 0.0
            for uu, vv, w in ((u0, v0, w00), (u0, v1, w01), (u1, v0, w10), (u1, v1, w11)):
                if inter[uu, vv, 1] > 0.0:
                    total += w * inter[uu, vv, 0]
            i, f = _lut_pos(total / covered, lo, lut_scale, n)
            r, g, b = _lut_rgb(color, i, f)
            image[p, 0], image[p, 1], image[p, 2] = r, g, b
            alpha[p] = 1.0
            continue
        t = w00 * inter[u0, v0, 3] + w01 * inter[u0, v1, 3] + w10 * inter[u1, v0, 3] + w11 * inter[u1, v1, 3]
        alpha[p] = 1.0 - t
        for c in range(3):
            if mode == M_XRAY:
                image[p, c] = t
            else:
                premultiplied = (
                    w00 * inter[u0, v0, c] + w01 * inter[u0, v1, c] + w10 * inter[u1, v0, c] + w11 * inter[u1, v1, c]
                )
                image[p, c] = premultiplied + (background[c] if mode == M_EMISSION else t * background[c])
