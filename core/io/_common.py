"""What every reader shares: the error type, file checks, array checks, unit factors, crop/downsample.

No third-party library is imported here; each reader module imports its own.
"""

import dataclasses
import gzip
import math
import os
import re
import zlib

import numpy as np

from .. import cancel

#: Length units as files spell them → millimetres per unit.
MM_PER_UNIT = {
    "m": 1e3,
    "meter": 1e3,
    "metre": 1e3,
    "meters": 1e3,
    "cm": 10.0,
    "centimeter": 10.0,
    "mm": 1.0,
    "millimeter": 1.0,
    "millimetre": 1.0,
    "millimeters": 1.0,
    "um": 1e-3,
    "µm": 1e-3,
    "μm": 1e-3,
    "micron": 1e-3,
    "microns": 1e-3,
    "micrometer": 1e-3,
    "\\u00b5m": 1e-3,  # ImageJ writes µ escaped
    "nm": 1e-6,
    "nanometer": 1e-6,
    "å": 1e-7,
    "angstrom": 1e-7,
    "ångström": 1e-7,
    "pm": 1e-9,
    "inch": 25.4,
    "in": 25.4,
}
#: 1 Å = 1e-10 m = 1e-7 mm (atomic-scale maps are tiny in millimetres).
MM_PER_ANGSTROM = 1e-7

GZIP_MAGIC = b"\x1f\x8b"
VDB_MAGIC = b" BDV"  # OpenVDB's magic number 0x56444220, little-endian


class VolumeReadError(ValueError):
    """A file could not be read as a volume; the message names the file, what was expected and what was found."""

    def __init__(self, path, expected, found):
        self.path = os.fspath(path) if path is not None else ""
        self.expected = expected
        self.found = found
        super().__init__(f"{self.path!r}: expected {expected}, found {found}")


MAX_BYTES_VARIABLE = "VOXEL_OPTICS_MAX_VOLUME_BYTES"
"""The environment variable that sets the most bytes of voxels a reader may allocate."""


def max_volume_bytes():
    """The most bytes of voxels a reader may allocate: $VOXEL_OPTICS_MAX_VOLUME_BYTES, else 80 % of this machine's
    memory (16 GiB where that is not known)."""
    text = os.environ.get(MAX_BYTES_VARIABLE, "").strip()
    if text:
        try:
            return int(float(text))
        except ValueError:
            raise ValueError(f"{MAX_BYTES_VARIABLE}: expected a number of bytes, found {text!r}") from None
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # not POSIX
        total = 0
    return int(0.8 * total) if total > 0 else 16 * 2**30


def format_bytes(count):
    """1536 → '1.5 KiB'."""
    value, unit = float(count), "bytes"
    for larger in ("KiB", "MiB", "GiB", "TiB"):
        if value < 1024:
            break
        value, unit = value / 1024, larger
    return f"{value:.0f} {unit}" if unit == "bytes" else f"{value:.1f} {unit}"


def check_claimed_size(path, shape, itemsize, available=None, claimed_by="the header"):
    """Refuse a volume before any array is made for it: more voxel bytes than the file holds after its header
    (``available``; None for compressed data, whose inflated size is not known before inflating it), or more than
    :func:`max_volume_bytes`. Returns the claimed bytes."""
    shape = tuple(int(n) for n in shape)
    if any(n < 0 for n in shape):
        raise VolumeReadError(path, "a shape of non-negative sizes", f"{claimed_by} claims shape {shape}")
    claimed = math.prod(shape) * int(itemsize)
    if available is not None and claimed > available:
        raise VolumeReadError(
            path,
            f"{format_bytes(claimed)} of voxels after the header, as claimed by {claimed_by} (shape {shape})",
            f"{format_bytes(max(available, 0))} (a truncated file, or a header that lies)",
        )
    limit = max_volume_bytes()
    if claimed > limit:
        raise VolumeReadError(
            path,
            f"a volume of at most {format_bytes(limit)} (${MAX_BYTES_VARIABLE}; by default 80 % of this machine's "
            "memory)",
            f"shape {shape}: {format_bytes(claimed)}, as claimed by {claimed_by}",
        )
    return claimed


def check_values_and_spacing(volume, path):
    """Count NaN and ±inf voxels (a volume with no finite value is refused) and replace a zero or non-finite
    spacing with 1 mm; what was found goes into ``volume.metadata`` (``non_finite``, and a sentence per finding in
    ``warnings``, which the import reports)."""
    notes = volume.metadata.setdefault("warnings", [])
    data = volume.data
    if data.dtype.kind == "f":
        counts = {"NaN": 0, "+inf": 0, "-inf": 0}
        for block in _blocks(data):  # bounded memory: a bool mask per block, not per volume
            counts["NaN"] += int(np.count_nonzero(np.isnan(block)))
            counts["+inf"] += int(np.count_nonzero(np.isposinf(block)))  # (not `block == inf`: atheris, tracing each
            counts["-inf"] += int(np.count_nonzero(np.isneginf(block)))  # comparison, keeps both operands alive)
        if sum(counts.values()) == data.size:
            found = ", ".join(f"{n} {kind}" for kind, n in counts.items() if n)
            raise VolumeReadError(path, "at least one finite voxel value", f"all {data.size} voxels are not: {found}")
        volume.metadata["non_finite"] = counts
        for kind, n in counts.items():
            if n:
                notes.append(
                    f"{n} voxel{'s are' if n > 1 else ' is'} {kind}: treated as empty (the grid's background, "
                    "outside the value range and every transfer function)"
                )
    columns = np.asarray(volume.affine, dtype=np.float64)[:3, :3]
    lengths = np.linalg.norm(columns, axis=0)
    for axis in range(3):
        if not (np.isfinite(lengths[axis]) and lengths[axis] > 0):
            volume.affine = np.array(volume.affine, dtype=np.float64)
            volume.affine[:3, axis] = np.eye(3)[axis]
            notes.append(f"the file gives spacing {lengths[axis]} mm along {'ijk'[axis]}: 1 mm used")
            volume.metadata["spacing_source"] = "1 mm where the file gives none"
    return volume


def _blocks(data, voxels=1 << 24):
    """Slabs of ``data`` along its first axis of about ``voxels`` voxels each."""
    step = max(1, voxels // max(1, data[0].size))
    for start in range(0, data.shape[0], step):
        yield data[start : start + step]


def mm_per_unit(unit, path, default=None):
    """Millimetres per one `unit` (a length unit string as a file spells it)."""
    key = (unit or "").strip().lower()
    if not key:
        if default is not None:
            return default
        raise VolumeReadError(path, "a length unit", "none")
    if key in MM_PER_UNIT:
        return MM_PER_UNIT[key]
    raise VolumeReadError(path, f"a length unit among {sorted(set(MM_PER_UNIT))}", repr(unit))


def check_file(path, what="a volume file"):
    """The path as a str, after checking it names a readable, non-empty regular file."""
    path = os.fspath(path)
    if not os.path.lexists(path):
        raise VolumeReadError(path, what, "no such file")
    if not os.path.exists(path):
        raise VolumeReadError(path, what, "a broken link")
    if os.path.isdir(path):
        raise VolumeReadError(path, what, "a folder")
    if not os.access(path, os.R_OK):
        raise VolumeReadError(path, what, "a file without read permission")
    if os.path.getsize(path) == 0:
        raise VolumeReadError(path, what, "an empty file (0 bytes)")
    return path


def read_head(path, n_bytes, decompress=True):
    """The first n_bytes of a file (of its decompressed content when it is gzip), for magic checks."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(n_bytes)
            if decompress and head[:2] == GZIP_MAGIC:
                handle.seek(0)
                inflater = zlib.decompressobj(zlib.MAX_WBITS | 16)  # what there is, even of a truncated file
                head = inflater.decompress(handle.read(max(n_bytes, 65536)), n_bytes)
    except (OSError, zlib.error) as exc:
        raise VolumeReadError(path, "a readable file", f"{type(exc).__name__}: {exc}") from exc
    return head


def read_bytes(path):
    """A whole file's bytes, gunzipped when it is gzip."""
    try:
        with open(path, "rb") as handle:
            content = handle.read()
        if content[:2] == GZIP_MAGIC:
            content = gzip.decompress(content)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise VolumeReadError(path, "a complete (gzip) file", f"{type(exc).__name__}: {exc}") from exc
    return content


def stem(path):
    """The file's name without its format extensions ('head.nii.gz' → 'head')."""
    name = os.path.basename(os.path.normpath(os.fspath(path)))
    for _ in range(2):
        base, ext = os.path.splitext(name)
        if ext.lower() in (
            ".gz",
            ".bz2",
            ".nii",
            ".nrrd",
            ".nhdr",
            ".tif",
            ".tiff",
            ".dcm",
            ".raw",
            ".bin",
            ".npy",
            ".npz",
            ".mrc",
            ".map",
            ".ccp4",
            ".mrcs",
            ".dx",
            ".vdb",
            ".ome",
        ):
            name = base
    return name or "volume"


def natural_key(name):
    """Sort key that orders 'slice2' before 'slice10'."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def check_array(data, path):
    """Reject arrays no volume can hold: unsupported dtypes, 2D images (or one-slice stacks), zero-length axes.

    Returns the array (bool becomes uint8; trailing length-1 axes beyond the third are dropped).
    """
    data = np.asarray(data)
    kind = data.dtype.kind
    if kind == "c":
        raise VolumeReadError(path, "real-valued voxels", f"complex dtype {data.dtype}")
    if kind not in "biuf":
        raise VolumeReadError(path, "numeric voxels (int, uint, float)", f"dtype {data.dtype!r}")
    if kind == "b":
        data = data.view(np.uint8)
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim < 3 or (0 not in data.shape and min(data.shape[:3]) == 1):
        raise VolumeReadError(path, "a 3D volume (at least 2 voxels on each axis)", f"a 2D image of shape {data.shape}")
    if data.ndim > 4:
        raise VolumeReadError(path, "a 3D volume or a 4D time series", f"{data.ndim} axes, shape {data.shape}")
    if 0 in data.shape:
        raise VolumeReadError(path, "at least one voxel on each axis", f"shape {data.shape}")
    return data


def to_native(data):
    """The array in native byte order (swapped in place when the reader's buffer allows it)."""
    if data.dtype.isnative:
        return data
    if data.flags.writeable and data.flags.owndata:
        return data.byteswap(inplace=True).view(data.dtype.newbyteorder("="))
    return data.astype(data.dtype.newbyteorder("="))


def diagonal_affine(spacing_mm):
    """4×4 affine of an axis-aligned grid whose first voxel centre is at the origin."""
    return np.diag([*map(float, spacing_mm), 1.0])


def check_spacing(spacing, path, name="spacing"):
    """A 3-tuple of positive finite floats (mm)."""
    try:
        values = tuple(float(s) for s in spacing)
    except (TypeError, ValueError):
        raise VolumeReadError(path, f"{name} as three numbers (mm)", repr(spacing)) from None
    if len(values) != 3 or not all(np.isfinite(v) and v > 0 for v in values):
        raise VolumeReadError(path, f"{name} as three positive numbers (mm)", repr(spacing))
    return values


def value_range(data):
    """(min, max) over finite values, as Python floats, without copying the array where it can."""
    if data.dtype.kind != "f":
        return (float(data.min()), float(data.max()))
    with np.errstate(invalid="ignore"):
        low, high = np.fmin.reduce(data, axis=None), np.fmax.reduce(data, axis=None)
    if np.isfinite(low) and np.isfinite(high):
        return (float(low), float(high))
    finite = data[np.isfinite(data)]
    if finite.size == 0:
        return (0.0, 0.0)
    return (float(finite.min()), float(finite.max()))


def looks_like_ct(data, low_high):
    """True when a signed array's minimum looks like CT air or padding in HU (−3024 … −1000) and its maximum is > 0."""
    low, high = low_high
    return data.dtype.kind in "if" and -3024.0 <= low <= -1000.0 and high > 0.0


def crop_and_downsample(volume, crop=None, downsample=1, labels=False):
    """The volume cropped to an index box and block-mean downsampled, with its affine adjusted.

    crop: ((i0, i1), (j0, j1), (k0, k1)) half-open index ranges like Python slices (None for a whole axis).
    downsample: integer factor f ≥ 1; each output voxel is the mean of an f×f×f block. A block at the far
    edge of an axis whose length is not a multiple of f averages the voxels it has, so the extent grows
    by less than one output voxel. Integer data is rounded back to its dtype; float data keeps its dtype.
    Voxel centres of the output map to the centres of their blocks, so the physical position stays true.
    ``labels``: a label map (core.labels) is not averaged (the mean of labels 1 and 3 is label 2): each output voxel
    is the block's voxel at offset ⌊(f − 1)/2⌋ along each axis (the last one of a shorter edge block), and the
    affine maps it where that voxel is.
    """
    path = volume.metadata.get("path", volume.name)
    data, affine = volume.data, volume.affine.copy()
    if crop is not None:
        if len(crop) != 3:
            raise VolumeReadError(path, "crop as three (start, stop) index pairs", repr(crop))
        slices = []
        for axis, (bounds, n) in enumerate(zip(crop, data.shape[:3])):
            start, stop = (0, n) if bounds is None else (int(bounds[0]), int(bounds[1]))
            if not 0 <= start < stop <= n:
                raise VolumeReadError(path, f"crop on axis {axis} within 0…{n} with start < stop", f"({start}, {stop})")
            slices.append(slice(start, stop))
        affine[:3, 3] = affine[:3, :3] @ [s.start for s in slices] + affine[:3, 3]
        data = np.array(data[tuple(slices)], order="K")
        volume.metadata["crop"] = [[s.start, s.stop] for s in slices]
    factor = int(downsample)
    if factor != downsample or factor < 1:
        raise VolumeReadError(path, "downsample as an integer factor ≥ 1", repr(downsample))
    if factor > 1:
        if labels:
            offset = (factor - 1) // 2
            picks = [np.minimum(np.arange(-(-n // factor)) * factor + offset, n - 1) for n in data.shape[:3]]
            data = np.ascontiguousarray(data[np.ix_(*picks)])
        else:
            data = _block_mean(data, factor)
            offset = (factor - 1) / 2.0
        affine[:3, 3] = affine[:3, :3] @ np.full(3, offset) + affine[:3, 3]
        affine[:3, :3] *= factor
        volume.metadata["downsample"] = factor
    if data is not volume.data:
        volume = dataclasses.replace(volume, data=data, affine=affine)
    return volume


def _block_mean(data, factor, slab_bytes=64 << 20):
    """Mean over factor³ blocks of the first three axes (partial blocks at the far edges included), in slabs of
    whole blocks along the third axis with a cancel checkpoint between them (core.cancel)."""
    n = data.shape[2]
    slice_bytes = max(1, data[:, :, :1].size * 8)  # (the sums are float64)
    per = max(1, slab_bytes // (slice_bytes * factor)) * factor
    if per >= n:
        return _block_mean_slab(data, factor)
    parts = []
    for start in range(0, n, per):
        cancel.checkpoint(start / n, "downsampling")
        parts.append(_block_mean_slab(data[:, :, start : start + per], factor))
    return np.concatenate(parts, axis=2)


def _block_mean_slab(data, factor):
    result = data
    counts = np.ones((1, 1, 1))
    for axis in range(3):
        n = data.shape[axis]
        starts = np.arange(0, n, factor)
        result = np.add.reduceat(result, starts, axis=axis, dtype=np.float64)
        sizes = np.minimum(starts + factor, n) - starts
        shape = [1, 1, 1]
        shape[axis] = len(sizes)
        counts = counts * sizes.reshape(shape)
    if data.ndim == 4:
        counts = counts[..., None]
    result /= counts
    if data.dtype.kind in "iu":
        info = np.iinfo(data.dtype)
        return np.clip(np.rint(result), info.min, info.max).astype(data.dtype)
    return result.astype(data.dtype)
