"""Turns a core Volume into a Blender Volume object (via a cached .vdb) and applies its stored classification and mode."""
import hashlib
import json
import os

import bpy
import numpy as np

from ..core import transfer as core_transfer
from ..core import vdb as core_vdb
from ..nodes import modes


def vdb_path_for(volume, cache_dir):
    """A cache file name unique to the volume's source and content (never beside the user's data)."""
    digest = hashlib.sha1()
    digest.update(str(volume.metadata.get("source_path", volume.name)).encode("utf-8"))
    digest.update(np.ascontiguousarray(volume.data).view(np.uint8)[: 1 << 20].tobytes())
    digest.update(repr((volume.data.shape, str(volume.data.dtype), volume.affine.tolist())).encode())
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in volume.name)[:40] or "volume"
    return os.path.join(cache_dir, f"{safe}-{digest.hexdigest()[:12]}.vdb")


def create_volume_object(context, volume, cache_dir, scene_units_per_mm=0.001, tf=None):
    """Write the .vdb (if not cached), make the Volume datablock and object, link, select; returns (object, report).

    On any failure, everything made here (datablocks and a newly written .vdb) is removed again.
    """
    os.makedirs(cache_dir, exist_ok=True)
    path = vdb_path_for(volume, cache_dir)
    wrote_file = not os.path.exists(path)
    data = obj = None
    try:
        if wrote_file:
            report = core_vdb.write_vdb(volume, path, scene_units_per_mm=scene_units_per_mm)
        else:
            report = {"cached": True}
        data = bpy.data.volumes.new(volume.name)
        data.filepath = path
        data.grids.load()
        if not data.grids.is_loaded:
            raise RuntimeError(f"Blender could not load the grids of {path}: {data.grids.error_message}")
        settings = data.voxel_optics
        settings.is_voxel_optics = True
        settings.source_path = str(volume.metadata.get("source_path", ""))
        settings.units, settings.modality = volume.units, volume.modality
        settings.value_min, settings.value_max = volume.value_range
        settings.voxel_size = volume.mean_spacing * scene_units_per_mm
        index_to_scene = np.diag([scene_units_per_mm] * 3 + [1.0]) @ volume.affine
        settings.affine_json = json.dumps(index_to_scene.tolist())
        if tf is None:
            tf = core_transfer.default_for(volume.modality, volume.value_range, volume.data)
        tf.name = tf.name if tf.name else volume.name
        settings.transfer_function_json = json.dumps(tf.to_dict())
        obj = bpy.data.objects.new(volume.name, data)
        context.collection.objects.link(obj)
        for other in context.view_layer.objects.selected:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        apply_material(obj, context.scene)
        return obj, report
    except BaseException:
        if obj is not None:
            bpy.data.objects.remove(obj)
        if data is not None:
            bpy.data.volumes.remove(data)
        if wrote_file and os.path.exists(path):
            os.remove(path)
        raise


def transfer_function(obj):
    return core_transfer.TransferFunction.from_dict(json.loads(obj.data.voxel_optics.transfer_function_json))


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
    return modes.build_material(obj, transfer_function(obj), mode, cutting_planes(scene))


def voxel_optics_volumes(scene):
    return [ob for ob in scene.objects if ob.type == "VOLUME" and ob.data.voxel_optics.is_voxel_optics]
