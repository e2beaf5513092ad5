"""A Voxel Optics Volume object: made from a core Volume (via a cached .vdb), its values, facts, transfer function,
histogram, material and prepared grids."""

import errno
import json
import os

import bpy
import numpy as np

from .. import compat
from ..core import _deps, cancel
from ..core import channels as core_channels
from ..core import labels as core_labels
from ..core import overlay as core_overlay
from ..core import prepare as core_prepare
from ..core import transfer as core_transfer
from ..core import vdb as core_vdb
from ..core.volume import Volume
from ..nodes import modes


def _channel_grids(volume):
    """A multichannel volume's grids beyond the first: each channel stored relative to its own outside value (so
    that its empty space is 0, as the value grid's), the offset stamped for read_vdb to add back."""
    offsets = volume.outside_values()
    return {
        core_channels.grid_name(c): Volume(
            data=volume.data[..., c].astype(np.float32) - np.float32(offsets[c]),
            affine=volume.affine,
            name=volume.name,
            metadata={"value_offset": float(offsets[c])},
        )
        for c in range(1, len(volume.channels))
    }


def _value_grid_volume(volume):
    """The Volume the value grid holds: the volume itself, or a multichannel volume's first channel."""
    if not volume.is_multichannel:
        return volume
    return Volume(volume.data[..., 0], volume.affine, volume.name, volume.units, volume.modality, volume.metadata)


def vdb_path_for(volume, cache_dir, scene_units_per_mm, prune_tolerance=0.0):
    """A cache file name unique to the volume's content and scale (never beside the user's data)."""
    digest = core_vdb.content_hash(
        _value_grid_volume(volume),
        scene_units_per_mm=scene_units_per_mm,
        background=volume.outside_value(),
        prune_tolerance=prune_tolerance,
        render_shift_voxels=compat.grid_render_shift_voxels(),
        **({"extra_grids": _channel_grids(volume)} if volume.is_multichannel else {}),
    )[:16]
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in volume.name)[:40] or "volume"
    return os.path.join(cache_dir, f"{safe}-{digest}.vdb")


def _frames(volume):
    """A 3D or multichannel volume as itself; a 4D series as one 3D Volume per frame (last axis)."""
    if volume.data.ndim == 3 or volume.is_multichannel:
        return [volume]
    return [
        Volume(
            data=volume.data[..., t],
            affine=volume.affine,
            name=volume.name,
            units=volume.units,
            modality=volume.modality,
            metadata=volume.metadata,
        )
        for t in range(volume.data.shape[3])
    ]


def frame_paths(volume, cache_dir, scene_units_per_mm, prune_tolerance=0.0):
    """The cache files of the volume's values: `<name>-<digest>.vdb`, or for a series `<name>-<digest>_0001.vdb`, …"""
    frames = _frames(volume)
    base = vdb_path_for(frames[0], cache_dir, scene_units_per_mm, prune_tolerance)[:-4]
    return [base + ".vdb"] if len(frames) == 1 else [f"{base}_{t + 1:04d}.vdb" for t in range(len(frames))]


def write_frames(volume, cache_dir, scene_units_per_mm, prune_tolerance=0.0):
    """Write the .vdb file(s) not already in the cache whole; returns (first path, paths newly written, report).

    Grids store value − offset, the offset being the scan's outside value (core.volume.Volume.outside_value):
    empty space is then exactly 0, which is what every renderer reads where a grid has no active voxels
    (EEVEE ignores a grid's background value: seen here), and pruning removes it. A cached file that is damaged
    or holds other content than its name says (core.vdb.cache_file_problem) is written again; a file that cannot
    be written raises core.vdb.CacheWriteError with what to do (and leaves nothing behind).
    """
    try:
        os.makedirs(cache_dir, exist_ok=True)
    except OSError as error:
        raise _advised(error, f"cannot make the cache folder {cache_dir}: {error.strerror}") from error
    frames = _frames(volume)
    offset = frames[0].outside_value()
    paths = frame_paths(volume, cache_dir, scene_units_per_mm, prune_tolerance)
    key = name_digest(paths[0])  # every frame carries the name's digest: core.vdb.cache_file_problem checks it
    written, report = [], {"cached": True, "nan_count": 0, "frames": len(frames), "value_offset": offset}
    try:
        for n, (frame, path) in enumerate(zip(frames, paths)):
            if core_vdb.cache_file_problem(path, key) is None:
                continue
            metadata = {"value_offset": offset, "value_units": frame.units, "cache_key": key}
            channels = {}
            if frame.is_multichannel:  # one file, one grid per channel (core.channels.grid_name)
                channels = {"extra_grids": _channel_grids(frame)}
                metadata.update(channel_names=list(frame.channels), channel_offsets=frame.outside_values())
            with cancel.phase(n / len(frames), (n + 1) / len(frames)):  # (a series' frames share the progress)
                frame_report = core_vdb.write_vdb(
                    _value_grid_volume(frame),
                    path,
                    scene_units_per_mm=scene_units_per_mm,
                    value_offset=offset,
                    prune_tolerance=prune_tolerance,
                    metadata=metadata,
                    render_shift_voxels=compat.grid_render_shift_voxels(),  # this Blender draws voxels there
                    **channels,
                )
            written.append(path)
            report["cached"] = False
            report["nan_count"] += frame_report.get("nan_count", 0)
            report["active_voxel_count"] = frame_report.get("active_voxel_count")
    except core_vdb.CacheWriteError as error:
        _remove(written)
        raise _advised(error) from error
    except BaseException:
        _remove(written)
        raise
    return paths[0], written, report


def name_digest(path):
    """The content-hash prefix in a cache file's name (`<name>-<digest>[_0001].vdb`)."""
    stem = os.path.splitext(os.path.basename(path))[0]
    if stem[-5:-4] == "_" and stem[-4:].isdigit():
        stem = stem[:-5]
    digest = stem.rsplit("-", 1)[-1]
    return digest if len(digest) == 16 and all(c in "0123456789abcdef" for c in digest) else None


def _remove(paths):
    for path in paths:
        if os.path.exists(path):
            os.remove(path)


def _advised(error, what=None):
    """A cache write's failure (an OSError) as the user reads it: what failed (``what``, else the error's own
    message), and what to do — free space, or move the cache with the preference."""
    full = error.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
    remedy = "Free space there, or choose" if full else "Choose"
    message = f"{what or error}. {remedy} another Cache Folder (Preferences › Add-ons › Voxel Optics)"
    return core_vdb.CacheWriteError(error.errno, message, error.filename)


def create_volume_object(
    context, volume, cache_dir, scene_units_per_mm=0.001, tf=None, prune_tolerance=0.0, frames_written=None
):
    """Write the .vdb (if not cached), make the Volume datablock and object, link, select; returns (object, report).

    ``frames_written``: what :func:`write_frames` returned when the files were written beforehand (in a worker
    thread: adapter.jobs). A 4D series becomes a VDB sequence whose frame range is the series; a multichannel
    volume one file of a grid per channel, classified by ``tf`` when it is a core.channels.Channels (else each
    channel's automatic colour map and window). On any failure,
    everything made here (datablocks and newly written .vdb files) is removed again.
    """
    data = obj = None
    path, written, report = frames_written or write_frames(volume, cache_dir, scene_units_per_mm, prune_tolerance)
    try:
        data = bpy.data.volumes.new(volume.name)
        data.filepath = path
        data.render.precision = "FULL"  # the default HALF quantises values (at 1000, to steps of 0.5)
        data.render.clipping = 0.0  # the default 0.001 would empty every voxel below it (negative potentials)
        data.grids.load()  # before it becomes a sequence: an unevaluated sequence would look for frame 0
        if not data.grids.is_loaded:
            raise RuntimeError(f"Blender could not load the grids of {path}: {data.grids.error_message}")
        if report["frames"] > 1:
            data.is_sequence = True
            data.frame_duration = report["frames"]
            data.frame_start = 1
        settings = data.voxel_optics
        settings.is_voxel_optics = True
        settings.source_path = str(volume.metadata.get("path", ""))
        settings.units, settings.modality = volume.units, volume.modality
        settings.value_min, settings.value_max = volume.value_range
        settings.value_offset = settings.grid_offset = report["value_offset"]
        settings.values_path = path
        settings.prune_tolerance = prune_tolerance
        settings.voxel_size = volume.mean_spacing * scene_units_per_mm
        index_to_scene = np.diag([scene_units_per_mm] * 3 + [1.0]) @ volume.affine
        settings.affine_json = json.dumps(index_to_scene.tolist())
        settings.grid_shape = tuple(int(n) for n in volume.data.shape[:3])
        label_table = volume.metadata.get("label_table")  # a label map (core.labels): its table, not a preset
        multichannel = None
        if volume.is_multichannel:  # one TF per channel (stored with its rows by adapter.channels below)
            given = isinstance(tf, core_channels.Channels)
            multichannel = tf if given else core_channels.default_channels(volume.data, volume.channels)
            tf = multichannel.tfs[0]
        automatic = tf is None and label_table is None
        if label_table is not None:  # (stored with its rows by adapter.labels once the object exists)
            label_table = core_labels.LabelTable.from_json(label_table)
            tf = core_labels.transfer_function(label_table, on="VALUE")
        elif automatic:
            tf = core_transfer.default_for(volume.modality, volume.value_range, volume.data)
        settings.transfer_function_json = json.dumps(tf.to_dict())
        classify = data.voxel_optics_classify  # the Classify menu names the function in use
        if automatic:
            classify.preset, classify.automatic_choice = "AUTOMATIC", describe_transfer_function(tf)
            classify.automatic_rule = tf.metadata.get("rule", "")
        if tf.value_range[1] > tf.value_range[0]:  # Min/Max read in the data's units (they read 0…1 for a CT in HU)
            classify.window_min, classify.window_max = tf.value_range
        else:
            classify.preset = tf.name if tf.name in core_transfer.PRESETS else "CUSTOM"
        obj = bpy.data.objects.new(volume.name, data)
        store_histogram(obj, volume.data[..., 0] if multichannel else volume.data)  # the Classify panel draws it
        if label_table is not None:
            from . import labels as label_rows

            label_rows.store_table(obj, label_table)  # its JSON, the Classify menu's line, the panel's rows
        if multichannel is not None:
            from . import channels as channel_rows

            channel_rows.store(obj, multichannel, volume.outside_values())
        context.collection.objects.link(obj)
        for other in context.view_layer.objects.selected:
            if other is not None:  # (an object removed since the view layer's last update)
                other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        apply_material(obj, context.scene)
        report["path"] = path
        return obj, report
    except BaseException:
        if obj is not None:
            bpy.data.objects.remove(obj)
        if data is not None:
            bpy.data.volumes.remove(data)
        for written_path in written:
            if os.path.exists(written_path):
                os.remove(written_path)
        raise


def transfer_function(obj):
    """The volume's transfer function as stored (its Opacity Scale not applied: see :func:`optical_tf`)."""
    return core_transfer.TransferFunction.from_dict(json.loads(obj.data.voxel_optics.transfer_function_json))


def optical_tf(obj):
    """The transfer function the marchers render (engine, OSL): the stored one with the volume's Opacity Scale
    applied to its extinction, as the node materials apply it (their Scale input)."""
    return transfer_function(obj).scaled(obj.data.voxel_optics.opacity_scale)


def cutting_planes(scene):
    """(empty, kind, inverted) for every cutting plane and crop box in the scene."""
    found = []
    for ob in scene.objects:
        if ob.type == "EMPTY" and ob.voxel_optics_plane.is_cutting_plane:
            kind = "BOX" if ob.empty_display_type == "CUBE" else "PLANE"
            found.append((ob, kind, ob.voxel_optics_plane.inverted))
    return found


def apply_material(obj, scene):
    """Rebuild the object's material from its stored transfer function and mode, with the scene's cutting planes."""
    settings = obj.data.voxel_optics
    mode = settings.mode if settings.mode in modes.NATIVE_MODES else "EMISSION_ABSORPTION"
    engine = settings.engine if settings.engine in ("CYCLES", "EEVEE") else "CYCLES"
    multichannel = None
    if settings.channels_json:
        from . import channels as channel_rows

        multichannel = channel_rows.material_inputs(obj)
    return modes.build_material(
        obj,
        transfer_function(obj),
        mode,
        cutting_planes(scene),
        engine=engine,
        preclassified=settings.classification == "PRE" and settings.engine == engine and multichannel is None,
        channels=multichannel,
    )


def describe_transfer_function(tf):
    """'mri_t1_head over 0 … 178': the TF's name and value window, as the Classify menu shows it."""
    low, high = tf.value_range
    return f"{tf.name} over {low:.4g} … {high:.4g}" + (f" {tf.units}" if tf.units else "")


def voxel_optics_volumes(scene):
    return [ob for ob in scene.objects if ob.type == "VOLUME" and ob.data.voxel_optics.is_voxel_optics]


def grid_path(obj):
    """The .vdb of the volume's values, as imported (the prepared file in use is obj.data.filepath)."""
    settings = obj.data.voxel_optics
    return bpy.path.abspath(settings.values_path or obj.data.filepath)


def values_volume(obj):
    """The imported values as a core Volume in the data's own units (affine in mm)."""
    return core_vdb.read_vdb(grid_path(obj), grid_name="density")  # read_vdb adds the stamped offset back


_PREPARE_CACHES = {}  # values file → core.prepare cache (pyramid, cell ranges): reused across TF edits


def prepare_grids(
    source,
    tf,
    mode,
    cache_dir,
    voxel_size,
    camera=None,
    quality="STANDARD",
    classification="POST",
    labels=None,
    label_source=None,
):
    """The bpy-free part of :func:`use_prepared` (a worker thread may run it: adapter.jobs): the grids ``mode``
    needs under ``tf`` from the values file ``source`` (core.prepare: TF-aware sparsity, level of detail from
    ``camera``, gradient/light/pre-classified grids only on demand, a label map's indicator grids for ``labels`` —
    read from the values file ``label_source`` when another label map colours this volume, adapter.labelled),
    written into ``cache_dir`` unless a whole copy is there; (PreparedGrids, its file, whether this call wrote it).
    Stops at a checkpoint when cancelled."""
    volume = core_vdb.read_vdb(source, grid_name="density")  # read_vdb adds the stamped offset back
    scale = voxel_size / volume.mean_spacing
    if len(_PREPARE_CACHES) > 4:
        _PREPARE_CACHES.clear()
    prepared = core_prepare.prepare(
        volume,
        tf,
        mode,
        camera=camera,
        quality=quality,
        classification=classification,
        scene_units_per_mm=scale,
        cache=_PREPARE_CACHES.setdefault(source, {}),
        labels=labels,
        label_data=None if label_source is None else core_vdb.read_vdb(label_source, grid_name="density").data,
    )
    stem = os.path.splitext(os.path.basename(source))[0]
    shift = compat.grid_render_shift_voxels()  # where this Blender draws voxels: written back by it
    digest = core_vdb.prepared_content_hash(prepared, render_shift_voxels=shift)[:16]
    path = os.path.join(cache_dir, f"{stem}-prepared-{digest}.vdb")
    wrote = core_vdb.cache_file_problem(path, name_digest(path)) is not None  # absent, or damaged: (re)written
    if wrote:
        try:
            core_vdb.write_prepared(prepared, path, render_shift_voxels=shift)
        except core_vdb.CacheWriteError as error:
            raise _advised(error) from error
    return prepared, path, wrote


def use_prepared(
    obj,
    tf,
    mode,
    cache_dir,
    camera=None,
    quality="STANDARD",
    classification="POST",
    computed=None,
    labels=None,
    label_source=None,
):
    """Point `obj` at the grids `mode` needs under `tf` (:func:`prepare_grids`, or ``computed``: what it returned
    in a worker thread); returns prepare's report.

    Cutting planes are not baked in: they stay live in the material. A 4D sequence keeps its full grids.
    """
    settings = obj.data.voxel_optics
    if obj.data.is_sequence:
        use_values_only(obj)
        return {"prepared": False, "why": "a 4D sequence renders its imported frames"}
    prepared, path, _ = computed or prepare_grids(
        grid_path(obj), tf, mode, cache_dir, settings.voxel_size, camera, quality, classification, labels, label_source
    )
    if bpy.path.abspath(obj.data.filepath) != path:
        obj.data.filepath = path
        obj.data.grids.load()
        if not obj.data.grids.is_loaded:
            raise RuntimeError(f"Blender could not load the grids of {path}: {obj.data.grids.error_message}")
    settings.grid_offset = prepared.value_offset
    report = {"prepared": True, **prepared.report}
    settings.prepare_report_json = json.dumps(report, default=str)
    return report


def use_values_only(obj):
    """Point `obj` back at its imported values (what OSL and the Voxel Optics engine read)."""
    settings = obj.data.voxel_optics
    if settings.values_path and bpy.path.abspath(obj.data.filepath) != settings.values_path:
        obj.data.filepath = settings.values_path
        obj.data.grids.load()
    settings.grid_offset = settings.value_offset


HISTOGRAM_BINS = 128


def active_volume(context):
    """The Voxel Optics volume the user works on: the active object when it is one; when the active object is a
    cutting plane or crop box, the volume it was added to cut (else the scene's first); else None."""
    obj = context.active_object
    if obj is not None and obj.type == "VOLUME" and obj.data.voxel_optics.is_voxel_optics:
        return obj
    if obj is not None and obj.type == "EMPTY" and obj.voxel_optics_plane.is_cutting_plane:
        volumes = voxel_optics_volumes(context.scene)
        target = context.scene.objects.get(obj.get("voxel_optics_target", ""))
        return target if target in volumes else (volumes[0] if volumes else None)
    return None


def grid_facts(obj):
    """What the .vdb's stamp says: shape (nx, ny, nz), scene_units_per_mm, voxel counts (no voxel data read)."""
    openvdb = _deps.openvdb()
    grids = openvdb.readAllGridMetadata(grid_path(obj))
    grid = next((g for g in grids if g.name == "density"), grids[0])
    meta = dict(grid.metadata)
    low, high = meta.get("file_bbox_min", (0, 0, 0)), meta.get("file_bbox_max", (-1, -1, -1))
    shape = tuple(int(n) for n in meta.get("shape", [h - lo + 1 for lo, h in zip(low, high)]))
    scale = float(f"{float(meta.get('scene_units_per_mm', 0.001)):.7g}")  # stamped in single precision
    return {
        "shape": shape,
        "voxel_count": int(np.prod(shape)),
        "active_voxel_count": int(meta.get("file_voxel_count", 0)),
        "scene_units_per_mm": scale,
    }


def index_to_world(obj):
    """4×4: voxel index (i, j, k, 1) → world (the volume's index→scene matrix, then the object's transform)."""
    index_to_scene = np.array(json.loads(obj.data.voxel_optics.affine_json), dtype=np.float64)
    return np.array(obj.matrix_world, dtype=np.float64) @ index_to_scene


def world_box(obj):
    """(low, high) corners of the axis-aligned world box around the volume's voxel cells."""
    shape = np.array(obj.data.voxel_optics.grid_shape, dtype=np.float64)
    corners = np.array(
        [[i, j, k, 1.0] for i in (-0.5, shape[0] - 0.5) for j in (-0.5, shape[1] - 0.5) for k in (-0.5, shape[2] - 0.5)]
    )
    world = (corners @ index_to_world(obj).T)[:, :3]
    return world.min(axis=0), world.max(axis=0)


def overlapping_volumes(scene, obj):
    """The other Voxel Optics volumes of the scene whose world boxes overlap ``obj``'s (co-registered scans do)."""
    low, high = world_box(obj)
    found = []
    for other in voxel_optics_volumes(scene):
        if other is not obj:
            a, b = world_box(other)
            if np.all(a < high) and np.all(low < b):
                found.append(other)
    return found


def store_histogram(obj, data=None):
    """Count the volume's values (128 bins over its range) into its classify settings; returns the histogram."""
    data = values_volume(obj).data if data is None else data
    settings = obj.data.voxel_optics
    value_range = (settings.value_min, settings.value_max) if settings.value_max > settings.value_min else None
    hist = core_overlay.histogram(data, HISTOGRAM_BINS, value_range)
    obj.data.voxel_optics_classify.histogram_json = json.dumps(hist)
    return hist


def histogram(obj):
    text = obj.data.voxel_optics_classify.histogram_json
    return json.loads(text) if text else None


def transfer_spec_tf(obj, tf_spec, base_dir="."):
    """The TF a core.spec.TransferSpec gives for this volume (reads the voxel values only if a window needs them)."""
    data = values_volume(obj).data if tf_spec.needs_data() else None
    return tf_spec.transfer_function(base_dir, data)
