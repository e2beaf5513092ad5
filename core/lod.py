"""Camera-driven level of detail: a low-passed pyramid of a volume and the level a camera needs.

Pyramid. Level l + 1 halves every axis of level l whose spacing is still finer than the level's
target 2^(l+1) × (finest spacing of level 0): an isotropic scan halves all three axes each level,
a CT with 0.57 mm pixels and 5 mm slices halves x and y until they reach the slice spacing and
only then z too. A halved axis of n voxels becomes n′ = ⌈n/2⌉ voxels of spacing × n/n′, so the
physical extent (the box of voxel cells, docs/CONVENTIONS.md) stays exactly n · spacing; coarse
voxel u sits at fine index (u + ½)·n/n′ − ½ (for even n: 2u + ½, between fine voxels 2u and
2u + 1). Values: the fine signal low-passed with the binomial [1 2 1]/4 (clamp-to-edge), then
linearly interpolated at those positions — for even n the kernel [1 3 3 1]/8 of pair-centred
decimation (a Gaussian of σ ≈ 0.43 × the factor). Separable, vectorised numpy, float32.

Opacity. A TF's α is per Δ0 = unit_distance_voxels × mean spacing. To keep Δ0 fixed in scene
units across levels, level l uses unit_distance_voxels / r with r = mean spacing_l / mean
spacing_0 (:func:`tf_for_level`): a homogeneous region then has the same transmittance at every
level (tested).

Choice. The footprint of a level is its finest voxel spacing projected to pixels at the nearest
depth of the volume's box (clamped to the camera's near plane; orthographic cameras have one
pixel size). STANDARD takes the coarsest level whose footprint is ≤ 1 pixel, FINAL ≤ ½ pixel,
DRAFT one level coarser than STANDARD.
"""

from dataclasses import dataclass, field

import numpy as np

from . import cancel
from .camera import Camera
from .volume import Spacing

QUALITY_FOOTPRINT_PX = {"DRAFT": 1.0, "STANDARD": 1.0, "FINAL": 0.5}
"""Largest voxel footprint (pixels) a level may have, per quality; DRAFT then goes one level coarser."""
DRAFT_EXTRA_LEVELS = 1
MIN_AXIS_VOXELS = 4
"""An axis is not halved below this many voxels."""
MAX_LEVELS = 8


@dataclass
class LevelGeometry(Spacing):
    """One level's grid without its values: shape, index → world (mm) affine, per-axis factor vs level 0."""

    level: int
    shape: tuple
    affine: np.ndarray
    factors: tuple
    halved: tuple = (False, False, False)


@dataclass
class Level(LevelGeometry):
    """A pyramid level: :class:`LevelGeometry` plus its values (float32; level 0 is the original array)."""

    data: np.ndarray = field(default=None, repr=False)


def _halve_geometry(shape, affine, halve):
    """(shape′, affine′) of halving the axes flagged in ``halve``."""
    new_shape, scale, offset = [], np.eye(4), np.zeros(3)
    for axis, n in enumerate(shape):
        if halve[axis]:
            m = -(-n // 2)
            ratio = n / m
            new_shape.append(m)
            scale[axis, axis] = ratio
            offset[axis] = 0.5 * ratio - 0.5
        else:
            new_shape.append(n)
    scale[:3, 3] = offset
    return tuple(new_shape), np.asarray(affine, dtype=np.float64) @ scale


def level_geometry(shape, affine, max_levels=MAX_LEVELS, min_axis=MIN_AXIS_VOXELS):
    """Every pyramid level's :class:`LevelGeometry` for a grid of ``shape`` and ``affine`` (level 0 first).

    Cheap (no values): :func:`choose_level` uses it so that only the chosen chain is ever filtered.
    """
    shape = tuple(int(n) for n in shape[:3])
    affine = np.asarray(affine, dtype=np.float64)
    base = np.linalg.norm(affine[:3, :3], axis=0)
    finest = float(base.min())
    levels = [LevelGeometry(0, shape, affine, (1.0, 1.0, 1.0))]
    for level in range(1, int(max_levels) + 1):
        previous = levels[-1]
        spacing = previous.spacing
        target = finest * 2.0**level
        halve = tuple(
            bool(2.0 * spacing[a] <= target * (1 + 1e-9) and previous.shape[a] >= 2 * min_axis) for a in range(3)
        )
        if not any(halve):
            break
        new_shape, new_affine = _halve_geometry(previous.shape, previous.affine, halve)
        factors = tuple(float(shape[a]) / new_shape[a] for a in range(3))
        levels.append(LevelGeometry(level, new_shape, new_affine, factors, halve))
    return levels


def _smooth_121(values, axis):
    """[1 2 1]/4 along ``axis`` with clamp-to-edge (float32 in, float32 out)."""
    n = values.shape[axis]
    if n == 1:
        return values
    lower = np.concatenate([np.take(values, [0], axis=axis), np.take(values, np.arange(n - 1), axis=axis)], axis=axis)
    upper = np.concatenate(
        [np.take(values, np.arange(1, n), axis=axis), np.take(values, [n - 1], axis=axis)], axis=axis
    )
    out = values * np.float32(0.5)
    out += lower * np.float32(0.25)
    out += upper * np.float32(0.25)
    return out


def halve_axis(values, axis):
    """``values`` low-passed and resampled to ⌈n/2⌉ voxels along ``axis`` (see the module docstring)."""
    n = values.shape[axis]
    m = -(-n // 2)
    smooth = _smooth_121(values, axis)
    ratio = n / m
    position = (np.arange(m) + 0.5) * ratio - 0.5
    lower = np.clip(np.floor(position).astype(np.intp), 0, n - 1)
    upper = np.clip(lower + 1, 0, n - 1)
    weight = (position - lower).astype(np.float32)
    shape = [1, 1, 1]
    shape[axis] = m
    weight = weight.reshape(shape)
    a = np.take(smooth, lower, axis=axis)
    b = np.take(smooth, upper, axis=axis)
    a += weight * (b - a)
    return a


def downsample(values, halve):
    """One pyramid step: ``values`` (float32) halved along every axis flagged in ``halve``."""
    out = np.asarray(values, dtype=np.float32)
    for axis in range(3):
        if halve[axis]:
            out = halve_axis(out, axis)
    return np.ascontiguousarray(out)


def build_pyramid(data, affine, levels=None, max_levels=MAX_LEVELS, min_axis=MIN_AXIS_VOXELS):
    """The pyramid of ``data`` as a list of :class:`Level` (level 0 holds ``data`` itself, not a copy).

    ``levels`` limits how deep to go (e.g. the level :func:`choose_level` picked): only that chain
    is filtered. Each level is made from the one before (repeated [1 2 1] low-pass + decimation).
    """
    geometry = level_geometry(np.shape(data), affine, max_levels, min_axis)
    if levels is not None:
        geometry = geometry[: int(levels) + 1]
    result = [
        Level(0, geometry[0].shape, geometry[0].affine, geometry[0].factors, geometry[0].halved, data=np.asarray(data))
    ]
    values = None
    for geo in geometry[1:]:
        cancel.checkpoint(None, f"building level-of-detail level {geo.level}")
        values = downsample(result[-1].data if values is None else values, geo.halved)
        result.append(Level(geo.level, geo.shape, geo.affine, geo.factors, geo.halved, data=values))
    return result


def spacing_ratio(level, base):
    """r = mean spacing of ``level`` / mean spacing of ``base`` (LevelGeometry or affine)."""

    def mean(item):
        matrix = item.affine if hasattr(item, "affine") else np.asarray(item, dtype=np.float64)
        return float(np.mean(np.linalg.norm(matrix[:3, :3], axis=0)))

    return mean(level) / mean(base)


def tf_for_level(tf, ratio):
    """``tf`` for a level whose mean spacing is ``ratio`` × level 0's: unit_distance_voxels / ratio
    keeps its reference length Δ0 fixed in scene units (so opacity per millimetre is unchanged)."""
    from .transfer import TransferFunction

    if ratio == 1.0:
        return tf
    copy = TransferFunction.from_dict(tf.to_dict())
    copy.unit_distance_voxels = tf.unit_distance_voxels / float(ratio)
    copy.metadata = dict(copy.metadata, lod_spacing_ratio=float(ratio))
    return copy


# -- choosing a level -------------------------------------------------------------------------------------


def _box_corners(shape, index_to_world):
    lo, hi = -0.5, np.asarray(shape, dtype=np.float64) - 0.5
    idx = np.array([[x, y, z, 1.0] for x in (lo, hi[0]) for y in (lo, hi[1]) for z in (lo, hi[2])])
    return (idx @ np.asarray(index_to_world, dtype=np.float64).T)[:, :3]


def pixel_footprint(spacing_scene, camera, depth):
    """Pixels covered by a length ``spacing_scene`` (scene units) seen at view ``depth``."""
    if camera.type == "ORTHO":
        return float(spacing_scene) / camera.pixel_size()
    return float(spacing_scene) / (camera.pixel_size() * max(float(depth), camera.clip_start))


def nearest_depth(volume_shape, index_to_world, camera):
    """Nearest view depth of the volume's cell box, clamped to [clip_start, …) (a camera inside: clip_start)."""
    matrix = np.asarray(index_to_world, dtype=np.float64)
    inside = np.linalg.solve(matrix[:3, :3], camera.location - matrix[:3, 3])
    if np.all(inside >= -0.5) and np.all(inside <= np.asarray(volume_shape[:3], dtype=np.float64) - 0.5):
        return camera.clip_start
    _, _, depth = camera.project(_box_corners(volume_shape, matrix))
    return max(float(depth.min()), camera.clip_start)


def choose_level(volume_shape, index_to_world, camera, levels, quality="STANDARD"):
    """(level index, info dict) for ``camera`` (core.camera.Camera, scene units) and ``quality``.

    ``levels`` is a list of :class:`LevelGeometry`/:class:`Level` (e.g. :func:`level_geometry` of
    the volume, level 0 first) whose affines map index → world **mm**; ``index_to_world`` is level
    0's index → scene matrix (diag(s, s, s, 1) @ affine), from which the scene scale is taken.
    ``volume_shape`` is level 0's shape. See the module docstring for the rule.
    """
    if quality not in QUALITY_FOOTPRINT_PX:
        raise ValueError(f"quality must be one of {tuple(QUALITY_FOOTPRINT_PX)}, found {quality!r}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a core.camera.Camera, found {type(camera).__name__}")
    index_to_world = np.asarray(index_to_world, dtype=np.float64)
    scale = float(np.mean(np.linalg.norm(index_to_world[:3, :3], axis=0)) / levels[0].mean_spacing)
    depth = nearest_depth(volume_shape, index_to_world, camera)
    limit = QUALITY_FOOTPRINT_PX[quality]
    footprints = [pixel_footprint(float(level.spacing.min()) * scale, camera, depth) for level in levels]
    chosen = 0
    for index, footprint in enumerate(footprints):
        if footprint <= limit:
            chosen = index
        else:
            break
    reason = f"coarsest level whose finest voxel projects to <= {limit} px at the nearest depth"
    if quality == "DRAFT" and chosen + DRAFT_EXTRA_LEVELS < len(levels):
        chosen += DRAFT_EXTRA_LEVELS
        reason += f", then {DRAFT_EXTRA_LEVELS} coarser (DRAFT)"
    info = {
        "level": chosen,
        "levels": len(levels),
        "quality": quality,
        "depth": depth,
        "footprint_px": footprints[chosen],
        "footprints_px": footprints,
        "shape": list(levels[chosen].shape),
        "factors": list(levels[chosen].factors),
        "spacing_mm": levels[chosen].spacing.tolist(),
        "rule": reason,
    }
    return chosen, info
