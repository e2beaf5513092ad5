"""Reads NIfTI-1/NIfTI-2 volumes (.nii, .nii.gz; 3D and 4D) with nibabel.

World space is the file's RAS+ millimetres: the sform when its code is set, else the qform, else the
pixdim scaling (NIfTI's own order of preference, as nibabel's get_best_affine); lengths stored in
metres or microns (xyzt_units) are converted to mm. scl_slope/scl_inter are applied when set.
NIfTI has no modality field: a signed array whose minimum looks like CT air is taken as CT in HU,
anything else as MR (the format's usual content), and metadata says it was guessed.
"""

import io
import os

import numpy as np

from .. import cancel
from ..channels import MAX_CHANNELS
from ..volume import Volume
from ._common import (
    GZIP_MAGIC,
    VolumeReadError,
    check_array,
    check_claimed_size,
    check_file,
    looks_like_ct,
    mm_per_unit,
    read_head,
    stem,
    value_range,
)

NIFTI1_MAGICS = (b"n+1\0", b"ni1\0")
NIFTI2_MAGICS = (b"n+2\0", b"ni2\0")
NIFTI_INTENT_LABEL = 1002  # the header's intent_code of a label map (core.labels)


def is_nifti(head):
    """True when the first bytes (≥ 348, decompressed) carry a NIfTI-1 or NIfTI-2 magic."""
    return head[344:348] in NIFTI1_MAGICS or head[4:8] in NIFTI2_MAGICS


SLAB_BYTES = 32 << 20
"""Voxels are read in slabs of about this size along the last axis (a quarter of a second each here), with a
cancel checkpoint between them (core.cancel): a 2 GiB .nii.gz inflating for 14 s stops within a second."""


def _read_in_slabs(proxy):
    """nibabel's array proxy as an array, read slab by slab along its last axis (in file order for gzip)."""
    shape = tuple(proxy.shape)
    if len(shape) < 3 or int(np.prod(shape, dtype=np.int64)) * proxy.dtype.itemsize <= SLAB_BYTES:
        return np.asanyarray(proxy)
    per_index = int(np.prod(shape[:-1], dtype=np.int64)) * proxy.dtype.itemsize
    step = max(1, SLAB_BYTES // per_index)
    cancel.checkpoint(0.0, "reading voxels")
    first = np.asanyarray(proxy[..., :step])
    data = np.empty(shape, dtype=first.dtype, order="F")
    data[..., :step] = first
    for start in range(step, shape[-1], step):
        cancel.checkpoint(start / shape[-1], "reading voxels")
        data[..., start : start + step] = np.asanyarray(proxy[..., start : start + step])
    return data


def read(path, channels=False):
    """The NIfTI file as a Volume (4D files keep their frames on the last axis). A 5D file whose 4th axis is 1
    (NIfTI's vector layout: x, y, z, t = 1, components) reads as a multichannel volume (core.channels), and so does
    a 4D file with ``channels`` (its 4th axis channels, not time)."""
    import nibabel

    path = check_file(path, "a NIfTI file")
    head = read_head(path, 540)
    if not is_nifti(head):
        raise VolumeReadError(
            path,
            "a NIfTI header (magic 'n+1' at byte 344, or 'n+2' at byte 4)",
            f"bytes {head[344:348]!r} at 344 and {head[4:8]!r} at 4",
        )
    try:
        image = nibabel.load(path, mmap=False, keep_file_open=True)  # (open between slabs: gzip reads on)
        header = image.header
    except Exception as exc:  # nibabel raises ImageFileError, OSError, ValueError or EOFError
        raise VolumeReadError(path, "a NIfTI header nibabel reads", f"{type(exc).__name__}: {exc}") from exc
    _check_size(path, header, read_head(path, 2, decompress=False) == GZIP_MAGIC)
    zero_pixdims = _zero_pixdims(path, head)
    try:
        data = _read_in_slabs(image.dataobj)
    except Exception as exc:  # nibabel raises ImageFileError, OSError, ValueError or EOFError
        raise VolumeReadError(
            path, f"a complete NIfTI file of shape {_header_shape(path)}", f"{type(exc).__name__}: {exc}"
        ) from exc
    if data.ndim == 5 and data.shape[3] == 1 and data.shape[4] > 1:  # (x, y, z, 1, c): a vector per voxel
        data, channels = data[:, :, :, 0, :], True
    data = check_array(data, path)
    channel_names = ()
    if channels:
        if data.ndim != 4:
            raise VolumeReadError(path, "a 4th axis of channels (channels=True)", f"shape {data.shape}")
        if data.shape[3] > MAX_CHANNELS:
            raise VolumeReadError(path, f"at most {MAX_CHANNELS} channels", f"{data.shape[3]} on the 4th axis")
        channel_names = tuple(f"channel {c + 1}" for c in range(data.shape[3]))
    space_unit, time_unit = header.get_xyzt_units()
    scale_mm = mm_per_unit(space_unit if space_unit != "unknown" else "", path, default=1.0)
    sform_code, qform_code = int(header["sform_code"]), int(header["qform_code"])
    affine = np.array(header.get_best_affine(), dtype=np.float64)
    affine[:3, :] *= scale_mm
    low_high = value_range(data)
    is_ct = looks_like_ct(data, low_high)
    metadata = {
        "reader": f"nibabel {nibabel.__version__}",
        "nifti_version": 2 if head[4:8] in NIFTI2_MAGICS else 1,
        "space": "RAS",
        "affine_source": "sform" if sform_code else ("qform" if qform_code else "pixdim"),
        "sform_code": header.get_value_label("sform_code"),
        "qform_code": header.get_value_label("qform_code"),
        "xyzt_units": [space_unit, time_unit],
        "stored_dtype": str(header.get_data_dtype()),
        "description": header["descrip"].item().decode("latin-1").strip("\0 "),
        "modality_source": "guessed from the value range" if is_ct else "guessed from the format",
        "value_range": list(low_high),
    }
    if zero_pixdims and metadata["affine_source"] != "sform":  # nibabel set them to 1 mm, with a word on stderr
        metadata["warnings"] = [f"the header's pixdim along {axis} is 0: 1 mm used" for axis in zero_pixdims]
    slope, intercept = header.get_slope_inter()
    if slope is not None:
        metadata["scl_slope"], metadata["scl_inter"] = float(slope), float(intercept or 0.0)
    if channel_names:
        metadata["channel_count"] = len(channel_names)
    elif data.ndim == 4:
        metadata["frame_count"] = int(data.shape[3])
        metadata["frame_interval"] = [float(header["pixdim"][4]), time_unit]
    units, modality = ("HU", "CT") if is_ct else ("a.u.", "MR")
    if int(header["intent_code"]) == NIFTI_INTENT_LABEL:  # the header says label map (core.labels)
        units, modality, metadata["modality_source"] = "", "LABELS", "the header's intent code NIFTI_INTENT_LABEL"
    return Volume(data, affine, stem(path), units, modality, metadata, channel_names)


def _check_size(path, header, compressed):
    """The voxels the header claims, checked against the file (uncompressed) or the memory limit before reading."""
    shape, stored = header.get_data_shape(), header.get_data_dtype().itemsize
    available = None if compressed else max(0, os.path.getsize(path) - int(header["vox_offset"]))
    check_claimed_size(path, shape, stored, available, "the NIfTI header")
    slope, intercept = header.get_slope_inter()
    if slope not in (None, 1.0) or intercept not in (None, 0.0):  # scaled values come out as float64
        check_claimed_size(path, shape, 8, None, "the NIfTI header (values scaled to float)")


def _zero_pixdims(path, head):
    """The axes whose pixdim the raw header gives as 0 (nibabel replaces them with 1 on loading)."""
    import nibabel

    klass = nibabel.Nifti2Header if head[4:8] in NIFTI2_MAGICS else nibabel.Nifti1Header
    try:
        raw = klass.from_fileobj(io.BytesIO(head), check=False)
        pixdim = [float(v) for v in raw["pixdim"][1:4]]
    except Exception:  # an unreadable raw header: nibabel's load above already read it
        return []
    return ["ijk"[axis] for axis, value in enumerate(pixdim) if value == 0]


def _header_shape(path):
    """The shape a NIfTI header promises, for error messages ('unknown' when unreadable)."""
    import nibabel

    try:
        return tuple(int(n) for n in nibabel.load(path).header.get_data_shape())
    except Exception:  # the header itself may be what is broken
        return "unknown"
