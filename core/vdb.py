"""Volume ⇄ OpenVDB: writes a Volume (and extra grids) to a .vdb file and reads .vdb files back, with OpenVDB 12.

write_vdb stores the ORIGINAL values (HU, kT/e, …) as a float32 grid named `grid_name`; NaN and ±Inf
become `background` (and are counted). The grid's transform is the Blender object matrix
diag(s, s, s, 1) @ affine (s = scene_units_per_mm), so OpenVDB's indexToWorld of a voxel centre is
the voxel's position in scene units; OpenVDB keeps matrices in the row-vector convention, hence the
transpose handed to createLinearTransform. Metadata on the grid records units, modality, value
range, original dtype, the affine in mm, the scale and a content hash (vdb_is_current compares it,
so an unchanged volume need not be converted again). Files are written to a temporary file in the
same folder and moved into place with os.replace: a failed write leaves the old file (or none).

Sparsity (core.sparsity / core.prepare): ``active_mask`` (bool, True = active) sets every other voxel to
``background`` before the grid is built, and copyFromArray with tolerance 0 then leaves them inactive
(prune collapses wholly inactive 8³ leaves into tiles), so Cycles, EEVEE and the OSL ray-marcher skip
them and Blender samples them as ``background``: choose a background the TF maps to zero opacity (the
grid records it as ``background`` and the mask's counts as ``active_mask_voxels``). Active voxels whose
value equals ``background`` are stored inactive too; they read the same value. Extra grids take the same
mask (inactive = ``extra_background``, default 0). An extra grid may also be a Volume with its own shape
and affine (e.g. pyramid levels 'density_lod1', …): it is written with its own transform.

OpenVDB refuses linear transforms whose determinant is below about 1e-15, i.e. voxels smaller than
about 1.5e-5 scene units: microscopy (µm) or molecular (Å) data needs a larger scene_units_per_mm.
"""

import errno
import hashlib
import inspect
import json
import os
import shutil
import time

import numpy as np

from . import _deps, atomic, cancel, vdbfile
from .io._common import (
    VDB_MAGIC,
    VolumeReadError,
    check_claimed_size,
    check_file,
    format_bytes,
    stem,
    value_range,
)
from .volume import Volume

FORMAT_TAG = "voxel_optics"
DEFAULT_SCENE_UNITS_PER_MM = 0.001  # Blender's metre scene: 1 mm = 0.001 scene units
_HASH_VERSION = 1


def is_vdb(head):
    return head[:4] == VDB_MAGIC


def scene_matrix(affine_mm, scene_units_per_mm):
    """The 4×4 index → scene-units matrix diag(s, s, s, 1) @ affine (column-vector convention)."""
    s = float(scene_units_per_mm)
    return np.diag([s, s, s, 1.0]) @ np.asarray(affine_mm, dtype=np.float64)


_HASHED = (
    "value_offset",
    "scene_units_per_mm",
    "background",
    "prune_tolerance",
    "grid_name",
    "extra_grids",
    "active_mask",
    "metadata",
    "extra_background",
    "keep_bounds",
    "render_shift_voxels",
)
"""The write options a content hash covers."""


def content_hash(volume, **write_options):
    """A hex digest of the volume's values, dtype, shape, affine, units and the write options (:func:`write_vdb`'s
    named in _HASHED, at write_vdb's defaults where not given).

    Values are hashed slice by slice in x-fastest order and little-endian, so the same content hashes
    the same whatever the array's memory layout.
    """
    unknown = set(write_options) - set(_HASHED)
    if unknown:
        raise TypeError(f"content_hash takes the write options {', '.join(_HASHED)}; found {sorted(unknown)}")
    o = {name: p.default for name, p in inspect.signature(write_vdb).parameters.items() if name in _HASHED}
    o.update(write_options)
    scene_units_per_mm, background, prune_tolerance = o["scene_units_per_mm"], o["background"], o["prune_tolerance"]
    grid_name, extra_grids, active_mask, metadata = o["grid_name"], o["extra_grids"], o["active_mask"], o["metadata"]
    extra_background, keep_bounds, value_offset = o["extra_background"], o["keep_bounds"], o["value_offset"]
    shift = _render_shift(o["render_shift_voxels"])
    digest = hashlib.blake2b(digest_size=20)
    options = {
        "version": _HASH_VERSION,
        "shape": list(volume.data.shape),
        "dtype": volume.data.dtype.str,
        "affine": np.asarray(volume.affine, dtype=np.float64).tolist(),
        "units": volume.units,
        "modality": volume.modality,
        "scene_units_per_mm": float(scene_units_per_mm),
        "background": float(background),
        "prune_tolerance": float(prune_tolerance),
        "grid_name": grid_name,
        "extra_grids": sorted((extra_grids or {}).keys()),
    }
    # options only present when used, so digests of files written without them do not change
    if active_mask is not None:
        options["active_mask"] = int(np.count_nonzero(active_mask))
    if metadata:
        options["metadata"] = _jsonable(metadata)
    if extra_background is not None:
        options["extra_background"] = float(extra_background)
    if keep_bounds and active_mask is not None:
        options["keep_bounds"] = True
    if value_offset:
        options["value_offset"] = float(value_offset)
    if shift is not None:
        options["render_shift_voxels"] = shift
    extras = extra_grids or {}
    for name in sorted(extras):
        if isinstance(extras[name], Volume):
            options.setdefault("extra_affines", {})[name] = np.asarray(extras[name].affine, np.float64).tolist()
    digest.update(json.dumps(options, sort_keys=True).encode())
    arrays = [volume.data] + [_extra_array(extras[name]) for name in sorted(extras)]
    if active_mask is not None:
        arrays.append(np.asarray(active_mask, dtype=np.uint8))
    for array in arrays:
        little = array.dtype.newbyteorder("<")
        for k in range(array.shape[2]):
            digest.update(np.ascontiguousarray(array[:, :, k].T, dtype=little).data)
    return digest.hexdigest()


def _extra_array(item):
    return np.asarray(item.data if isinstance(item, Volume) else item)


def write_vdb(
    volume,
    path,
    scene_units_per_mm=DEFAULT_SCENE_UNITS_PER_MM,
    background=0.0,
    prune_tolerance=0.0,
    grid_name="density",
    extra_grids=None,
    active_mask=None,
    metadata=None,
    extra_background=None,
    keep_bounds=False,
    value_offset=0.0,
    render_shift_voxels=None,
):
    """Writes the volume as a float32 grid (plus extra_grids, {name: array (nx, ny, nz) or (nx, ny, nz, 3), or
    a Volume with its own shape and affine}).

    active_mask      bool (nx, ny, nz), True = active; other voxels become ``background`` and inactive.
    metadata         extra {key: str/int/float/bool} stamped on the value grid (dicts and lists as JSON).
    value_offset     store value − value_offset (subtracted in place on the float32 copy: no extra copy of
                     the volume); stamped as ``value_offset``. The content hash includes it.
    extra_background the background of extra grids (default: ``background``; 0 is usual with a mask).
    keep_bounds      with a mask, keep the 8 corner voxels of the grid active (their own values), so the
                     active bounding box stays the whole grid: EEVEE builds its dense texture over that box
                     and culls froxels by it, so the image then stays identical to the unmasked file's (with
                     a smaller box EEVEE samples its froxels differently near the box: seen here, RMSE 0.017
                     on the chest CT at 64²). Cycles builds its volume mesh from the active voxels: 8 voxels
                     cost it nothing.
    render_shift_voxels (x, y, z) index voxels by which the Blender that will read the file draws voxels away from
                     the centres their transform gives (adapter: compat.grid_render_shift_voxels, half a voxel
                     before 5.0): every grid's transform is written that far back, so Blender draws each voxel
                     where the affine puts it; stamped, undone by read_vdb, in the content hash when non-zero.

    Returns a report: voxel_count, active_voxel_count, nan_count (non-finite values replaced by
    background), seconds, path, grid_names, content_hash, file_bytes, mem_bytes (grid.memUsage()
    summed over the grids written), and with a mask active_mask_voxels.
    """
    openvdb = _deps.openvdb()
    started = time.perf_counter()
    path = os.fspath(path)
    if volume.data.ndim != 3:
        raise ValueError(
            f"write_vdb writes one 3D grid; {volume.name!r} has shape {volume.data.shape} "
            "(write one frame: Volume(data=data[..., t], …))"
        )
    flip = mirrored_axis(volume.affine)
    matrix = scene_matrix(flipped_affine(volume.affine, volume.data.shape, flip), scene_units_per_mm)
    shift = _render_shift(render_shift_voxels)
    transform = _transform(openvdb, matrix, volume, shift)
    if active_mask is not None:
        active_mask = np.asarray(active_mask, dtype=bool)
        if active_mask.shape != volume.data.shape:
            raise ValueError(f"active_mask must be shaped {volume.data.shape}, found {active_mask.shape}")
        active_mask = _flipped(active_mask, flip)
    cancel.checkpoint(0.0, "converting to OpenVDB")
    grid, nan_count = _value_grid(
        openvdb, volume, flip, active_mask, background, value_offset, prune_tolerance, keep_bounds
    )
    cancel.checkpoint(0.4)
    grid.name = grid_name
    grid.transform = transform
    hashed = dict(scene_units_per_mm=scene_units_per_mm, background=background, prune_tolerance=prune_tolerance)
    hashed.update(value_offset=value_offset, render_shift_voxels=render_shift_voxels)
    hashed.update(grid_name=grid_name, extra_grids=extra_grids, active_mask=active_mask, metadata=metadata)
    digest = content_hash(volume, extra_background=extra_background, keep_bounds=keep_bounds, **hashed)
    stamp = _stamp(volume, scene_units_per_mm, background, digest, nan_count, active_mask, flip, metadata)
    if value_offset:
        stamp["value_offset"] = float(value_offset)  # what read_vdb adds back: the argument, whatever metadata says
    if shift is not None:
        stamp["render_shift_voxels"] = json.dumps(shift)  # what read_vdb moves the transform forward by
    for key, value in stamp.items():
        grid[key] = value
    shared_stamp = {
        key: stamp[key]
        for key in ("voxel_optics", "shape", "scene_units_per_mm", "affine_mm", "source_name", "render_shift_voxels")
        if key in stamp
    }
    if flip is not None:
        shared_stamp["index_flipped_axis"] = int(flip)
    extra_bg = background if extra_background is None else float(extra_background)
    grids = [grid] + [
        _extra_grid_of(
            openvdb,
            name,
            item,
            volume,
            flip,
            transform,
            scene_units_per_mm,
            extra_bg,
            shared_stamp,
            active_mask,
            keep_bounds,
        )
        for name, item in (extra_grids or {}).items()
    ]
    cancel.checkpoint(0.5, "writing OpenVDB grids")
    _write_atomically(openvdb, path, grids)
    report = {
        "path": path,
        "voxel_count": int(np.prod(volume.data.shape)),
        "active_voxel_count": int(grid.activeVoxelCount()),
        "nan_count": nan_count,
        "seconds": time.perf_counter() - started,
        "grid_names": [g.name for g in grids],
        "content_hash": digest,
        "file_bytes": os.path.getsize(path),
        "mem_bytes": int(sum(g.memUsage() for g in grids)),
        "background": float(background),
    }
    if active_mask is not None:
        report["active_mask_voxels"] = stamp["active_mask_voxels"]
    return report


def _value_grid(openvdb, volume, flip, active_mask, background, value_offset, prune_tolerance, keep_bounds):
    """The value grid (float32, value − offset, non-finite and masked voxels set to ``background``, pruned) and
    how many non-finite values it replaced."""
    values = np.array(_flipped(volume.data, flip), dtype=np.float32, order="C", copy=True)
    if value_offset:
        values -= np.float32(value_offset)
    nan_count = 0
    if volume.data.dtype.kind == "f":
        bad = ~np.isfinite(values)
        if active_mask is not None:
            bad &= active_mask
        nan_count = int(np.count_nonzero(bad))
        if nan_count:
            values[bad] = background
        del bad
    if active_mask is not None:
        values[~active_mask] = background
    grid = openvdb.FloatGrid(float(background))
    grid.copyFromArray(values, tolerance=float(prune_tolerance))
    grid.prune(float(prune_tolerance))
    if keep_bounds and active_mask is not None:
        _activate_corners(grid, values)
    return grid, nan_count


def _stamp(volume, scene_units_per_mm, background, digest, nan_count, active_mask, flip, metadata):
    """The metadata the value grid carries: what the volume is, where it came from, how it was written."""
    low, high = value_range(volume.data)
    stamp = {
        "voxel_optics": FORMAT_TAG,
        "units": volume.units,
        "modality": volume.modality,
        "value_min": low,
        "value_max": high,
        "original_dtype": volume.data.dtype.name,
        "affine_mm": json.dumps(np.asarray(volume.affine, dtype=np.float64).tolist()),
        "scene_units_per_mm": float(scene_units_per_mm),
        "source_name": volume.name,
        "source_path": str(volume.metadata.get("path", "")),
        "content_hash": digest,
        "shape": tuple(int(n) for n in volume.data.shape),
        "nan_count": nan_count,
        "background": float(background),
    }
    if active_mask is not None:
        stamp["active_mask_voxels"] = int(np.count_nonzero(active_mask))
    if flip is not None:
        stamp["index_flipped_axis"] = int(flip)
    for key, value in (metadata or {}).items():
        stamp[str(key)] = value if isinstance(value, (str, bool, int, float)) else json.dumps(_jsonable(value))
    return stamp


def _extra_grid_of(
    openvdb, name, item, volume, flip, transform, scene_units_per_mm, background, shared_stamp, active_mask, keep_bounds
):
    """An extra grid: an array on the value grid's voxels, or a Volume with its own shape and affine."""
    if not isinstance(item, Volume):
        return _extra_grid(
            openvdb,
            name,
            _flipped(np.asarray(item), flip),
            volume.data.shape,
            transform,
            background,
            shared_stamp,
            active_mask,
            keep_bounds,
        )
    own_flip = mirrored_axis(item.affine)
    own = dict(
        shared_stamp,
        shape=tuple(int(n) for n in item.data.shape[:3]),
        affine_mm=json.dumps(np.asarray(item.affine, dtype=np.float64).tolist()),
    )
    own.pop("index_flipped_axis", None)
    if item.metadata.get("value_offset"):  # stored relative, as the value grid: read_vdb adds it back
        own["value_offset"] = float(item.metadata["value_offset"])
    if own_flip is not None:
        own["index_flipped_axis"] = int(own_flip)
    own_matrix = scene_matrix(flipped_affine(item.affine, item.data.shape[:3], own_flip), scene_units_per_mm)
    return _extra_grid(
        openvdb,
        name,
        _flipped(np.asarray(item.data), own_flip),
        item.data.shape[:3],
        _transform(openvdb, own_matrix, item, _render_shift(json.loads(own.get("render_shift_voxels", "null")))),
        background,
        own,
        None,
    )


PREPARED_GRID_NAMES = {
    "density": "density",
    "gradient": "vo_gradient",
    "light": "vo_light",
    "extinction": "vo_extinction",
    "emission": "vo_emission",
}
"""File grid names of core.prepare's grids (the material's Volume Info / Attribute names)."""


def _prepared_arguments(prepared, pyramid_levels=(), **write_options):
    """(volume, write_vdb keyword arguments) of write_prepared."""
    offset = prepared.value_offset
    extra = {PREPARED_GRID_NAMES.get(name, name): array for name, array in prepared.grids.items() if name != "density"}
    for index, level_volume in enumerate(pyramid_levels, start=1):
        relative = np.asarray(level_volume.data, dtype=np.float32) - np.float32(offset)
        extra[f"density_lod{index}"] = Volume(
            data=relative, affine=level_volume.affine, name=level_volume.name, metadata={"value_offset": offset}
        )
    sparsity = prepared.report.get("sparsity", {})
    stamp = {
        "lod_level": int(prepared.level),
        "value_offset": offset,
        "value_units": prepared.source.units if prepared.source is not None else "",
        "unit_distance_voxels": float(prepared.tf.unit_distance_voxels) if prepared.tf is not None else 1.0,
        "sparsity_rule": str(sparsity.get("rule", "none")),
        "zero_interval": json.dumps(sparsity.get("zero_interval")),
    }
    stamp.update(write_options.pop("metadata", None) or {})
    write_options.setdefault("scene_units_per_mm", prepared.scene_units_per_mm)
    write_options.setdefault("extra_background", 0.0)
    write_options.setdefault("keep_bounds", True)
    write_options.update(background=0.0, extra_grids=extra, active_mask=prepared.active_mask, metadata=stamp)
    return prepared.volume(relative=True), write_options


def write_prepared(prepared, path, pyramid_levels=(), **write_options):
    """Write a core.prepare.PreparedGrids (grid names: :data:`PREPARED_GRID_NAMES`) as the import writes grids:
    values relative to ``prepared.value_offset`` (= its background, so inactive voxels and empty space are
    exactly 0, the grid background 0), 'density' with the active mask, the other grids with the same mask
    (background 0), plus optional extra pyramid levels (Volumes in data units, written relative too, e.g.
    'density_lod1').

    The grids' active bounding box stays the whole grid (``keep_bounds``, so EEVEE's image is unchanged).
    Stamps value_offset, value_units, lod_level, the TF's unit distance and the sparsity rule on the
    value grid. Returns write_vdb's report (its content_hash is :func:`prepared_content_hash`).
    """
    volume, options = _prepared_arguments(prepared, pyramid_levels, **write_options)
    return write_vdb(volume, path, **options)


def prepared_content_hash(prepared, pyramid_levels=(), **write_options):
    """The content hash write_prepared would stamp (name the cache file by it before writing; cheap next to
    a write: one pass over the arrays)."""
    volume, options = _prepared_arguments(prepared, pyramid_levels, **write_options)
    return content_hash(volume, **options)


def vdb_is_current(path, volume, **write_options):
    """True when path is a whole .vdb that write_vdb made from this very volume with the same options (its value
    grid's content_hash is theirs)."""
    if cache_file_problem(path) is not None:
        return False
    grid_name = write_options.get("grid_name", "density")
    grids = _deps.openvdb().readAllGridMetadata(os.fspath(path))
    stored = next((g.metadata.get("content_hash") for g in grids if g.name == grid_name), None)
    return stored is not None and stored == content_hash(volume, **write_options)


def read_vdb_grids(path, scene_units_per_mm=None, untrusted=False):
    """{grid name: Volume} for every grid in a .vdb file (vector grids give (nx, ny, nz, 3) arrays).

    The affine is returned in mm using the file's scene_units_per_mm stamp, else the given value,
    else 0.001 (a Blender metre scene); metadata says which. ``untrusted``: a file someone gave us, not one of
    our cache's (:func:`_read_untrusted`).
    """
    path = check_file(path, "an OpenVDB file")
    with open(path, "rb") as handle:
        head = handle.read(4)
    if not is_vdb(head):
        raise VolumeReadError(path, "an OpenVDB file (magic 0x56444220)", f"first bytes {head!r}")
    try:
        grids, file_metadata = _read_untrusted(path) if untrusted else _deps.openvdb().readAll(path)
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        raise VolumeReadError(path, "a complete, readable OpenVDB file", f"{type(exc).__name__}: {exc}") from exc
    volumes = {}
    for index, grid in enumerate(grids):
        name = grid.name or f"grid{index}"
        volume = _grid_volume(grid, name, path, scene_units_per_mm)
        if volume is not None:
            volume.metadata["file_metadata"] = _jsonable(file_metadata)
            volumes[name] = volume
    if not volumes:
        raise VolumeReadError(path, "at least one grid with voxels", f"grids {[g.name for g in grids]}")
    return volumes


def _read_untrusted(path):
    """(grids, file metadata) of a .vdb file someone gave us: by the built-in reader, which checks every size
    against the file before it allocates, and by OpenVDB's own only for Blosc-compressed grids, which the built-in
    one does not decode — after the built-in one checked the file's structure and each Blosc chunk's sizes
    (vdbfile.check_blosc_structure): OpenVDB's C++ reader allocates what a corrupt size says (20 GB for a 2 kB
    file, found by fuzzing)."""
    try:
        return vdbfile.readAll(path)
    except vdbfile.BloscCompressed:
        openvdb = _deps.openvdb()
        if openvdb is vdbfile:
            raise
        vdbfile.check_blosc_structure(path)  # every size checked first: OpenVDB's reader trusts them
        return openvdb.readAll(path)


def read_vdb(path, grid_name=None, scene_units_per_mm=None, untrusted=False):
    """The first float grid (or grid_name) of a .vdb file as a Volume; metadata['grid_names'] lists all grids.

    Inverse of write_vdb: values come back as the data's own (the stamped ``value_offset`` added back), in
    their original dtype where it holds them exactly, and the affine in mm. ``untrusted`` as read_vdb_grids'.
    """
    volumes = read_vdb_grids(path, scene_units_per_mm, untrusted)
    if grid_name is None:
        grid_name = next((n for n, v in volumes.items() if v.metadata["vdb_value_type"] in ("float", "double")), None)
    if grid_name not in volumes:
        raise VolumeReadError(
            path, f"a float grid{f' named {grid_name!r}' if grid_name else ''}", f"grids {list(volumes)}"
        )
    volume = volumes[grid_name]
    volume.metadata["grid_names"] = list(volumes)
    return volume


def read_vdb_file(path, grid_name=None, scene_units_per_mm=None):
    """A .vdb file a user imports (core.io's OpenVDB reader): :func:`read_vdb` with every size checked before it
    is allocated. The extension's own cache files, which it wrote, are read by OpenVDB directly."""
    return read_vdb(path, grid_name, scene_units_per_mm, untrusted=True)


def mirrored_axis(affine):
    """2 (the k axis) when the affine mirrors space (det < 0, e.g. a map with swapped axes), else None.

    Cycles renders nothing for a grid whose transform mirrors (seen here: a CCP4 map with i↔j swapped
    rendered black, the same map with its axes permuted rendered), so write_vdb stores such volumes with
    that index axis reversed (world positions unchanged) and stamps ``index_flipped_axis``; read_vdb
    reverses it back.
    """
    return 2 if np.linalg.det(np.asarray(affine, dtype=np.float64)[:3, :3]) < 0 else None


def flipped_affine(affine, shape, axis):
    """The affine of the same volume indexed with ``axis`` reversed (i′ = n − 1 − i); ``affine`` when axis is None."""
    affine = np.asarray(affine, dtype=np.float64)
    if axis is None:
        return affine
    flip = np.eye(4)
    flip[axis, axis] = -1.0
    flip[axis, 3] = shape[axis] - 1
    return affine @ flip


def _flipped(array, axis):
    return array if axis is None else np.flip(array, axis=axis)


def _render_shift(shift):
    """A render shift as a list of 3 floats, or None for none."""
    if shift is None:
        return None
    shift = [float(v) for v in shift]
    if len(shift) != 3 or not all(np.isfinite(shift)):
        raise ValueError(f"render_shift_voxels must be 3 finite numbers, found {shift}")
    return shift if any(shift) else None


def _transform(openvdb, matrix, volume, shift=None):
    """OpenVDB's linear transform of an index → scene matrix; with ``shift`` (index voxels) one that puts index
    i where ``matrix`` puts i − shift (Blender, drawing it at i + shift, then draws it where matrix says)."""
    if shift is not None:
        back = np.eye(4)
        back[:3, 3] = -np.asarray(shift)
        matrix = matrix @ back
    try:
        return openvdb.createLinearTransform(matrix.T.tolist())
    except (ValueError, RuntimeError, ArithmeticError) as exc:
        voxel = np.linalg.norm(matrix[:3, :3], axis=0)
        raise ValueError(
            f"OpenVDB refuses the transform of {volume.name!r}: voxel size {voxel.tolist()} scene "
            f"units ({exc}); OpenVDB needs voxels larger than about 1.5e-5 scene units, so "
            "raise scene_units_per_mm for microscopic or atomic data"
        ) from exc


def _activate_corners(grid, values):
    """Set the 8 corner voxels of ``values`` active in ``grid`` (keeps the active bounding box the whole grid)."""
    accessor = grid.getAccessor()
    shape = values.shape[:3]
    for i in (0, shape[0] - 1):
        for j in (0, shape[1] - 1):
            for k in (0, shape[2] - 1):
                value = values[i, j, k]
                accessor.setValueOn((i, j, k), tuple(float(v) for v in value) if np.ndim(value) else float(value))


def _extra_grid(openvdb, name, array, shape, transform, background, stamp, active_mask=None, keep_bounds=False):
    array = np.asarray(array)
    shape = tuple(shape)
    if array.shape[:3] != shape or array.ndim not in (3, 4) or (array.ndim == 4 and array.shape[3] != 3):
        raise ValueError(f"extra grid {name!r} must be shaped {shape} or {shape + (3,)}, found {array.shape}")
    values = np.array(array, dtype=np.float32, order="C", copy=True)
    if values.ndim == 3:
        values[~np.isfinite(values)] = background
        if active_mask is not None:
            values[~active_mask] = background
        grid = openvdb.FloatGrid(float(background))
        grid.copyFromArray(values)
        grid.prune(0.0)
        if keep_bounds and active_mask is not None:
            _activate_corners(grid, values)
    else:
        values[~np.isfinite(values)] = 0.0 if active_mask is not None else background
        if active_mask is not None:
            values[~active_mask] = 0.0
        grid = openvdb.Vec3SGrid()
        grid.copyFromArray(values)
        grid.prune((0.0, 0.0, 0.0))
        if keep_bounds and active_mask is not None:
            _activate_corners(grid, values)
    grid.name = name
    grid.transform = transform
    for key, value in stamp.items():
        grid[key] = value
    return grid


class CacheWriteError(OSError):
    """A .vdb file could not be written whole (a read-only or full folder, a file-size limit): nothing was left
    behind. Its message (``strerror``, what str() gives) names the file and the folder."""

    def __str__(self):
        return str(self.strerror)


def _write_atomically(openvdb, path, grids):
    """Write the grids whole or not at all (core.atomic), checking that every grid's bytes reached the disk."""
    folder, name = os.path.split(os.path.abspath(path))

    def write(temporary):
        openvdb.write(temporary, grids=grids)
        try:
            vdbfile.check_complete(temporary)
        except vdbfile.CorruptFile as exc:  # OpenVDB's writer says nothing when the disk takes no more
            free = shutil.disk_usage(folder).free
            raise CacheWriteError(
                errno.ENOSPC,
                f"{name} was cut short while writing in {folder}: its disk has {format_bytes(free)} free (a full "
                "disk, or a file-size limit)",
                path,
            ) from exc

    try:
        atomic.write_whole(path, write)
    except CacheWriteError:
        raise
    except OSError as exc:
        raise CacheWriteError(exc.errno, f"cannot write {name} in {folder}: {exc.strerror or exc}", path) from exc


def cache_file_problem(path, digest=None):
    """What is wrong with a .vdb file this extension wrote, as a phrase ("is missing", "cannot be read …", …), or
    None when it is whole and (with ``digest``, the prefix of a content hash its name carries) holds what its name
    says: its value grid's ``cache_key`` stamp (the frames of a series share their name's), where it has one,
    or its ``content_hash`` starts with it. Reads the file's structure and metadata, not its voxels."""
    path = os.fspath(path)
    if not os.path.exists(path):
        return "is missing"
    try:
        vdbfile.check_complete(path)
        grids = _deps.openvdb().readAllGridMetadata(path)
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        return f"cannot be read ({type(exc).__name__}: {exc})"
    stamps = [dict(g.metadata) for g in grids]
    ours = [m for m in stamps if m.get("voxel_optics") == FORMAT_TAG and "content_hash" in m]
    if not ours:
        return "was not written by Voxel Optics (no voxel_optics stamp on its grids)"
    keys = [str(m["cache_key"]) for m in ours if m.get("cache_key")]
    named = [*keys, *(str(m["content_hash"]) for m in ours)]
    if digest and keys and not any(key.startswith(digest) for key in named):
        return f"holds other content than its name says (stamped {keys[0][:16]})"
    return None  # (values files of earlier versions carry no cache_key: their name's digest is another hash)


def _data_values(stored, value_type, metadata):
    """The data's own values from a grid's stored ones: + the stamped ``value_offset`` (write_vdb stores
    value − offset), then in the stamped ``original_dtype`` where that holds them exactly. Casting before adding
    the offset would wrap every value below the offset (−3331 as uint16 is 62205)."""
    if value_type not in ("float", "double"):
        return stored
    offset = float(metadata.get("value_offset") or 0.0)
    data = stored
    if offset:
        data = np.add(stored, stored.dtype.type(offset), dtype=stored.dtype)
    original = metadata.get("original_dtype")
    if not original or original == data.dtype.name:
        return data
    try:
        target = np.dtype(original)
    except TypeError:
        return data
    if target.kind in "iub" and data.size:
        if not np.isfinite(data).all():
            return data
        info = np.iinfo(target) if target.kind in "iu" else None
        if info is not None and (data.min() < info.min or data.max() > info.max):
            return data
        if not np.array_equal(data, np.rint(data)):
            return data
    elif target.kind not in "iubf":
        return data
    return data.astype(target)


def _grid_volume(grid, name, path, scene_units_per_mm):
    """A Volume of one grid (None for grid types that hold no values on voxels, e.g. point data)."""
    metadata = {key: _jsonable(value) for key, value in grid.metadata.items()}
    value_type = grid.valueTypeName
    dtypes = {
        "float": np.float32,
        "double": np.float64,
        "int32": np.int32,
        "int64": np.int64,
        "bool": np.bool_,
        "vec3s": np.float32,
        "vec3d": np.float64,
        "vec3i": np.int32,
    }
    if value_type not in dtypes:
        return None
    if "shape" in metadata and metadata.get("voxel_optics") == FORMAT_TAG:
        shape, start = tuple(int(n) for n in metadata["shape"]), (0, 0, 0)
    else:
        if grid.activeVoxelCount() == 0:
            return None
        low, high = grid.evalActiveVoxelBoundingBox()
        start = tuple(int(v) for v in low)
        shape = tuple(int(hi) - int(lo) + 1 for lo, hi in zip(low, high))
    shape_full = shape + ((3,) if value_type.startswith("vec3") else ())
    # a dense copy of the active box: a few tiles may span kilometres of voxels (fuzzing found one)
    check_claimed_size(path, shape_full, np.dtype(dtypes[value_type]).itemsize, None, f"grid {name!r}'s active box")
    data = np.empty(shape_full, dtype=dtypes[value_type])
    data[...] = grid.background
    grid.copyToArray(data, ijk=start)
    stamped = metadata.get("scene_units_per_mm")
    if stamped:
        scale, scale_source = float(stamped), "file"
    elif scene_units_per_mm:
        scale, scale_source = float(scene_units_per_mm), "argument"
    else:
        scale, scale_source = DEFAULT_SCENE_UNITS_PER_MM, "assumed (Blender metre scene)"
    transform = grid.transform
    origin = np.array(transform.indexToWorld(start))
    matrix = np.eye(4)
    for axis in range(3):
        step = list(start)
        step[axis] += 1
        matrix[:3, axis] = np.array(transform.indexToWorld(tuple(step))) - origin
    matrix[:3, 3] = origin
    shift = metadata.get("render_shift_voxels")
    if shift:  # written half a voxel back for an older Blender's drawing (write_vdb): the affine has it forward
        forward = np.eye(4)
        forward[:3, 3] = np.asarray(json.loads(shift), dtype=np.float64)
        matrix = matrix @ forward
    affine = np.diag([1.0 / scale] * 3 + [1.0]) @ matrix
    flip = metadata.get("index_flipped_axis")
    if flip is not None and start == (0, 0, 0):  # written reversed along that axis (a mirroring affine)
        data = np.ascontiguousarray(np.flip(data, axis=int(flip)))
        affine = flipped_affine(affine, shape, int(flip))
    if "affine_mm" in metadata and start == (0, 0, 0):
        stamped_affine = np.array(json.loads(metadata["affine_mm"]), dtype=np.float64)
        tolerance = 1e-5 * np.abs(stamped_affine[:3, :3]).max()
        if stamped_affine.shape == (4, 4) and np.allclose(stamped_affine, affine, rtol=1e-5, atol=tolerance):
            affine = stamped_affine  # the exact float64 stamp (grid metadata floats are single precision)
    data = _data_values(data, value_type, metadata)
    if data.dtype == np.bool_:
        data = data.view(np.uint8)
    metadata.update(
        {
            "reader": "openvdb",
            "path": path,
            "vdb_grid": name,
            "vdb_value_type": value_type,
            "scene_units_per_mm": scale,
            "scene_units_source": scale_source,
            "index_start": list(start),
        }
    )
    return Volume(
        data=data,
        affine=affine,
        name=str(metadata.get("source_name") or stem(path)),
        units=str(metadata.get("units", "")),
        modality=str(metadata.get("modality", "")),
        metadata=metadata,
    )


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
