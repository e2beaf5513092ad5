"""An OME-Zarr volume's pyramid level, chosen from the camera: read again at the level the scene camera needs.

An OME-Zarr (core.io.ome_zarr) is read one level at a time and only where the scene looks: its crop box, and not
the chunks that the scene's cutting planes cut away entirely. Imported with level −1 ("the camera's"), the import
reads the finest level within the voxel budget; :func:`match_camera` then picks the level by core.lod's rule —
the coarsest whose finest voxel projects to at most a pixel (half a pixel at FINAL quality) at the volume's
nearest depth — never finer than the budget allows, and reads it, with the planes in force, when it is not the
level (or the planes) the volume holds. The import operator does it once the camera is framed, a render spec
after staging its camera and planes, and the panel's Match Level to Camera after the camera or a plane moved.
"""

import json
import os

import numpy as np

from ..core import lod
from ..core import spec as core_spec
from ..core.io import ome_zarr as core_ome_zarr
from . import importing
from .classification import rebuild_material
from .paths import cache_dir
from .progress import Progress
from .scene_camera import core_camera
from .volume_object import cutting_planes, grid_facts, store_histogram, write_frames


def loaded(obj):
    """What the volume holds of its OME-Zarr (the reader's ``pyramid`` facts, the planes used), or None."""
    text = obj.data.voxel_optics.pyramid_json
    return json.loads(text) if text else None


def store(obj, volume, planes=None):
    """Record the pyramid facts of the Volume just read (core.io.ome_zarr's metadata) on ``obj``."""
    facts = dict(
        volume.metadata["pyramid"], planes=[[list(map(float, p)), list(map(float, n))] for p, n in planes or []]
    )
    obj.data.voxel_optics.pyramid_json = json.dumps(facts)
    return facts


def _options(obj):
    settings = obj.data.voxel_optics
    recorded = importing.recorded_options(obj)
    return settings.source_path, importing.ImportOptions.of_spec(
        core_spec.InputSpec(path=settings.source_path, **recorded)
    )


def planes_in_mm(scene, obj):
    """The scene's cutting planes (crop boxes as six) as (point, normal) in the file's millimetres."""
    from ..nodes.osl_material import scene_planes

    found = cutting_planes(scene)
    if not found:
        return []
    scale = grid_facts(obj)["scene_units_per_mm"]
    to_local = np.linalg.inv(np.array(obj.matrix_world, dtype=np.float64))
    result = []
    for point, normal in scene_planes(found):
        local = to_local @ np.append(point, 1.0)
        result.append((local[:3] / scale, np.array(obj.matrix_world, dtype=np.float64)[:3, :3].T @ normal))
    return result


def camera_level(scene, obj, quality="STANDARD"):
    """(level, facts) the scene camera needs of the volume's OME-Zarr, capped by the voxel budget."""
    source, options = _options(obj)
    pyramid = core_ome_zarr.open_pyramid(source)
    base = pyramid.levels[0]
    crop = options.crop()
    region = core_ome_zarr.level_region(pyramid, 0, crop)
    scale = grid_facts(obj)["scene_units_per_mm"]
    shift = np.eye(4)
    shift[:3, 3] = [lo for lo, _ in region]  # level 0's voxels of the crop box → the world, where the object is
    level0_to_world = np.array(obj.matrix_world, dtype=np.float64) @ np.diag([scale] * 3 + [1.0]) @ base.affine @ shift
    shape = [hi - lo for lo, hi in region]
    wanted, facts = lod.choose_level(shape, level0_to_world, core_camera(scene), pyramid.levels, quality)
    budget, rule = core_ome_zarr.choose_level(pyramid, None, crop, options.max_voxels or None, options.downsample)
    chosen = max(wanted, budget)
    facts.update(
        camera_level=wanted,
        budget_level=budget,
        level=chosen,
        rule=facts["rule"] if chosen == wanted else f"{facts['rule']}: level {wanted}, but {rule} is level {budget}",
    )
    return chosen, facts


def match_camera(context, obj, quality=None, use_planes=True, rebuild=True):
    """Read the volume's OME-Zarr again at the level the scene camera needs and with the scene's cutting planes
    (``use_planes``: False where they move, as in a sweep), when that is not what it holds; returns {"level",
    "previous", "changed", "rule", …}. A volume imported at a fixed level keeps it (only the planes may change
    what is read). ``rebuild``: apply its mode again (False when the caller does that next). ValueError (nothing
    changed) when it cannot: not an OME-Zarr volume, the store gone, no camera, label colours on it."""
    settings = obj.data.voxel_optics
    held = loaded(obj)
    if held is None:
        raise ValueError(f"{obj.name} was not read from an OME-Zarr pyramid: it has no levels to choose from")
    if settings.label_colouring_json:
        raise ValueError(
            f"{obj.name} is coloured by a label map on its voxels: clear its label colours to read another level"
        )
    source, options = _options(obj)
    if not os.path.isdir(core_ome_zarr.root_of(source)):
        raise ValueError(f"{obj.name}: its OME-Zarr {source} is gone: nothing read again")
    quality = quality or (settings.quality if settings.quality in lod.QUALITY_FOOTPRINT_PX else "STANDARD")
    if options.level >= 0:
        level, facts = options.level, {"rule": "the level asked for at import"}
    else:
        level, facts = camera_level(context.scene, obj, quality)
    planes = planes_in_mm(context.scene, obj) if use_planes else []
    planes_json = [[list(map(float, p)), list(map(float, n))] for p, n in planes]
    result = {"level": level, "previous": held["level"], "rule": facts["rule"], "changed": False}
    if level == held["level"] and planes_json == held.get("planes", []):
        settings.pyramid_json = json.dumps(dict(held, rule=facts["rule"]))  # (why it holds this level now)
        return result
    options.level = level
    scale = grid_facts(obj)["scene_units_per_mm"]
    with Progress(context, f"{obj.name}: reading level {level}", 2) as progress:
        volume = importing.read_source(source, options, planes)
        progress.step(f"read {volume.shape} ({volume.metadata['pyramid']['chunks_read']} chunks)")
        path, written, report = write_frames(volume, cache_dir(context), scale, settings.prune_tolerance)
        progress.step("converted to OpenVDB")
    data, classify = obj.data, obj.data.voxel_optics_classify
    before = {name: getattr(settings, name) for name in _SWAPPED} | {"filepath": data.filepath}
    histogram = classify.histogram_json
    try:
        data.filepath = settings.values_path = path
        settings.value_offset = settings.grid_offset = report["value_offset"]
        settings.voxel_size = volume.mean_spacing * scale
        settings.affine_json = json.dumps((np.diag([scale] * 3 + [1.0]) @ volume.affine).tolist())
        settings.grid_shape = tuple(int(n) for n in volume.data.shape[:3])
        data.grids.unload()
        data.grids.load()
        store_histogram(obj, volume.data[..., 0] if volume.data.ndim == 4 else volume.data)
        facts_read = store(obj, volume, planes)
        if rebuild:
            rebuild_material(context, obj)
    except BaseException:  # the volume as it was: its grids, its facts, its material
        for name, value in before.items():
            setattr(data if name == "filepath" else settings, name, value)
        classify.histogram_json = histogram
        data.grids.unload()
        data.grids.load()
        for new_path in written:
            if os.path.exists(new_path):
                os.remove(new_path)
        raise
    result.update(
        changed=True,
        chunks_read=facts_read["chunks_read"],
        chunks_skipped=facts_read["chunks_skipped"],
        shape=list(volume.shape),
    )
    return result


_SWAPPED = ("values_path", "value_offset", "grid_offset", "voxel_size", "affine_json", "grid_shape", "pyramid_json")


def describe(obj):
    """Lines for the panel: the level held and the voxels read of it, the chunks read (and how many were empty or
    cut away); [] for other volumes."""
    held = loaded(obj)
    if held is None:
        return []
    shape = held["levels"][held["level"]]["shape"]
    read = [hi - lo for lo, hi in held["region"]]
    of = "" if read == shape else f" of {' × '.join(map(str, shape))}"
    lines = [
        f"Level {held['level']} of {len(held['levels'])}: {' × '.join(map(str, read))} voxels{of}",
        f"{held['chunks_read']} of {held['chunks_in_level']} chunks read"
        + (f", {held['chunks_missing']} empty" if held.get("chunks_missing") else "")
        + (f", {held['chunks_skipped']} cut away" if held["chunks_skipped"] else ""),
    ]
    return lines


def is_pyramid_volume(obj):
    return obj is not None and obj.type == "VOLUME" and bool(obj.data.voxel_optics.pyramid_json)
