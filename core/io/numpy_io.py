"""Reads NumPy arrays (.npy, and .npz with a named array) with numpy, indexed [i, j, k] as stored.

Pickled (object) arrays are refused (allow_pickle=False). An .npz may carry an `affine` (4×4, mm)
or a `spacing` (3, mm) array beside the volume; otherwise the `spacing` option or 1 mm is used.
"""

import os
import zipfile

import numpy as np

from ..volume import Volume
from ._common import (
    VolumeReadError,
    check_array,
    check_claimed_size,
    check_file,
    check_spacing,
    diagonal_affine,
    read_head,
    stem,
    to_native,
    value_range,
)

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK\x03\x04"
SIDE_ARRAYS = ("affine", "spacing")


def read(path, array_name=None, spacing=None):
    """The .npy array, or the .npz member `array_name` (default: its only 3D/4D array), as a Volume."""
    path = check_file(path, "a NumPy .npy or .npz file")
    head = read_head(path, 6, decompress=False)
    affine, source, extra = None, "default 1 mm", {}
    if head.startswith(NPY_MAGIC):
        with open(path, "rb") as handle:
            shape, dtype = _header(handle, path)
            available = os.path.getsize(path) - handle.tell()
        check_claimed_size(path, shape, dtype.itemsize, available, "the .npy header")
        data = _load(path, lambda: np.load(path, allow_pickle=False))
    elif head.startswith(ZIP_MAGIC):
        data, affine, source, extra = _read_npz(path, array_name)
    else:
        raise VolumeReadError(path, "a NumPy file (magic \\x93NUMPY, or a zip for .npz)", f"first bytes {head!r}")
    if data.dtype.fields is not None:
        raise VolumeReadError(path, "a plain numeric array", f"structured dtype {data.dtype}")
    data = check_array(to_native(data), path)
    if spacing is not None:
        affine, source = diagonal_affine(check_spacing(spacing, path)), "option"
    elif affine is None:
        affine = diagonal_affine((1.0, 1.0, 1.0))
    low_high = value_range(data)
    metadata = {"reader": f"numpy {np.__version__}", "spacing_source": source, "value_range": list(low_high), **extra}
    if data.ndim == 4:
        metadata["frame_count"] = int(data.shape[3])
    return Volume(data=data, affine=affine, name=stem(path), metadata=metadata)


def _load(path, load):
    try:
        return load()
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise VolumeReadError(
            path, "a complete NumPy array without pickled objects", f"{type(exc).__name__}: {exc}"
        ) from exc


def _read_npz(path, array_name):
    """(array, affine or None, spacing source, metadata) of an .npz archive."""
    archive = _load(path, lambda: np.load(path, allow_pickle=False))
    with archive:
        names = list(archive.files)
        if array_name is None:
            volumes = [n for n in names if n not in SIDE_ARRAYS and len(_member_shape(archive, n)) >= 3]
            if len(volumes) != 1:
                raise VolumeReadError(
                    path, "one 3D array, or array_name to pick one", f"arrays {names} ({len(volumes)} of them 3D or 4D)"
                )
            array_name = volumes[0]
        elif array_name not in names:
            raise VolumeReadError(path, f"an array named {array_name!r}", f"arrays {names}")
        info = archive.zip.getinfo(array_name + ".npy")
        with archive.zip.open(info) as member:
            shape, dtype = _header(member, path)
            available = info.file_size - member.tell()  # the zip's inflated size: what reading can yield
        check_claimed_size(path, shape, dtype.itemsize, available, f"the header of {array_name!r}")
        data = _load(path, lambda: archive[array_name])
        affine, source = None, "default 1 mm"
        if "affine" in names and array_name != "affine":
            affine = np.asarray(_load(path, lambda: archive["affine"]), dtype=np.float64)
            if affine.shape != (4, 4):
                raise VolumeReadError(path, "an 'affine' array of shape (4, 4)", f"shape {affine.shape}")
            source = "npz 'affine'"
        elif "spacing" in names and array_name != "spacing":
            affine = diagonal_affine(check_spacing(_load(path, lambda: archive["spacing"]), path))
            source = "npz 'spacing'"
    return data, affine, source, {"array_name": array_name, "npz_arrays": names}


def _member_shape(archive, name):
    """The shape of an .npz member from its .npy header, without reading its data."""
    with archive.zip.open(name + ".npy") as member:
        return _header(member, archive.zip.filename)[0]


def _header(stream, path):
    """(shape, dtype) from the .npy header at the stream's position, which ends after the header."""
    try:
        version = np.lib.format.read_magic(stream)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read_header(stream)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise VolumeReadError(path, "a NumPy array header", f"{type(exc).__name__}: {exc}") from exc
    return shape, dtype
