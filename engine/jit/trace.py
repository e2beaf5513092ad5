"""The ray loop: MIP/MINIP's brightest-cell-first walk, the trace of one ray through every mode (the walk, then one
small function per event: a mode's sample, a classified segment, a crossing, the pixel's result), the parallel
entry points (run, macrocells, camera_rays)."""

import math

import numpy as np
from numba import njit, prange

from .layout import *  # noqa: F403  (the kernel's constants and records)
from .rays import _affine, _camera_ray, _cell_exit, _clip, _dda_exit, _dda_inside, _dda_next, _dda_start, _phase
from .sampling import _interpolate, _lighting, _lights, _lut_rgb, _stencil, _tf_pos, _value_at, _value_on_ray
from .segments import _channels_segment, _labelled_segment, _segment, _segment_2d

# -- MIP/MINIP's walk ------------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _sample_t(t0, t1, u, step, k):
    """t of sample k (the midpoint of segment k: [t0, t0 + u·Δ], then Δ apart, the last ending at t1)."""
    t_front = t0 if k == 0 else t0 + (k - 1 + u) * step
    t_back = min(t0 + (k + u) * step, t1)
    return 0.5 * (t_front + t_back)


@njit(inline="always", **_JIT)
def _cells_along(ray, cells, sign, scratch):
    """List the ray's macrocells in ``scratch`` as (best value, t in, t out) by a 3D DDA: the best value a cell
    can hold (max, or −min, for sign −1), the first cell from −inf and the last to +inf, so that every sample
    falls in one interval whatever the rounding at the box faces; cells with no finite voxel are left out.
    Returns how many."""
    n = 0
    t_in = -math.inf
    dda = _dda_start(ray, cells, ray.t0)
    while n < scratch.shape[0]:
        t_out = _dda_exit(dda)
        last = t_out >= ray.t1
        best = cells.maximum[dda.cx, dda.cy, dda.cz] if sign > 0 else -cells.minimum[dda.cx, dda.cy, dda.cz]
        if best > -math.inf:  # (−inf: no finite voxel, every sample void)
            scratch[n, 0] = best
            scratch[n, 1] = t_in
            scratch[n, 2] = math.inf if last else t_out
            n += 1
        if last:
            break
        dda = _dda_next(dda)
        if not _dda_inside(dda, cells):
            if n > 0:
                scratch[n - 1, 2] = math.inf  # rounding left the grid: the last cell takes the rest
            break
        t_in = t_out
    return n


@njit(inline="always", **_JIT)
def _extremum_walk(grid, cells, ray, step, nseg, sign, stop_at, scratch):
    """MIP (sign 1) or MINIP (sign −1) of one ray, brightest macrocell first: (extremum, samples, stopped).

    The ray's macrocells (:func:`_cells_along`) are taken in the order of the best value they can hold;
    each cell's samples (the same segment midpoints as the march) are taken in that order until no
    remaining cell can beat the running extremum, or it reaches ``stop_at`` (the volume's max/min; ±inf:
    no stop). The max of a set does not depend on the order it is taken in, so the result is the march's
    exactly, from fewer samples (a cell is only skipped when no value in it can change the result).
    """
    t0, t1, u = ray.t0, ray.t1, ray.u
    n = _cells_along(ray, cells, sign, scratch)
    w = -math.inf
    samples = 0
    target = sign * stop_at
    while True:
        pick = -1  # the best cell left, by a scan (a ray usually needs only its first few cells)
        best = w
        for i in range(n):
            if scratch[i, 0] > best:
                best = scratch[i, 0]
                pick = i
        if pick < 0:
            break  # no cell left can beat the running extremum
        scratch[pick, 0] = -math.inf
        t_in = scratch[pick, 1]
        t_out = scratch[pick, 2]
        k = 0
        if t_in > t0:
            k = max(int(math.floor((t_in - t0) / step - u + 0.5)) - 1, 0)
        while k < nseg:
            ts = _sample_t(t0, t1, u, step, k)
            k += 1
            if ts < t_in:
                continue
            if ts >= t_out:
                break
            v = _value_on_ray(grid, ray, ts)
            samples += 1
            if v == v and sign * v > w:
                w = sign * v
                if w >= target:
                    return sign * w, samples, True
    return sign * w, samples, False


# -- empty-space skipping --------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _leap(ray, cells, dda, walking, t):
    """Where the march stands at t among the macrocells: (dda, walking, t at which its knowledge ends, void).

    Steps the walk to the cell that holds t (usually the next one), or (re)starts it there after a leap or
    where rounding took it off the grid. leap[c] (kernel.leap_codes): 1 … 127: c and the cells within
    leap − 1 of it are empty; 128 + d: c and the cells within d − 1 of it are not; 0: c is not (no more
    known). A reach > 0 crosses the whole box of cells in one go (the walk restarts after it).
    """
    if walking:
        for _ in range(64):
            dda = _dda_next(dda)
            if dda.tx > t and dda.ty > t and dda.tz > t:
                break
        walking = dda.tx > t and dda.ty > t and dda.tz > t and _dda_inside(dda, cells)
    if not walking:
        dda = _dda_start(ray, cells, t)
        walking = True
    code = int(cells.leap[dda.cx, dda.cy, dda.cz])
    void = 0 < code < DENSE
    reach = code - 1 if void else max(code - DENSE - 1, 0)
    if reach > 0:
        return dda, False, _cell_exit(ray, cells, dda.cx, dda.cy, dda.cz, reach), void
    return dda, walking, _dda_exit(dda), void


@njit(inline="always", **_JIT)
def _first_after(ray, step, t_exit, k, ends):
    """The first segment (ENDS: whose front) or sample (MIDPOINT) at or beyond t_exit, at least k + 1 for
    MIDPOINT."""
    to_leave = (t_exit - ray.t0) * (1.0 / step) - ray.u
    if ends:
        return int(math.floor(to_leave - _STEP_TOL)) + 1
    return max(int(math.ceil(to_leave + 0.5 - _STEP_TOL)), k + 1)


# -- one event each --------------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _crossing(grid, ray, iso, t_lo, t_hi, v_lo, v_hi):
    """ISOSURFACE: t of the crossing of ``iso`` between t_lo (value v_lo) and t_hi (v_hi), by 24 bisections
    and a final linear step; (t, samples)."""
    below = v_lo < iso
    for _ in range(24):
        t_mid = 0.5 * (t_lo + t_hi)
        v_mid = _value_on_ray(grid, ray, t_mid)
        if v_mid == v_mid and ((v_mid < iso) == below):
            t_lo = t_mid
            v_lo = v_mid
        else:
            t_hi = t_mid
            v_hi = v_mid
    span = v_hi - v_lo
    fraction = 0.5
    if span == span and span != 0.0 and abs(span) < math.inf:
        fraction = min(max((iso - v_lo) / span, 0.0), 1.0)
    return t_lo + fraction * (t_hi - t_lo), 24


@njit(inline="always", **_JIT)
def _lit(shading, grid, light, lights, mode, st, mx, my, mz, r, g, b, a):
    """An over segment's colour lit: SHADED's Blinn–Phong at the stencil ``st``, SHADOWS' T_light at
    (mx, my, mz); other modes unchanged."""
    if mode == M_SHADED:
        factor, highlight = _lighting(shading, grid, st, lights, False)
        return r * factor + highlight * a, g * factor + highlight * a, b * factor + highlight * a
    if mode == M_SHADOWS:
        tl = _interpolate(light, grid, _stencil(grid, mx, my, mz))
        return r * tl, g * tl, b * tl
    return r, g, b


@njit(inline="always", **_JIT)
def _value_colour(settings, tables, value, hit):
    """MIP/MINIP/AVERAGE's pixel: the TF colour of the projected value, opaque; the background where none."""
    if hit:
        i, f = _tf_pos(tables, value)
        r, g, b = _lut_rgb(tables.color, i, f)
        return r, g, b, 1.0
    bg_r, bg_g, bg_b = settings.background[0], settings.background[1], settings.background[2]
    return bg_r, bg_g, bg_b, 0.0


@njit(inline="always", **_JIT)
def _surface_colour(settings, shading, grid, ray, lights, t_hit):
    """ISOSURFACE's pixel: the iso colour lit two-sided at the hit, opaque; the background where none."""
    if t_hit == t_hit:
        st = _stencil(grid, ray.ox + t_hit * ray.dx, ray.oy + t_hit * ray.dy, ray.oz + t_hit * ray.dz)
        factor, highlight = _lighting(shading, grid, st, lights, True)
        ir, ig, ib = shading.iso_color[0], shading.iso_color[1], shading.iso_color[2]
        return ir * factor + highlight, ig * factor + highlight, ib * factor + highlight, 1.0
    bg_r, bg_g, bg_b = settings.background[0], settings.background[1], settings.background[2]
    return bg_r, bg_g, bg_b, 0.0


# -- the trace of one ray ------------------------------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _trace(settings, shading, grid, cells, tables, light, ray, scratch):
    """March one clipped :class:`Ray`: returns (r, g, b, alpha, stopped, samples).

    Segment boundaries b_0 = t0, b_j = t0 + (j − 1 + u)·Δ, the last ending at t1 (core.march.walk);
    MIDPOINT sampling, or ENDS for pre-integration and ISOSURFACE. ``stopped`` is True when the
    ray ended early (termination, a hit, MIP reaching the volume's maximum); samples counts field
    evaluations (bisections included).
    """
    t0, t1, u = ray.t0, ray.t1, ray.u
    mode = settings.mode
    step = settings.step
    optical = mode == M_XRAY or mode == M_EMISSION or mode == M_EA or mode == M_SHADED or mode == M_SHADOWS
    ends = mode == M_ISO or (optical and settings.classification != C_POST)
    skip = settings.skip != 0 and mode != M_AVERAGE  # (AVERAGE takes every sample)
    iso = shading.iso_value
    lights = Lights(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if mode == M_SHADED or mode == M_ISO:
        lights = _lights(shading, ray)
    nseg = 1 + max(int(math.ceil((t1 - t0) / step - u - _STEP_TOL)), 0)

    samples = 0
    cr = 0.0  # premultiplied colour
    cg = 0.0
    cb = 0.0
    trans = 1.0  # e^(−τ) of over modes
    depth = 0.0  # τ of XRAY / EMISSION
    vext = -math.inf if mode == M_MIP else math.inf
    wsum = 0.0
    lsum = 0.0
    stopped = False
    t_hit = math.nan
    vf = 0.0  # the value at the segment's front (ENDS)
    if ends:
        vf = _value_on_ray(grid, ray, t0)
        samples += 1
    cell_exit = -math.inf  # where what the walk knows ends
    cell_void = False
    walking = False
    dda = Dda(0, 0, 0, math.inf, math.inf, math.inf, 0, 0, 0, math.inf, math.inf, math.inf)

    if skip and (mode == M_MIP or mode == M_MINIP):
        sign = 1.0 if mode == M_MIP else -1.0
        stop_at = sign * math.inf
        if settings.stop_at_extremum != 0:
            stop_at = settings.value_max if mode == M_MIP else settings.value_min
            if stop_at != stop_at:
                stop_at = sign * math.inf
        vext, taken, stopped = _extremum_walk(grid, cells, ray, step, nseg, sign, stop_at, scratch)
        samples += taken
        nseg = 0  # (the march below is not needed)

    k = 0
    while k < nseg:
        t_front = t0 if k == 0 else t0 + (k - 1 + u) * step
        t_back = min(t0 + (k + u) * step, t1)
        t_sample = t_back if ends else 0.5 * (t_front + t_back)
        if skip:
            t_probe = t_front if ends else t_sample
            if t_probe >= cell_exit:
                dda, walking, cell_exit, cell_void = _leap(ray, cells, dda, walking, t_probe)
            if cell_void:
                target = _first_after(ray, step, cell_exit, k, ends)
                if target > k:
                    k = target
                    if k >= nseg:
                        break
                    if ends:
                        vf = _value_on_ray(grid, ray, t0 + (k - 1 + u) * step)
                        samples += 1
                    continue

        px = ray.ox + t_sample * ray.dx
        py = ray.oy + t_sample * ray.dy
        pz = ray.oz + t_sample * ray.dz
        st = _stencil(grid, px, py, pz)
        v = _value_at(grid, st)
        samples += 1
        seg = t_back - t_front
        valid = v == v

        if mode == M_MIP:
            if valid and v > vext:
                vext = v
                if settings.stop_at_extremum != 0 and vext >= settings.value_max:
                    stopped = True
                    break
        elif mode == M_MINIP:
            if valid and v < vext:
                vext = v
                if settings.stop_at_extremum != 0 and vext <= settings.value_min:
                    stopped = True
                    break
        elif mode == M_AVERAGE:
            if valid:
                wsum += v * seg
                lsum += seg
        elif mode == M_ISO:
            if vf == vf and valid and ((vf < iso) != (v < iso)):
                t_hit, taken = _crossing(grid, ray, iso, t_front, t_back, vf, v)
                samples += taken
                stopped = True
                break
            vf = v
        else:
            if valid and (vf == vf or not ends):
                if grid.channels.shape[0] > 0:  # a multichannel volume: its channels' sum (post-classified)
                    r, g, b, a, tau = _channels_segment(settings, grid, tables, st, seg)
                elif grid.labels.shape[0] > 1:  # coloured by a label map (post-classified)
                    r, g, b, a, tau = _labelled_segment(settings, grid, tables, st, v, seg)
                elif settings.tf2d != 0:  # a 2D transfer function: σ over value × gradient magnitude
                    r, g, b, a, tau = _segment_2d(settings, shading, grid, tables, st, v, seg)
                else:
                    r, g, b, a, tau = _segment(settings, tables, vf, v, seg)
                if mode == M_XRAY:
                    depth += tau
                    if depth >= settings.depth_stop:
                        stopped = True
                        break
                elif mode == M_EMISSION:  # Σ ∫c·σ over the segments, nothing absorbed, never stopped
                    cr += r
                    cg += g
                    cb += b
                    depth += tau
                elif a > 0.0 or r != 0.0 or g != 0.0 or b != 0.0:
                    # (a pre-integrated table colour counts even where τ_k = 0, as in core.reference)
                    mx, my, mz = px, py, pz
                    if ends:  # (lit at the segment's midpoint, not at its end sample)
                        tm = 0.5 * (t_front + t_back)
                        mx, my, mz = ray.ox + tm * ray.dx, ray.oy + tm * ray.dy, ray.oz + tm * ray.dz
                        if mode == M_SHADED:
                            st = _stencil(grid, mx, my, mz)
                    r, g, b = _lit(shading, grid, light, lights, mode, st, mx, my, mz, r, g, b, a)
                    cr += trans * r
                    cg += trans * g
                    cb += trans * b
                    trans *= 1.0 - a
                    if trans <= settings.t_stop:
                        stopped = True
                        break
            vf = v
        k += 1

    # -- the pixel
    bg_r, bg_g, bg_b = settings.background[0], settings.background[1], settings.background[2]
    if mode == M_MIP or mode == M_MINIP:
        r, g, b, a = _value_colour(settings, tables, vext, vext > -math.inf and vext < math.inf)
    elif mode == M_AVERAGE:
        r, g, b, a = _value_colour(settings, tables, wsum / lsum if lsum > 0.0 else 0.0, lsum > 0.0)
    elif mode == M_XRAY:
        tt = math.exp(-depth)
        r, g, b, a = tt, tt, tt, -math.expm1(-depth)
    elif mode == M_EMISSION:
        r, g, b, a = cr + bg_r, cg + bg_g, cb + bg_b, -math.expm1(-depth)
    elif mode == M_ISO:
        r, g, b, a = _surface_colour(settings, shading, grid, ray, lights, t_hit)
    else:
        r, g, b, a = cr + trans * bg_r, cg + trans * bg_g, cb + trans * bg_b, 1.0 - trans
    return r, g, b, a, stopped, samples


# -- the parallel entry points --------------------------------------------------------------------------------


# no reference counting here (_nrt=False): it allocates nothing and its caller holds every array; with it, each
# array taken out of a record in the ray loop costs an atomic increment and decrement (1.45× in EA; docs/engine.md)
@njit(_nrt=False, **_JIT)
def _render_items(
    settings, shading, view, grid, cells, tables, light, planes, first, last, image, alpha, samples, stopped, scratch
):
    """Items (pixels, or the light pass's voxels) first … last − 1 of :func:`run`: one work item, the ray loop
    inlined (a call per ray would pass every record again)."""
    ny = grid.ay.shape[0] - 3
    nz = grid.az.shape[0] - 3
    light_pass = settings.light_pass != 0
    for item in range(first, last):
        row = 0
        col = 0
        i = 0
        j = 0
        kk = 0
        if light_pass:
            i = item // (ny * nz)
            j = (item // nz) % ny
            kk = item % nz
            ox, oy, oz = _affine(view.index_to_world, float(i), float(j), float(kk))
            dx, dy, dz, t_max = shading.to_light[0], shading.to_light[1], shading.to_light[2], math.inf
            u = 1.0
        else:
            row = item // view.width
            col = item - row * view.width
            ox, oy, oz, dx, dy, dz, t_max = _camera_ray(view, row, col)
            u = _phase(settings.seed, item) if settings.jitter != 0 else 1.0
        ray = _clip(view, planes, grid, ox, oy, oz, dx, dy, dz, t_max, u)
        r, g, b, a, ended, n = 1.0, 1.0, 1.0, 0.0, False, 0
        if ray.t1 > ray.t0:
            r, g, b, a, ended, n = _trace(settings, shading, grid, cells, tables, light, ray, scratch)
        elif settings.mode != M_XRAY:
            r, g, b = settings.background[0], settings.background[1], settings.background[2]
        if light_pass:
            light[grid.ax[i + 1] + grid.ay[j + 1] + grid.az[kk + 1]] = r
            samples[item // (ny * nz), item % (ny * nz)] = n
        else:
            image[row, col, 0] = r
            image[row, col, 1] = g
            image[row, col, 2] = b
            alpha[row, col] = a
            samples[row, col] = n
            stopped[row, col] = 0 if ray.t1 <= ray.t0 else (1 if ended else 2)


@njit(parallel=True, **_JIT)
def run(settings, shading, view, grid, cells, tables, light, planes, start, stop, image, alpha, samples, stopped):
    """The one parallel entry point: the view pass (settings.light_pass 0) or SHADOWS' light pass (1).

    View pass: pixels start … stop − 1 (row-major) into ``image`` (H, W, 3) float32 and ``alpha``
    (H, W); ``samples`` (H, W) int32 gets each pixel's field samples, ``stopped`` (H, W) uint8 1
    where a ray ended early (termination, hit), 2 where it reached the volume, 0 where it missed.

    Light pass: voxels start … stop − 1 (flat C index) of the grid; T_light = exp(−∫σ) from the
    voxel centre toward the light (shading.to_light) to the edge of the kept volume, same
    step, classification, clipping and skipping, no termination (core.reference's prepare_light),
    into ``light`` (laid out as the grid's values, float32, written); ``samples`` (nx, ny·nz) int32.
    """
    ccx, ccy, ccz = cells.minimum.shape
    chunk = max(settings.chunk, 1)
    total = stop - start
    for c in prange((total + chunk - 1) // chunk):  # work items of `chunk` pixels (dynamic scheduling)
        scratch = np.empty((ccx + ccy + ccz + 4, 3))  # MIP/MINIP's list of cells along a ray
        _render_items(
            settings,
            shading,
            view,
            grid,
            cells,
            tables,
            light,
            planes,
            start + c * chunk,
            start + min(total, (c + 1) * chunk),
            image,
            alpha,
            samples,
            stopped,
            scratch,
        )


@njit(parallel=True, **_JIT)
def macrocells(data, sx, sy, sz, cmin, cmax):
    """Min/max of the finite voxels that can influence samples in each macrocell (core.march.Macrocells).

    Macrocell m spans index m·s − 0.5 … (m + 1)·s − 0.5 on an axis of cell size s and reads voxels
    m·s − 1 … (m + 1)·s, clamped; none finite: min = +inf, max = −inf.
    """
    nx, ny, nz = data.shape
    ccx, ccy, ccz = cmin.shape
    for c in prange(ccx * ccy * ccz):
        cx = c // (ccy * ccz)
        cy = (c // ccz) % ccy
        cz = c % ccz
        lo = math.inf
        hi = -math.inf
        for i in range(max(cx * sx - 1, 0), min((cx + 1) * sx, nx - 1) + 1):
            for j in range(max(cy * sy - 1, 0), min((cy + 1) * sy, ny - 1) + 1):
                for k in range(max(cz * sz - 1, 0), min((cz + 1) * sz, nz - 1) + 1):
                    v = data[i, j, k]
                    if v == v:
                        if v < lo:
                            lo = v
                        if v > hi:
                            hi = v
        cmin[cx, cy, cz] = lo
        cmax[cx, cy, cz] = hi


@njit(**_JIT)
def camera_rays(view, origins, directions, t_max):
    """The kernel's rays for every pixel (H, W, 3) — for tests against core.camera.Camera.rays()."""
    for row in range(view.height):
        for col in range(view.width):
            ox, oy, oz, dx, dy, dz, tm = _camera_ray(view, row, col)
            origins[row, col, 0], origins[row, col, 1], origins[row, col, 2] = ox, oy, oz
            directions[row, col, 0], directions[row, col, 1], directions[row, col, 2] = dx, dy, dz
            t_max[row, col] = tm
