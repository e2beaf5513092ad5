"""Model only what the scene needs: the grids a render of one mode, camera and quality reads, and only those.

``prepare(volume, tf, mode, camera, quality, cutting_planes, crop)`` returns :class:`PreparedGrids`:

- the level of detail the camera needs (core.lod: a low-passed pyramid level, its affine true to
  the physical extent, the TF's unit distance scaled so opacity per scene unit is unchanged), with
  its error against level 0 estimated by the reference renderer at a small size;
- the value grid ``'density'`` of that level, with voxels no visible sample can read set to a
  zero-opacity ``background`` and marked inactive (``active_mask``: core.sparsity's exact TF test
  for opacity modes, the iso test for ISOSURFACE, and voxels wholly removed by the cutting planes
  or the crop box) — core.vdb.write_prepared writes it so that Cycles, EEVEE and the OSL
  ray-marcher skip them;
- ``'gradient'`` (value units per mm, world axes, (nx, ny, nz, 3)) only when the mode shades
  (SHADED, ISOSURFACE, or LIT/optical modes asked for it with ``gradient=True``);
- ``'light'`` (T_light at each voxel, two-pass shadows) only for SHADOWS (or ``shadows=True``);
- ``'extinction'`` (σ per scene unit) and ``'emission'`` (c·σ, linear RGB × σ, (…, 3): interpolating
  it rather than c keeps colour from bleeding out of clear voxels, as core.reference's 'PRE' does)
  only for pre-classification of an optical mode.

Nothing is computed that the mode does not read (tests/core/test_prepare.py counts the builders' calls
from outside). Pass the same ``cache`` dict for one volume across calls to reuse the pyramid and the
cell ranges, so that a TF edit costs only the sparsity comparisons.
"""

import json
import time
from dataclasses import dataclass, field

import numpy as np

from . import cancel, lod, march, modes, reference, sparsity
from . import labels as core_labels
from .camera import Camera
from .transfer import classify_voxels
from .volume import Volume

DEFAULT_SCENE_UNITS_PER_MM = 0.001
OPTICAL_MODES = modes.names(kind=modes.OPTICAL)
"""Modes where a zero-opacity sample contributes nothing: TF sparsity applies."""
VALUE_MODES = modes.names(kind=modes.PROJECTION)
"""Modes that read values, not opacity: no TF sparsity (only cutting planes / crop)."""
SHADING_MODES = tuple(m.name for m in modes.MODES if m.needs_gradient)
MODES = modes.names()
CLASSIFICATIONS = ("POST", "PRE", "PREINTEGRATED")
ERROR_SIZE = 48
"""Longest side (pixels) of the reference renders that estimate a level's error."""
QUALITY_MAX_ERROR = {"DRAFT": None, "STANDARD": 0.02, "FINAL": 0.005}
"""Largest estimated RMSE (vs level 0, linear RGB) a level may have per quality; a coarser level that
exceeds it is replaced by the next finer one (None: no bound). A low-pass before a steep TF (a contour
ramp) can shrink thin features, so the footprint rule alone is not always enough."""


def _classification(classification):
    value = classification or "POST"
    if value not in CLASSIFICATIONS:
        raise ValueError(f"classification must be one of {CLASSIFICATIONS}, found {classification!r}")
    return value


def _mode(mode):
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: expected one of {MODES}")
    return mode


def grids_for(mode, classification="POST", shadows=False, gradient=False):
    """The set of grid names a render of ``mode`` reads.

    'density' always; 'gradient' for SHADED and ISOSURFACE (and for an optical mode with
    ``gradient=True``, e.g. LIT shaded by the gradient or a gradient-opacity TF); 'light' for
    SHADOWS (or ``shadows=True``: two-pass shadows in another optical mode); 'extinction' and
    'emission' for pre-classification ('PRE') of an optical mode.
    """
    mode, classification = _mode(mode), _classification(classification)
    names = {"density"}
    if mode in SHADING_MODES or (gradient and mode in OPTICAL_MODES):
        names.add("gradient")
    if mode == "SHADOWS" or (shadows and mode in OPTICAL_MODES):
        names.add("light")
    if classification == "PRE" and mode in OPTICAL_MODES:
        names.update(("extinction", "emission"))
    return names


@dataclass
class PreparedGrids:
    """What a scene needs of one volume.

    grids        {name: array}: 'density' (masked: inactive voxels hold ``background``) and the
                 on-demand grids of :func:`grids_for`, all on the chosen level's grid.
    affine       4×4 index → world mm of that level (a Volume's convention).
    report       JSON-serialisable dict for the render report (level, error, sparsity, timings).
    tf           the TF to render this level with (unit distance scaled for the level).
    active_mask  bool (nx, ny, nz) (True = active), or None when every voxel is active.
    background   the value of inactive voxels (zero opacity under ``tf`` for optical modes); also the
                 ``value_offset`` the file stores values relative to (inactive = exactly 0 there).
    level        the pyramid level (0 = the original grid).
    """

    grids: dict
    affine: np.ndarray
    report: dict
    tf: object = None
    active_mask: np.ndarray = None
    background: float = 0.0
    level: int = 0
    scene_units_per_mm: float = DEFAULT_SCENE_UNITS_PER_MM
    source: Volume = field(default=None, repr=False)

    @property
    def index_to_scene(self):
        """diag(s, s, s, 1) @ affine: the Blender object matrix / the reference renderer's index_to_world."""
        s = float(self.scene_units_per_mm)
        return np.diag([s, s, s, 1.0]) @ self.affine

    @property
    def shape(self):
        return tuple(self.grids["density"].shape[:3])

    @property
    def value_offset(self):
        """What the written grid subtracts from every value (= ``background``: inactive voxels store 0)."""
        return float(self.background)

    def volume(self, relative=False):
        """The 'density' grid as a Volume (units, modality, name and metadata of the source); with
        ``relative``, as stored in the file: float32 value − :attr:`value_offset`."""
        src = self.source
        metadata = dict(src.metadata) if src is not None else {}
        metadata.update(lod_level=self.level)
        data = self.grids["density"]
        if relative:
            data = np.asarray(data, dtype=np.float32) - np.float32(self.value_offset)
        return Volume(
            data=data,
            affine=self.affine,
            name=src.name if src is not None else "volume",
            units=src.units if src is not None else "",
            modality=src.modality if src is not None else "",
            metadata=metadata,
        )


# -- grid builders ----------------------------------------------------------------------------------------


def gradient_world(data, affine_mm):
    """Central-difference gradient in value units per mm along world axes, float32 (nx, ny, nz, 3).

    The index-space stencil of core.march.central_difference_gradient (clamp-to-edge), mapped by
    ∇f = A^(−T)·∇_index f with A = affine_mm[:3, :3] — the reference renderer's normals.
    """
    index_gradient = march.central_difference_gradient(np.asarray(data, dtype=np.float32), dtype=np.float32)
    to_world = np.linalg.inv(np.asarray(affine_mm, dtype=np.float64)[:3, :3]).astype(np.float32)
    return np.ascontiguousarray(index_gradient @ to_world)


def light_grid(data, index_to_scene, tf, light_travel, cutting_planes=(), classification="POST", step_voxels=0.5):
    """T_light at every voxel centre (float32), exactly as core.reference's SHADOWS first pass computes it."""
    light = reference.light_volume(data, index_to_scene, tf, light_travel, cutting_planes, classification, step_voxels)
    return light.astype(np.float32)


def classified_grids(data, tf, voxel_size_scene, gradient_mm=None):
    """('emission' c·σ float32 (…, 3), 'extinction' σ float32) from core.transfer.classify_voxels."""
    magnitude = None
    if gradient_mm is not None and tf.gradient_opacity_points is not None:
        magnitude = np.linalg.norm(gradient_mm, axis=-1)
    rgb, extinction = classify_voxels(tf, data, voxel_size_scene, magnitude)
    rgb *= extinction[..., None]
    return rgb, extinction


def _cache_level(cache, volume, chosen):
    """The chosen level (a core.lod.Level), filtering only the chain up to it (cached in ``cache``)."""
    pyramid = cache.get("pyramid")
    if pyramid is None or pyramid[0].data is not volume.data:
        pyramid = lod.build_pyramid(volume.data, volume.affine, levels=0)
    if len(pyramid) <= chosen:
        geometry = lod.level_geometry(volume.shape, volume.affine)
        for geo in geometry[len(pyramid) : chosen + 1]:
            values = lod.downsample(pyramid[-1].data, geo.halved)
            pyramid.append(lod.Level(geo.level, geo.shape, geo.affine, geo.factors, geo.halved, data=values))
    cache["pyramid"] = pyramid
    return pyramid[chosen]


def _cell_ranges(cache, level):
    ranges = cache.setdefault("ranges", {})
    found = ranges.get(level.level)
    if found is None or found.shape != tuple(level.data.shape):
        found = ranges[level.level] = sparsity.CellRanges(level.data)
    return found


def _small_camera(camera, size):
    """The same view at a resolution whose longer side is ``size`` pixels (same framing)."""
    scale = min(1.0, float(size) / max(camera.resolution_x, camera.resolution_y))
    fields = camera.to_dict()
    fields["resolution_x"] = max(1, int(round(camera.resolution_x * scale)))
    fields["resolution_y"] = max(1, int(round(camera.resolution_y * scale)))
    return Camera.from_dict(fields)


def lod_error(
    volume,
    tf,
    level,
    camera,
    mode,
    scene_units_per_mm=DEFAULT_SCENE_UNITS_PER_MM,
    size=ERROR_SIZE,
    cutting_planes=(),
    step_voxels=0.5,
    iso_value=None,
    classification="POST",
    base=None,
):
    """Error of rendering ``level`` (a core.lod.Level) instead of level 0, by the reference at ``size`` px.

    Both renders use the same camera framing and step in each level's own voxels (so the coarse
    level takes fewer samples); LIT is estimated as EMISSION_ABSORPTION. Returns {rmse, max_abs,
    seconds_level0, seconds_level, size: [w, h]}. ``base`` (a dict) keeps the level-0 render between
    calls for the same view.
    """
    small = _small_camera(camera, size)
    ref_mode = "EMISSION_ABSORPTION" if mode == "LIT" else mode
    classification = "POST" if ref_mode not in reference.OPTICAL_MODES else classification
    s = float(scene_units_per_mm)
    scale = np.diag([s, s, s, 1.0])
    # no macrocell skipping: its setup (core.march.Macrocells) costs more than these small renders
    common = dict(
        step_voxels=step_voxels, cutting_planes=cutting_planes, iso_value=iso_value, classification=classification
    )
    key = (ref_mode, small.resolution_x, small.resolution_y, json.dumps(small.to_dict()["matrix_world"]))
    if base is not None and key in base:
        base_result = base[key]
    else:
        cancel.checkpoint(None, "estimating the level of detail's error")
        base_result = reference.render(volume.data, scale @ volume.affine, tf, small, ref_mode, **common)
        if base is not None:
            base[key] = base_result
    base = base_result
    ratio = lod.spacing_ratio(level, volume.affine)
    cancel.checkpoint()
    coarse = reference.render(level.data, scale @ level.affine, lod.tf_for_level(tf, ratio), small, ref_mode, **common)
    difference = coarse.image - base.image
    return {
        "rmse": float(np.sqrt(np.mean(difference**2))),
        "max_abs": float(np.abs(difference).max()),
        "seconds_level0": base.stats["seconds"],
        "seconds_level": coarse.stats["seconds"],
        "samples_level0": base.stats["samples"],
        "samples_level": coarse.stats["samples"],
        "size": [small.resolution_x, small.resolution_y],
        "mode": ref_mode,
    }


# -- prepare ----------------------------------------------------------------------------------------------


def prepare(
    volume,
    tf,
    mode,
    camera=None,
    quality="STANDARD",
    cutting_planes=(),
    crop=None,
    *,
    classification="POST",
    shadows=False,
    gradient=False,
    light_direction=None,
    iso_value=None,
    scene_units_per_mm=DEFAULT_SCENE_UNITS_PER_MM,
    use_lod=True,
    use_sparsity=True,
    background=None,
    dilate=sparsity.DEFAULT_DILATE,
    estimate_error=True,
    error_size=ERROR_SIZE,
    step_voxels=0.5,
    level=None,
    max_error="auto",
    cache=None,
    labels=None,
    label_data=None,
):
    """The grids a render of ``mode`` needs, on the level of detail ``camera`` needs; a :class:`PreparedGrids`.

    volume          core.volume.Volume (3D; render a 4D series one frame at a time).
    tf              core.transfer.TransferFunction (level 0's: its unit distance is in level-0 voxels).
    mode            one of :data:`MODES` (LIT included).
    camera          core.camera.Camera in scene units, or None (then level 0).
    quality         'DRAFT', 'STANDARD' or 'FINAL' (core.lod.choose_level).
    cutting_planes  (point, normal[, inverted]) in scene space (kept side: the normal's).
    crop            4×4 scene matrix of a crop-box Empty (its local unit cube |x|,|y|,|z| ≤ 1 is kept), or None.
    classification  'POST', 'PRE' or 'PREINTEGRATED'.
    shadows, gradient  ask for the light / gradient grid in other optical modes (see :func:`grids_for`).
    light_direction direction the light travels (scene space) for the light grid; None: the camera's view axis.
    iso_value       ISOSURFACE's value (enables its sparsity test).
    use_lod, use_sparsity  switch the level choice / the TF sparsity off (cutting planes still drop voxels); a
                    label map (modality "LABELS", core.labels) stays at level 0: a low-pass pyramid blends labels.
    background      the inactive value (None: the scan's outside value when the TF is zero there and on the
                    band that frees the most voxels, else core.sparsity.choose_background's). It is also
                    the value offset the grids are written relative to (core.vdb.write_prepared), so an
                    inactive voxel reads exactly 0 in the file: what EEVEE reads wherever a grid has no
                    active voxels, whatever its background.
    estimate_error  render level 0 and the chosen level at ``error_size`` px when the level is > 0.
    level           force this pyramid level (clamped to the pyramid) instead of choosing one from the camera.
    max_error       'auto' (:data:`QUALITY_MAX_ERROR` of ``quality``), a number, or None: with a camera, a
                    level whose estimated error exceeds it gives way to the next finer one (each step one
                    more small reference render).
    cache           a dict kept per volume: reuses the pyramid and cell ranges across calls (TF edits).
    labels          (value, index) of the labels of a label map to draw from indicator grids, for renderers that
                    interpolate every grid (Cycles, EEVEE): core.labels.indicator_grids, one per group of labels far
                    apart, named core.labels.indicator_name(group).
    label_data      the label map those labels are read from when it is not ``volume`` itself: the segmentation
                    of an intensity volume that its labels colour (core.labelled), on its voxels; level 0 then.
    """
    use_lod = use_lod and volume.modality != "LABELS" and label_data is None  # (labels are not low-passed)
    if label_data is not None and np.shape(label_data)[:3] != volume.data.shape[:3]:
        raise ValueError(
            f"label_data must be shaped as the volume {volume.data.shape[:3]}, found {np.shape(label_data)}"
        )
    started = time.perf_counter()
    mode, classification = _mode(mode), _classification(classification)
    if volume.data.ndim != 3:
        raise ValueError(f"prepare takes one 3D frame; {volume.name!r} has shape {volume.data.shape}")
    if mode == "ISOSURFACE" and iso_value is None:
        raise ValueError("mode 'ISOSURFACE' needs iso_value")
    cache = {} if cache is None else cache
    timings = {}
    s = float(scene_units_per_mm)
    scale = np.diag([s, s, s, 1.0])

    t0 = time.perf_counter()
    render_options = dict(mode=mode, scene_units_per_mm=s, size=error_size, cutting_planes=cutting_planes)
    render_options.update(step_voxels=step_voxels, iso_value=iso_value, classification=classification)
    bound = QUALITY_MAX_ERROR.get(quality) if max_error == "auto" else max_error
    if level is not None or camera is None or not estimate_error:
        bound = None
    choice = (quality, level, use_lod, bound, estimate_error)
    with cancel.phase(0.0, 0.6, "choosing the level of detail"):
        level_choice = _level(volume, tf, camera, cache, scale, choice, render_options, timings)
    chosen, level_grid, level_tf, level_info, error = level_choice
    timings["level"] = time.perf_counter() - t0
    data = level_grid.data
    index_to_scene = scale @ level_grid.affine

    t = time.perf_counter()
    if classification == "PREINTEGRATED" and mode in OPTICAL_MODES:
        # a segment's two ends must both read exact values when one end is visible: grow by its reach
        spacing = np.linalg.norm(level_grid.affine[:3, :3], axis=0)
        dilate = max(int(dilate), int(np.ceil(step_voxels * float(np.mean(spacing)) / float(spacing.min()) - 1e-9)))
    asked = (mode, classification, camera, cutting_planes, crop, iso_value, light_direction)
    drawn = tuple((int(v), int(i)) for v, i in labels or ())
    request = _Request(*asked, step_voxels, use_sparsity, dilate, drawn, label_data)
    cancel.checkpoint(0.6, "finding the visible voxels")
    kept = _active_voxels(volume, level_grid, level_tf, index_to_scene, cache, request, background)
    mask, background, sparsity_report = kept
    timings["mask"] = time.perf_counter() - t

    t = time.perf_counter()
    needs = grids_for(mode, classification, shadows, gradient)
    cancel.checkpoint(0.75, "making the grids the mode needs")
    grids = _grids(needs, level_grid, index_to_scene, level_tf, mask, background, request)
    timings["grids"] = time.perf_counter() - t

    level_info["error_vs_level0"] = error
    active = int(np.count_nonzero(mask)) if mask is not None else int(data.size)
    timings["total"] = time.perf_counter() - started
    report = dict(mode=mode, classification=classification, grids=sorted(grids), level=level_info)
    report.update(sparsity=sparsity_report, background=float(background), active_voxels=active)
    report.update(voxels=int(data.size), active_fraction=active / max(1, data.size), seconds=timings)
    return PreparedGrids(grids, level_grid.affine, report, level_tf, mask, float(background), chosen, s, volume)


def _level(volume, tf, camera, cache, scale, choice, render_options, timings):
    """(level index, its grid, its transfer function, level report, estimated error) of the level a render
    uses: the footprint rule's (or the forced one), then finer while its error exceeds the bound.
    ``choice`` = (quality, forced level or None, use_lod, error bound or None, estimate_error); the seconds
    spent estimating errors go to ``timings``."""
    quality, level, use_lod, bound, estimate_error = choice
    geometry = lod.level_geometry(volume.shape, volume.affine)
    chosen, level_info = _first_level(volume, camera, quality, geometry, level, use_lod, scale)
    chosen, level_grid, error = _finest_level_within(
        volume, tf, camera, cache, chosen, geometry, level_info, bound, estimate_error, render_options, timings
    )
    ratio = lod.spacing_ratio(level_grid, volume.affine)
    level_tf = lod.tf_for_level(tf, ratio)
    level_info.update(spacing_ratio=ratio, unit_distance_voxels=level_tf.unit_distance_voxels)
    return chosen, level_grid, level_tf, level_info, error


def _first_level(volume, camera, quality, geometry, level, use_lod, scale):
    """The level the footprint rule picks (or the forced one, or 0) and its report."""
    if level is not None:
        chosen = max(0, min(int(level), len(geometry) - 1))
        return chosen, {
            "level": chosen,
            "levels": len(geometry),
            "quality": quality,
            "shape": list(geometry[chosen].shape),
            "factors": list(geometry[chosen].factors),
            "spacing_mm": geometry[chosen].spacing.tolist(),
            "rule": "forced",
        }
    if camera is not None and use_lod:
        return lod.choose_level(volume.shape, scale @ volume.affine, camera, geometry, quality)
    return 0, {
        "level": 0,
        "levels": len(geometry),
        "quality": quality,
        "shape": list(volume.shape),
        "factors": [1.0, 1.0, 1.0],
        "spacing_mm": volume.spacing.tolist(),
        "rule": "no camera" if camera is None else "level of detail off",
    }


def _finest_level_within(
    volume, tf, camera, cache, chosen, geometry, level_info, bound, estimate_error, render_options, timings
):
    """From ``chosen`` towards level 0, the first level whose estimated error (vs level 0) is within ``bound``;
    (level, its grid, its error). Updates ``level_info`` with the levels rejected."""
    error, tried, base = None, [], {}
    o = render_options
    while True:
        cancel.checkpoint()
        level_grid = _cache_level(cache, volume, chosen)
        if chosen == 0:
            error = {"rmse": 0.0, "max_abs": 0.0, "estimated": False}
            break
        if not (estimate_error and camera is not None):
            error = {"estimated": False}
            break
        t = time.perf_counter()
        error = lod_error(
            volume,
            tf,
            level_grid,
            camera,
            o["mode"],
            o["scene_units_per_mm"],
            o["size"],
            o["cutting_planes"],
            o["step_voxels"],
            o["iso_value"],
            o["classification"],
            base,
        )
        error["estimated"] = True
        timings["lod_error"] = timings.get("lod_error", 0.0) + time.perf_counter() - t
        if bound is None or error["rmse"] <= bound:
            break
        tried.append({"level": chosen, "rmse": error["rmse"]})
        chosen -= 1
    if tried:
        level_info.update(
            level=chosen,
            shape=list(geometry[chosen].shape),
            factors=list(geometry[chosen].factors),
            spacing_mm=geometry[chosen].spacing.tolist(),
            rejected=tried,
            rule=level_info["rule"] + f"; coarser levels over the error bound {bound} rejected",
        )
        if "footprints_px" in level_info:
            level_info["footprint_px"] = level_info["footprints_px"][chosen]
    level_info["max_error"] = bound
    return chosen, level_grid, error


@dataclass(frozen=True)
class _Request:
    """What prepare() was asked for beyond the volume and the transfer function."""

    mode: str
    classification: str
    camera: object
    cutting_planes: tuple
    crop: object
    iso_value: object
    light_direction: object
    step_voxels: float
    use_sparsity: bool
    dilate: int
    labels: tuple = ()
    label_data: object = field(default=None, compare=False)  # (an array: not part of equality or the hash)


def _active_voxels(volume, level_grid, level_tf, index_to_scene, cache, request, background):
    """(mask of the voxels that stay active or None, the inactive value, the sparsity report)."""
    mode, dilate, cutting_planes, crop = request.mode, request.dilate, request.cutting_planes, request.crop
    use_sparsity, iso_value = request.use_sparsity, request.iso_value
    data = level_grid.data
    mask, report = None, {"rule": "none"}
    outside = volume.outside_value() if hasattr(volume, "outside_value") else None
    if use_sparsity and (mode in OPTICAL_MODES or mode == "ISOSURFACE"):
        found = sparsity.tf_sparsity(
            data,
            level_tf,
            background,
            dilate,
            _cell_ranges(cache, level_grid),
            iso_value if mode == "ISOSURFACE" else None,
            prefer=outside,
        )
        report = found.report()
        report["dilate"] = int(dilate)
        if found.background is not None:
            mask, background = found.mask, found.background
    if cutting_planes or crop is not None:
        kept = sparsity.cut_mask(data.shape, index_to_scene, cutting_planes, crop, dilate)
        report["cut_active_voxels"] = int(np.count_nonzero(kept))
        mask = kept if mask is None else (mask & kept)
    if background is None:
        background = outside if outside is not None else (float(np.nanmin(data)) if data.size else 0.0)
    return mask, background, report


def _grids(needs, level_grid, index_to_scene, level_tf, mask, background, request):
    """The grids named in ``needs``, inactive voxels set to ``background`` (density) or 0 (the others)."""
    camera, light_direction, cutting_planes = request.camera, request.light_direction, request.cutting_planes
    classification, step_voxels = request.classification, request.step_voxels
    data = level_grid.data
    grids = {"density": data if mask is None else sparsity.masked(data, mask, background)}
    gradient_mm = None
    if "gradient" in needs or ("emission" in needs and level_tf.gradient_opacity_points is not None):
        gradient_mm = gradient_world(data, level_grid.affine)
        if "gradient" in needs:
            grids["gradient"] = gradient_mm
            if mask is not None:
                gradient_mm[~mask] = 0.0
    if "light" in needs:
        if light_direction is None:
            if camera is None:
                raise ValueError("the light grid needs light_direction (or a camera: light along its view axis)")
            light_direction = camera.forward
        light = light_grid(data, index_to_scene, level_tf, light_direction, cutting_planes, classification, step_voxels)
        if mask is not None:
            light[~mask] = 0.0
        grids["light"] = light
    if "emission" in needs:
        voxel_size = float(np.mean(np.linalg.norm(index_to_scene[:3, :3], axis=0)))
        emission, extinction = classified_grids(data, level_tf, voxel_size, gradient_mm)
        if mask is not None:
            emission[~mask] = 0.0
            extinction[~mask] = 0.0
        grids["emission"], grids["extinction"] = emission, extinction
    if request.labels:
        source = data if request.label_data is None else request.label_data
        grids.update(core_labels.indicator_grids(source, request.labels, mask))
    return grids
