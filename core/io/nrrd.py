"""Reads NRRD volumes (.nrrd, and .nhdr with detached data; raw, gzip, bzip2 and ascii encodings) with pynrrd.

World space is the header's own: `space directions` are the index axes' vectors and `space origin`
the first voxel's centre, kept in the space the file names (LPS for 'left-posterior-superior', RAS
for 'right-anterior-superior', …; metadata['space'] says which). Files with only `spacings` get an
axis-aligned affine. `space units` other than mm are converted to mm. One non-spatial axis (a list
or time axis) is moved last, giving a 4D series. NRRD has no modality field: a signed array whose
minimum looks like CT air is taken as CT in HU and metadata says it was guessed.
"""

import zlib

import numpy as np

from ..volume import Volume
from ._common import (
    VolumeReadError,
    check_array,
    check_claimed_size,
    check_file,
    looks_like_ct,
    mm_per_unit,
    read_head,
    stem,
    to_native,
    value_range,
)

NRRD_MAGIC = b"NRRD000"

#: NRRD `space` names → the three-letter name of the world frame.
SPACE_NAMES = {
    "right-anterior-superior": "RAS",
    "ras": "RAS",
    "left-anterior-superior": "LAS",
    "las": "LAS",
    "left-posterior-superior": "LPS",
    "lps": "LPS",
    "right-anterior-superior-time": "RAS",
    "ras-time": "RAS",
    "left-anterior-superior-time": "LAS",
    "las-time": "LAS",
    "left-posterior-superior-time": "LPS",
    "lps-time": "LPS",
}
SPATIAL_KINDS = {"domain", "space"}


def _check_size(path, header, sizes):
    """The voxels the header claims, held to the memory limit before pynrrd inflates or allocates them (its own
    check compares a raw file's size with them, but only after a gzip or bzip2 stream is inflated)."""
    itemsize = next((n for names, n in TYPE_BYTES if str(header.get("type", "")).strip() in names), None)
    if itemsize is not None:  # an unknown type: pynrrd says so when it reads
        check_claimed_size(path, sizes, itemsize, None, "the NRRD header's sizes")


TYPE_BYTES = (  # the NRRD format's type names (teem's nrrdTypeNames and their aliases) and their sizes
    (("signed char", "int8", "int8_t", "uchar", "unsigned char", "uint8", "uint8_t"), 1),
    (("short", "short int", "signed short", "signed short int", "int16", "int16_t"), 2),
    (("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"), 2),
    (("int", "signed int", "int32", "int32_t", "uint", "unsigned int", "uint32", "uint32_t", "float"), 4),
    (("longlong", "long long", "long long int", "signed long long", "signed long long int", "int64", "int64_t"), 8),
    (("ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t", "double"), 8),
)


def read(path):
    """The NRRD file (attached or detached data) as a Volume."""
    import nrrd

    path = check_file(path, "an NRRD file")
    head = read_head(path, 8, decompress=False)
    if not head.startswith(NRRD_MAGIC):
        raise VolumeReadError(path, "an NRRD header (magic 'NRRD000x')", f"first bytes {head!r}")
    try:
        header = nrrd.read_header(_header_lines(path))
    except (nrrd.NRRDError, OSError, ValueError, UnicodeDecodeError) as exc:
        raise VolumeReadError(path, "a valid NRRD header", f"{type(exc).__name__}: {exc}") from exc
    sizes = [int(n) for n in header.get("sizes", [])]
    _check_size(path, header, sizes)
    try:
        if "data file" in header or "datafile" in header:  # read with the UTF-8 header: the name may be non-ASCII
            data = nrrd.read_data(header, None, path, index_order="F")
        else:
            data, header = nrrd.read(path, index_order="F")
    except FileNotFoundError as exc:
        raise VolumeReadError(path, f"its detached data file {header.get('data file')!r}", "no such file") from exc
    except (nrrd.NRRDError, OSError, ValueError, EOFError, zlib.error) as exc:
        raise VolumeReadError(
            path,
            f"{header.get('encoding', 'raw')} data for sizes {sizes} of type {header.get('type')!r}",
            f"{type(exc).__name__}: {exc}",
        ) from exc
    affine, space, axes_order = _affine(header, path)
    data = check_array(to_native(np.transpose(data, axes_order)), path)
    low_high = value_range(data)
    sample_units = header.get("sample units", "")
    is_ct = not sample_units and looks_like_ct(data, low_high)
    metadata = {
        "reader": f"pynrrd {nrrd.__version__}",
        "space": space,
        "nrrd_space": header.get("space", ""),
        "encoding": header.get("encoding", ""),
        "sizes": sizes,
        "kinds": list(header.get("kinds", [])),
        "value_range": list(low_high),
    }
    if "data file" in header or "datafile" in header:
        metadata["data_file"] = header.get("data file", header.get("datafile"))
    if is_ct:
        metadata["modality_source"] = "guessed from the value range"
    if data.ndim == 4:
        metadata["frame_count"] = int(data.shape[3])
    modality = "CT" if is_ct else ""
    if any(str(key).startswith("Segment") and str(key).endswith("_LabelValue") for key in header):
        modality, is_ct, metadata["modality_source"] = "LABELS", False, "3D Slicer segmentation fields"
    return Volume(
        data=data,
        affine=affine,
        name=stem(path),
        units=sample_units or ("HU" if is_ct else ""),
        modality=modality,
        metadata=metadata,
    )


def _header_lines(path):
    """The header's lines up to the blank line, decoded as UTF-8 (pynrrd alone drops non-ASCII characters)."""
    lines = []
    with open(path, "rb") as handle:
        for line in handle:
            text = line.decode("utf-8", errors="replace")
            lines.append(text)
            if not text.strip():
                break
    return lines


def _affine(header, path):
    """(affine in mm, space name, axis order that puts the 3 spatial axes first)."""
    sizes = [int(n) for n in header["sizes"]]
    ndim = len(sizes)
    directions = header.get("space directions")
    kinds = list(header.get("kinds", ["domain"] * ndim))
    if directions is not None:
        directions = np.asarray(directions, dtype=np.float64)
        spatial = [axis for axis in range(ndim) if np.all(np.isfinite(directions[axis]))]
    else:
        spatial = [axis for axis in range(ndim) if kinds[axis] in SPATIAL_KINDS]
    other = [axis for axis in range(ndim) if axis not in spatial]
    if len(spatial) != 3 or len(other) > 1:
        raise VolumeReadError(
            path, "3 spatial axes (and at most one list or time axis)", f"sizes {sizes} with kinds {kinds}"
        )
    affine = np.eye(4)
    if directions is not None:
        if directions.shape[1] != 3:
            raise VolumeReadError(path, "a 3D world space", f"space dimension {directions.shape[1]}")
        affine[:3, :3] = directions[spatial].T
        origin = header.get("space origin")
        if origin is not None:
            affine[:3, 3] = np.asarray(origin, dtype=np.float64)
    else:
        spacings = header.get("spacings")
        if spacings is not None:
            affine[:3, :3] = np.diag([float(spacings[axis]) for axis in spatial])
    space_units = header.get("space units")
    if space_units:
        affine[:3, :] *= np.array([[mm_per_unit(unit, path)] for unit in space_units])
    space_field = header.get("space", "")
    space = SPACE_NAMES.get(space_field.lower(), space_field)
    return affine, space, spatial + other
