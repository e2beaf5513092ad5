"""Writing a volume's missing or damaged cache files again (adapter/grid_files.py says which): the values from the
source file (or the sample) with the options the import recorded, the prepared grids by applying the volume's mode.
When the source is gone, or reads as other values than it did, :class:`GridFileError` says what to do.
"""

import os

import bpy

from ..core import spec as core_spec
from ..core import vdb as core_vdb
from . import importing, ome_zarr
from .classification import rebuild_material
from .grid_files import describe, file_problem, is_sample, problems, source_available, values_paths
from .volume_object import frame_paths, voxel_optics_volumes, write_frames


class GridFileError(RuntimeError):
    """A volume's grid file is missing or damaged and cannot be rebuilt (its source is gone, or changed)."""


def rebuild(context, obj):
    """Write the volume's missing or damaged files again; returns what was rebuilt (paths), [] if nothing was wrong.
    Raises GridFileError (nothing changed) when the values cannot be rebuilt: the source is gone or changed."""
    found = problems(obj)
    if not found:
        return []
    paths = values_paths(obj)
    rebuilt = []
    if any(path in paths for path, _ in found):
        rebuilt += _rebuild_values(context, obj, paths, found)
    in_use = bpy.path.abspath(obj.data.filepath)
    if in_use not in paths and file_problem(in_use):
        if os.path.exists(in_use):
            os.remove(in_use)  # damaged: the prepared grids are written again under the same name
        rebuild_material(context, obj)  # (the volume's mode applied again: its prepared grids with it)
        rebuilt.append(bpy.path.abspath(obj.data.filepath))
    obj.data.grids.unload()
    obj.data.grids.load()
    return rebuilt


def _rebuild_values(context, obj, paths, found):
    settings = obj.data.voxel_optics
    source = settings.source_path
    if not source_available(source):
        raise GridFileError(describe(obj, found))
    prune = settings.prune_tolerance
    if is_sample(source):
        spec_input = core_spec.InputSpec(path=source)
        volume = importing.sample_volume(*spec_input.sample)
        scale = core_vdb.DEFAULT_SCENE_UNITS_PER_MM
    else:
        recorded = importing.recorded_options(obj)
        options = importing.ImportOptions.of_spec(core_spec.InputSpec(path=source, **recorded))
        held = ome_zarr.loaded(obj)  # an OME-Zarr: the level and the planes it was read at, not the import's
        if held is not None:
            options.level = held["level"]
        volume = importing.read_source(source, options, held["planes"] if held else None)
        scale = options.scene_scale(volume)
    expected = frame_paths(volume, os.path.dirname(paths[0]), scale, prune)
    if [os.path.basename(p) for p in expected] != [os.path.basename(p) for p in paths]:
        raise GridFileError(
            f"{obj.name}: the grid file {os.path.basename(found[0][0])} {found[0][1]}, and its source {source} has "
            "changed since it was imported (it reads as other values): import it again"
        )
    for path in paths:
        if file_problem(path) and os.path.exists(path):
            os.remove(path)  # damaged: written again under the same name
    _, written, _ = write_frames(volume, os.path.dirname(paths[0]), scale, prune)
    return written


def check_all(context):
    """Rebuild every damaged volume of the open file that can be; returns the sentences for those that cannot."""
    unfixable = []
    for scene in bpy.data.scenes:
        for obj in voxel_optics_volumes(scene):
            try:
                with context.temp_override(scene=scene):  # (its mode is applied in its own scene)
                    for path in rebuild(bpy.context, obj):
                        print(f"Voxel Optics: {obj.name}: rebuilt {path}", flush=True)
            except (GridFileError, importing.IMPORT_ERRORS) as error:
                unfixable.append(str(error))
                print(f"Voxel Optics: {error}", flush=True)
    return unfixable
