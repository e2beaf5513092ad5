"""Shear-warp and splatting renders of a KernelScene: the engine's methods besides ray casting (core.modes.METHODS).

Both factor the view as Lacroute & Levoy's shear-warp does. The principal axis c is the index axis most along the
view (for a perspective camera, along the line from the eye to the volume's centre; the eye must lie outside the
slab of slices along it). The slices across c are composited front to back into an intermediate image on the
base slice's voxel lattice, and that image is warped to the camera's pixels by bilinear interpolation.

    orthographic  slice k is the base slice translated by (k − c0)·(d_a, d_b)/d_c: the shear; base c0 = 0.
    perspective   slice k is the base slice scaled by s_k = (k − e_c)/(c0 − e_c) about the eye's foot, base c0 the
                  slice farthest from the eye, so that no slice is sampled coarser than its voxels (s_k ≤ 1).

Each slice is one step: the length of one slice along a pixel's ray, 1/|d_c| scene units per index unit of c
(per pixel in perspective). Camera clipping is not applied (the camera looks at the volume from outside); cutting
planes are, per sample (shear-warp) or per voxel (splatting).

    SHEAR_WARP  post-classified bilinear samples of each slice at the sheared lattice; spans of cells the transfer
                function can make visible (run-length skipping over rows of cells); opaque pixels skipped.
    SPLATTING   each visible voxel pre-classified and thrown as a Gaussian footprint (σ = FOOTPRINT_SIGMA voxels,
                radius FOOTPRINT_RADIUS, a table of FOOTPRINT_TABLE entries) into the slice's sheet buffer, the sheet
                composited as one segment (its extinction and its extinction-weighted colour) before the next.
"""

import math
import time

import numpy as np

from ..core import modes
from ..core.reference import termination_opacity
from ..core.transfer2d import is_2d

FOOTPRINT_SIGMA = 0.7
"""The splat's Gaussian in voxels: its sum over a unit lattice ripples by 1.3e-4."""
FOOTPRINT_RADIUS = 2.5
"""Where the footprint is cut (3.6 σ: 3.5e-4 of its weight beyond)."""
FOOTPRINT_TABLE = 1024
MAX_INTERMEDIATE = 4096
"""The intermediate image's largest side: a perspective eye so close that the nearest slice spreads wider is
refused (ray casting renders it)."""


def render(
    jit,
    scene,
    camera,
    mode,
    method,
    *,
    cutting_planes=(),
    background=(0.0, 0.0, 0.0),
    early_termination=True,
    empty_space_skipping=True,
    tile_callback=None,
):
    """Render ``scene`` (engine.kernel.KernelScene) as ``camera`` sees it by ``method`` ('SHEAR_WARP' or 'SPLATTING')
    with ``jit`` (engine.jit.methods): (image (H, W, 3) float32, alpha (H, W) float32, stats) as engine.kernel.render
    gives them (which calls this, with its thread count in force)."""
    started = time.perf_counter()  # (engine.kernel.render checked the method and mode: core.modes.check_method)
    if scene.channels is not None or scene.labels is not None or scene.nearest or is_2d(scene.tf):
        raise ValueError(
            f"{modes.method(method).label} renders one intensity field with a 1D transfer function (no channels, "
            "labels, label maps or 2D functions): use ray casting"
        )
    if min(scene.grid_shape) < 2:
        label = modes.method(method).label
        raise ValueError(f"{label} needs 2 voxels or more along every axis, found {scene.grid_shape}")
    frame = _frame(scene, camera)
    code = modes.mode(mode).code
    optical = modes.mode(mode).optical
    threshold = termination_opacity(early_termination) if modes.mode(mode).terminates_early else None
    t_stop = 0.0 if threshold is None else 1.0 - threshold
    volume = _slices(scene, frame["axes"])
    planes = _plane_rows(scene, frame["axes"], cutting_planes)
    tables = (np.float64(scene.lut_lo), np.float64(scene.lut_scale), scene.lut_color, scene.lut_sigma)
    out = np.empty((frame["nu"], frame["nv"], 4), dtype=np.float32)
    if method == "SHEAR_WARP":
        spans = _cell_spans(scene, volume, frame["axes"], mode, empty_space_skipping)
        arguments = (volume, frame["slices"], frame["scale"], frame["shift"], spans, frame["steps"], planes, code)
        samples = jit.shear_warp(*arguments, *tables, np.float64(t_stop), out)
    elif method == "SPLATTING":
        spans = _voxel_spans(scene, volume, frame["axes"], mode, empty_space_skipping)
        arguments = (volume, frame["slices"], frame["scale"], frame["shift"], spans, frame["steps"], planes, code)
        table = footprint_table()
        samples = jit.splat(*arguments, *tables, np.float64(t_stop), table, np.float64(FOOTPRINT_RADIUS), out)
    else:
        raise ValueError(f"the engine's methods here are SHEAR_WARP and SPLATTING, not {method!r}")
    height, width = camera.resolution_y, camera.resolution_x
    image = np.empty((height * width, 3), dtype=np.float32)
    alpha = np.empty(height * width, dtype=np.float32)
    pu, pv, hits = frame["pixels"]
    back = np.asarray(background, dtype=np.float64).reshape(3)
    jit.warp(out, pu, pv, hits, code, tables[0], tables[1], scene.lut_color, back, image, alpha)
    image, alpha = image.reshape(height, width, 3), alpha.reshape(height, width)
    cancelled = bool(tile_callback(0, height, image, alpha)) if tile_callback is not None else False
    stats = {
        "method": method,
        "samples": int(samples.sum()),
        "rays_total": int(height * width),
        "seconds": time.perf_counter() - started,
        "mode": mode,
        "classification": ("PRE" if method == "SPLATTING" else "POST") if optical else "POST",
        "principal_axis": frame["axis"],
        "slices": int(frame["slices"].size),
        "intermediate": (frame["nu"], frame["nv"]),
        "step_voxels": 1.0,
        "voxel_size": scene.voxel_size,
        "early_termination": threshold,
        "empty_space_skipping": bool(empty_space_skipping),
        "cancelled": cancelled,
        "light_samples": 0,
    }
    return image, alpha, stats


def footprint_table(sigma=FOOTPRINT_SIGMA, radius=FOOTPRINT_RADIUS, size=FOOTPRINT_TABLE):
    """The footprint's weight against distance from the voxel's centre, in voxels: size + 1 entries over
    [0, radius], 0 at the end (normalised per voxel in the kernel, so its scale does not matter)."""
    distance = np.linspace(0.0, radius, size + 1)
    table = np.exp(-0.5 * (distance / sigma) ** 2)
    table[-1] = 0.0
    return table


def _frame(scene, camera):
    """The shear-warp factorisation for camera: principal axis, slice order, per-slice scale and shift, the
    intermediate image's size, steps per pixel and every camera pixel's intermediate coordinates."""
    w2i, i2w = scene.world_to_index, scene.index_to_world
    shape = np.array(scene.grid_shape)
    perspective = camera.type == "PERSP"
    eye = w2i[:3, :3] @ np.asarray(camera.location, dtype=np.float64) + w2i[:3, 3]
    if perspective:
        toward = (shape - 1) / 2.0 - eye
    elif camera.type == "ORTHO":
        toward = w2i[:3, :3] @ np.asarray(camera.forward, dtype=np.float64)
    else:
        raise ValueError(f"shear-warp and splatting need a perspective or orthographic camera, found {camera.type!r}")
    axis = int(np.argmax(np.abs(toward)))
    axes = (axis,) + tuple(a for a in range(3) if a != axis)  # (c, a, b)
    nc, na, nb = (int(shape[i]) for i in axes)
    e_c, e_a, e_b = (float(eye[i]) for i in axes)
    forward = toward[axis] > 0
    slices = np.arange(nc) if forward else np.arange(nc - 1, -1, -1)
    ks = np.arange(nc, dtype=np.float64)
    box_a, box_b = np.array([-0.5, na - 0.5]), np.array([-0.5, nb - 0.5])
    if perspective:
        if -0.5 <= e_c <= nc - 0.5:
            raise ValueError(
                "shear-warp and splatting need a perspective camera outside the slab of slices along the principal "
                f"axis (index axis {axis}: the eye is at {e_c:.1f} of -0.5 … {nc - 0.5}); use ray casting"
            )
        c0 = float(nc - 1) if forward else 0.0
        scale = (ks - e_c) / (c0 - e_c)
        # base-slice coordinates P the slices' corners project to: P = e + (corner − e) / s_k
        ends = scale[[0, -1]]
        reach_a = e_a + (box_a[:, None] - e_a) / ends[None, :]
        reach_b = e_b + (box_b[:, None] - e_b) / ends[None, :]
    else:
        c0 = 0.0
        direction = toward[list(axes)]
        shear = direction[1:] / direction[0]
        scale = np.ones(nc)
        reach_a = box_a[:, None] - (ks[[0, -1]] - c0)[None, :] * shear[0]
        reach_b = box_b[:, None] - (ks[[0, -1]] - c0)[None, :] * shear[1]
    u_origin, v_origin = math.floor(reach_a.min()), math.floor(reach_b.min())
    nu, nv = math.ceil(reach_a.max()) - u_origin + 1, math.ceil(reach_b.max()) - v_origin + 1
    if max(nu, nv) > MAX_INTERMEDIATE:
        raise ValueError(
            f"the camera is so close that shear-warp's intermediate image would be {nu}×{nv} pixels (at most "
            f"{MAX_INTERMEDIATE} a side): move it back, or use ray casting"
        )
    shift = np.empty((nc, 2))
    if perspective:
        shift[:, 0] = scale * u_origin + e_a * (1.0 - scale)
        shift[:, 1] = scale * v_origin + e_b * (1.0 - scale)
    else:
        shift[:, 0] = u_origin + (ks - c0) * shear[0]
        shift[:, 1] = v_origin + (ks - c0) * shear[1]
    steps = _steps(i2w, axes, perspective, (nu, nv), (u_origin, v_origin), c0, (e_c, e_a, e_b), toward)
    return {
        "axis": axis,
        "axes": axes,
        "slices": np.ascontiguousarray(slices, dtype=np.int64),
        "scale": np.ascontiguousarray(scale, dtype=np.float64),
        "shift": np.ascontiguousarray(shift, dtype=np.float64),
        "nu": int(nu),
        "nv": int(nv),
        "steps": steps,
        "pixels": _pixel_coordinates(camera, w2i, axes, c0, (u_origin, v_origin), perspective, shape),
    }


def _unpermute(vectors, axes):
    """(…, 3) vectors in (c, a, b) order back to index (x, y, z) order."""
    out = np.empty_like(vectors)
    for position, axis in enumerate(axes):
        out[..., axis] = vectors[..., position]
    return out


def _steps(i2w, axes, perspective, size, origin, c0, eye, toward):
    """(nu, nv) float32: the scene length of one slice along the ray of each intermediate pixel."""
    nu, nv = size
    if not perspective:
        direction = _unpermute(toward[list(axes)][None, :], axes)[0]
        length = np.linalg.norm(i2w[:3, :3] @ (direction / abs(toward[axes[0]])))
        return np.full((nu, nv), length, dtype=np.float32)
    e_c, e_a, e_b = eye
    u = np.arange(nu, dtype=np.float64)[:, None] + origin[0]
    v = np.arange(nv, dtype=np.float64)[None, :] + origin[1]
    d = np.empty((nu, nv, 3))
    d[..., 0], d[..., 1], d[..., 2] = c0 - e_c, u - e_a, v - e_b
    world = _unpermute(d, axes) @ i2w[:3, :3].T
    return np.ascontiguousarray(np.linalg.norm(world, axis=-1) / abs(c0 - e_c), dtype=np.float32)


def _pixel_coordinates(camera, w2i, axes, c0, origin, perspective, shape):
    """Each camera pixel's ray meets the base slice c0 at intermediate (pu, pv): two flat float64 arrays (NaN where
    the ray runs along the slices or, in perspective, meets the base slice behind the eye); and whether the ray
    meets the volume's box at all (uint8: the silhouette MIP and MINIP show, exactly as the ray caster's)."""
    origins, directions = camera.rays()[:2]
    o = origins.reshape(-1, 3) @ w2i[:3, :3].T + w2i[:3, 3]
    d = directions.reshape(-1, 3) @ w2i[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        near = (np.array([-0.5, -0.5, -0.5]) - o) / d
        far = (np.asarray(shape, dtype=np.float64) - 0.5 - o) / d
        enter = np.nanmax(np.minimum(near, far), axis=1)
        leave = np.nanmin(np.maximum(near, far), axis=1)
    hits = np.ascontiguousarray((leave >= np.maximum(enter, 0.0)) & np.isfinite(enter), dtype=np.uint8)
    o, d = o[:, list(axes)], d[:, list(axes)]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (c0 - o[:, 0]) / d[:, 0]
        bad = ~np.isfinite(t) | ((t < 0) if perspective else False)
        pu = o[:, 1] + t * d[:, 1] - origin[0]
        pv = o[:, 2] + t * d[:, 2] - origin[1]
    pu[bad], pv[bad] = np.nan, np.nan
    return np.ascontiguousarray(pu), np.ascontiguousarray(pv), hits


def _slices(scene, axes):
    """The scene's grid as float32 slices (nc, na, nb) across axes[0], cached per axis (values with the offset the
    storage took away added back)."""
    cache = scene._methods
    key = ("slices", axes)
    if key not in cache:
        for old in [k for k in cache if k[0] == "slices"]:
            del cache[old]  # one orientation at a time: a grid's worth of memory
        dense = scene.unbrick(scene.data).astype(np.float32)
        if scene.value_offset:
            dense += np.float32(scene.value_offset)
        cache[key] = np.ascontiguousarray(np.transpose(dense, axes))
    return cache[key]


def _texels(scene, values):
    return np.clip((values - scene.lut_lo) * scene.lut_scale, 0.0, scene.lut_sigma.shape[0] - 1.0)


def _spans_of(visible, edge, end):
    """(rows…, 2) float32 spans [first, last + edge] of the True entries along the last axis (lo > hi: none), the
    ends widened to the slab's faces (−0.5, end)."""
    any_visible = visible.any(axis=-1)
    first = np.argmax(visible, axis=-1).astype(np.float32)
    last = (visible.shape[-1] - 1 - np.argmax(visible[..., ::-1], axis=-1)).astype(np.float32) + edge
    first[first == 0] = -0.5
    last[last >= end - 0.5] = end
    spans = np.stack([first, last], axis=-1)
    spans[~any_visible] = (1.0, 0.0)
    return np.ascontiguousarray(spans, dtype=np.float32)


def _cell_spans(scene, volume, axes, mode, skipping):
    """Shear-warp's spans (nc, na − 1, 2): per row of cells, the b range of cells whose values the transfer
    function can make visible (any texel with σ > 0 between the cell's min and max); whole rows for MIP/MINIP or
    without skipping."""
    nc, na, nb = volume.shape
    if not skipping or not modes.mode(mode).optical:
        spans = np.empty((nc, na - 1, 2), dtype=np.float32)
        spans[..., 0], spans[..., 1] = -0.5, nb - 0.5
        return spans
    key = ("cells", axes)
    if key not in scene._methods:
        nonzero = np.concatenate([[0], np.cumsum(scene.lut_sigma > 0)])
        visible = np.empty((nc, na - 1, nb - 1), dtype=bool)
        for k in range(nc):  # a slice at a time: a few slices' worth of temporary memory
            s = volume[k]
            low = np.fmin(np.fmin(s[:-1, :-1], s[1:, :-1]), np.fmin(s[:-1, 1:], s[1:, 1:]))
            high = np.fmax(np.fmax(s[:-1, :-1], s[1:, :-1]), np.fmax(s[:-1, 1:], s[1:, 1:]))
            finite = np.isfinite(low)
            lo = np.floor(_texels(scene, np.where(finite, low, 0.0))).astype(np.intp)
            hi = np.minimum(np.floor(_texels(scene, np.where(finite, high, 0.0))).astype(np.intp) + 1, nonzero.size - 2)
            visible[k] = finite & (nonzero[hi + 1] - nonzero[lo] > 0)
        scene._methods[key] = _spans_of(visible, 1.0, nb - 0.5)
    return scene._methods[key]


def _voxel_spans(scene, volume, axes, mode, skipping):
    """Splatting's spans (nc, na, 2): per row of voxels, the b range of voxels with σ > 0 at their own value
    (pre-classified), or every finite voxel for MIP/MINIP or without skipping; integer ends."""
    key = ("voxels", axes, bool(skipping) and modes.mode(mode).optical)
    if key not in scene._methods:
        nc, na, nb = volume.shape
        visible = np.empty(volume.shape, dtype=bool)
        for k in range(nc):
            finite = np.isfinite(volume[k])
            if skipping and modes.mode(mode).optical:
                texel = _texels(scene, np.where(finite, volume[k], 0.0))
                i = np.minimum(texel.astype(np.intp), scene.lut_sigma.shape[0] - 2)
                f = texel - i
                sigma = scene.lut_sigma[i] + f * (scene.lut_sigma[i + 1] - scene.lut_sigma[i])
                visible[k] = finite & (sigma > 0)
            else:
                visible[k] = finite
        spans = _spans_of(visible, 0.0, nb - 1)
        spans[..., 0] = np.maximum(spans[..., 0], 0.0)  # (voxel indices: no half-voxel faces here)
        scene._methods[key] = spans
    return scene._methods[key]


def _plane_rows(scene, axes, cutting_planes):
    """(p, 4) float64 rows of the cutting planes in (c, a, b) index coordinates: kept where row · (a, b, c, 1) ≥ 0
    (the kernel's _cut takes (a, b, c) in its first three columns in that order)."""
    from ..core.geometry import plane_point_normal

    rows = []
    for point, normal in map(plane_point_normal, cutting_planes):
        point, normal = np.asarray(point, dtype=np.float64).reshape(3), np.asarray(normal, dtype=np.float64).reshape(3)
        linear = scene.index_to_world[:3, :3].T @ normal  # n · (M i + t − p) = (Mᵀ n) · i + n · (t − p)
        offset = float(normal @ (scene.index_to_world[:3, 3] - point))
        rows.append([linear[axes[1]], linear[axes[2]], linear[axes[0]], offset])
    if len(rows) > 8:
        raise ValueError(f"at most 8 cutting planes, found {len(rows)}")
    return np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, 4))
