"""Reads OME-Zarr images (OME-NGFF 0.4 and 0.5; Zarr formats 2 and 3) lazily: one pyramid level, one region.

An OME-Zarr image is a Zarr group whose attributes hold ``multiscales`` (NGFF 0.4: in ``.zattrs``; 0.5: under
``"ome"`` in ``zarr.json``): the axes (``t``, ``c``, then space ``z``, ``y``, ``x``, each with its unit), and the
pyramid's levels — one array each, finest first — with their coordinate transformations (``scale``, then an
optional ``translation``; a multiscale-wide transformation after them). :func:`open_pyramid` reads that metadata
only; :func:`read` reads one level's region of it, opening only the chunks the region touches
(core.io.zarr_array), so a store far larger than memory gives the part and the resolution a scene needs.

Which level (:func:`choose_level`): the one asked for; else the finest level whose region holds at most
``max_voxels`` voxels (:data:`DEFAULT_MAX_VOXELS` unless given) and that is at least ``downsample`` times coarser
than level 0. A camera picks it in the adapter (adapter/ome_zarr.py) by core.lod's footprint rule, capped by the
same budget. ``crop`` is always in level-0 voxels (x, y, z, end exclusive), so that a crop box means the same
region at every level. ``planes`` (point, normal in mm; the side the normal points to is kept) leave the chunks
entirely on a cut-away side unread. Chunk statistics that would let the transfer function's invisible range skip
chunks are not part of OME-NGFF, so every chunk in the region and on a kept side is read.

The axes become the Volume's: x, y, z as i, j, k (the arrays' z, y, x reversed), a ``c`` axis of more than one
channel a multichannel volume (one channel with ``channel``; names from ``omero``), a ``t`` axis of more than
one time point a time series (one time point with ``timepoint``; when there are channels too, time point 0 unless
``timepoint`` says which, with a warning). An NGFF label image (``image-label``) is a label map (core.labels).
"""

import math
import os

import numpy as np

from ..channels import MAX_CHANNELS
from ..volume import Volume
from ._common import MM_PER_UNIT, VolumeReadError, check_claimed_size, stem, value_range
from .zarr_array import ZarrArray, ZarrError, node_metadata

DEFAULT_MAX_VOXELS = 1 << 27
"""The automatic level's budget: 128 M voxels (a 512³ grid, 512 MiB as float32), whatever the store holds."""
SPACE_AXES = ("x", "y", "z")
ZARR_FILES = ("zarr.json", ".zattrs", ".zgroup", ".zarray")


class Level:
    """One pyramid level: its array, its spatial shape (x, y, z) and index → mm affine, and the factor against
    level 0."""

    def __init__(self, number, array, axes, scale_mm, translation_mm):
        self.number = number
        self.array = array
        self.axes = axes
        spatial = [axes.index(name) for name in SPACE_AXES]
        self.shape = tuple(int(array.shape[a]) for a in spatial)
        self.affine = np.diag([*(scale_mm[a] for a in spatial), 1.0])
        self.affine[:3, 3] = [translation_mm[a] for a in spatial]

    @property
    def spacing(self):
        return np.abs(np.diag(self.affine)[:3])

    @property
    def mean_spacing(self):
        return float(np.mean(self.spacing))


class Pyramid:
    """An OME-Zarr image's metadata: its levels (finest first), axes, channel names and the NGFF version."""

    def __init__(self, path):
        self.path = root_of(path)
        try:
            self._parse()
        except VolumeReadError:
            raise
        except ZarrError as exc:
            raise VolumeReadError(self.path, "an OME-Zarr image its reader can parse", str(exc)) from None
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise VolumeReadError(
                self.path,
                "OME-NGFF multiscales metadata (axes, datasets, coordinateTransformations)",
                f"{type(exc).__name__}: {exc}",
            ) from None

    def _parse(self):
        self.zarr_format, meta, attributes = node_metadata(self.path)
        ome = attributes.get("ome") if isinstance(attributes.get("ome"), dict) else attributes
        if "multiscales" not in ome:
            found = (
                "a Zarr array"
                if meta.get("node_type") == "array"
                else f"a group with attributes {sorted(attributes)[:6]}"
            )
            raise VolumeReadError(self.path, "an OME-Zarr image (a group with NGFF 'multiscales' attributes)", found)
        multiscale = ome["multiscales"][0]
        self.version = str(ome.get("version") or multiscale.get("version") or "")
        self.name = str(multiscale.get("name") or stem(self.path.rstrip(os.sep).removesuffix(".zarr")))
        self.axes, self.units = _axes(multiscale, self.path)
        self.warnings = []
        mm = []
        for name, unit in zip(self.axes, self.units):
            if name not in SPACE_AXES:
                mm.append(1.0)
            elif unit is None:
                mm.append(1.0)
                self.warnings.append(f"axis {name} names no unit: 1 unit read as 1 mm")
            elif unit.lower() in MM_PER_UNIT:
                mm.append(MM_PER_UNIT[unit.lower()])
            else:
                raise VolumeReadError(
                    self.path, f"a length unit among {sorted(set(MM_PER_UNIT))} for axis {name}", repr(unit)
                )
        outer_scale, outer_shift = _transformations(multiscale.get("coordinateTransformations"), len(self.axes))
        self.levels = []
        for number, dataset in enumerate(multiscale["datasets"]):
            array = ZarrArray(os.path.join(self.path, *str(dataset["path"]).split("/")))
            if len(array.shape) != len(self.axes):
                raise VolumeReadError(
                    array.folder, f"an array of {len(self.axes)} axes {self.axes}", f"shape {array.shape}"
                )
            scale, shift = _transformations(dataset["coordinateTransformations"], len(self.axes))
            scale = [s * o * u for s, o, u in zip(scale, outer_scale, mm)]
            shift = [(t * o + ot) * u for t, o, ot, u in zip(shift, outer_scale, outer_shift, mm)]
            self.levels.append(Level(number, array, self.axes, scale, shift))
        if not self.levels:
            raise VolumeReadError(self.path, "at least one dataset in multiscales", "none")
        for level in self.levels:  # (core.lod.choose_level reports them)
            level.factors = tuple(a / b for a, b in zip(self.levels[0].shape, level.shape))
        channels = (ome.get("omero") or {}).get("channels") or []
        count = self.levels[0].array.shape[self.axes.index("c")] if "c" in self.axes else 1
        names = [str(c.get("label") or "") for c in channels if isinstance(c, dict)]
        self.channel_names = tuple(n or f"C{i}" for i, n in enumerate(names[:count])) + tuple(
            f"C{i}" for i in range(len(names), count)
        )
        self.timepoints = self.levels[0].array.shape[self.axes.index("t")] if "t" in self.axes else 1
        self.is_label_image = "image-label" in ome  # NGFF's labels/<name>: a segmentation (core.labels)


def _axes(multiscale, path):
    axes = multiscale.get("axes")
    if axes is None:  # NGFF 0.1/0.2: always t, c, z, y, x
        names, units = ["t", "c", "z", "y", "x"], [None] * 5
    else:
        names = [a if isinstance(a, str) else a["name"] for a in axes]
        units = [None if isinstance(a, str) else a.get("unit") for a in axes]
    names = [str(n).lower() for n in names]
    if not set(SPACE_AXES) <= set(names) or len(set(names)) != len(names) or not set(names) <= {"t", "c", *SPACE_AXES}:
        raise VolumeReadError(path, "axes x, y and z (and t, c at most once each)", f"axes {names}")
    return names, units


def _transformations(items, n):
    """(scale, translation) per axis of a list of NGFF coordinate transformations (identity when absent)."""
    scale, shift = [1.0] * n, [0.0] * n
    for item in items or []:
        kind = item.get("type")
        if kind == "identity":
            continue
        if "path" in item:
            raise ValueError(f"a {kind} given inline, found one stored at path {item['path']!r}")
        values = [float(v) for v in item[kind]]
        if len(values) != n:
            raise ValueError(f"a {kind} of {n} values, found {values}")
        if kind == "scale":
            scale = [a * b for a, b in zip(scale, values)]
        elif kind == "translation":
            shift = [a + b for a, b in zip(shift, values)]
        else:
            raise ValueError(f"scale, translation or identity, found transformation {kind!r}")
    if not all(math.isfinite(s) and s != 0 for s in scale):
        raise ValueError(f"finite non-zero scales, found {scale}")
    return scale, shift


def root_of(path):
    """The image's folder, for a path to it, to one of its metadata files, or to a level inside it (the nearest
    folder up whose attributes hold multiscales; the path's own folder when none does)."""
    path = os.path.abspath(os.fspath(path))
    if os.path.basename(path) in ZARR_FILES:
        path = os.path.dirname(path)
    candidate = path
    for _ in range(4):
        if _has_multiscales(candidate):
            return candidate
        parent = os.path.dirname(candidate)
        if parent == candidate or not any(os.path.isfile(os.path.join(parent, name)) for name in ZARR_FILES):
            break
        candidate = parent
    return path


def _has_multiscales(folder):
    try:
        _, _, attributes = node_metadata(folder)
    except (ZarrError, OSError):
        return False
    ome = attributes.get("ome") if isinstance(attributes.get("ome"), dict) else attributes
    return isinstance(ome, dict) and "multiscales" in ome


def is_ome_zarr(path):
    """True for a folder (or a metadata file in one) that is a Zarr group or array."""
    root = root_of(path)
    return os.path.isdir(root) and any(os.path.isfile(os.path.join(root, name)) for name in ZARR_FILES)


def open_pyramid(path):
    """The :class:`Pyramid` of an OME-Zarr image (metadata only; no chunk is read)."""
    if not os.path.isdir(root_of(path)):
        raise VolumeReadError(path, "an OME-Zarr folder", "no such folder" if not os.path.exists(path) else "a file")
    return Pyramid(path)


def level_region(pyramid, number, crop=None):
    """The index region (x, y, z start/stop) of level ``number`` covering level 0's ``crop`` (None: all): every
    voxel of the level whose cell overlaps the crop's cells."""
    level = pyramid.levels[number]
    if crop is None:
        return tuple((0, n) for n in level.shape)
    base = pyramid.levels[0]
    crop = tuple((int(lo), int(hi) if hi > 0 else n) for (lo, hi), n in zip(crop, base.shape))
    if any(not 0 <= lo < hi <= n for (lo, hi), n in zip(crop, base.shape)):
        raise VolumeReadError(pyramid.path, f"a crop box inside level 0's {base.shape} voxels", f"crop {crop}")
    region = []
    for axis, ((lo, hi), n) in enumerate(zip(crop, level.shape)):
        mm = [base.affine[axis, axis] * (i - 0.5) + base.affine[axis, 3] for i in (lo, hi)]
        index = sorted((m - level.affine[axis, 3]) / level.affine[axis, axis] for m in mm)
        start = min(max(int(math.floor(index[0] + 0.5 + 1e-9)), 0), n - 1)
        stop = max(min(int(math.ceil(index[1] + 0.5 - 1e-9)), n), start + 1)
        region.append((start, stop))
    return tuple(region)


def choose_level(pyramid, level=None, crop=None, max_voxels=None, downsample=1):
    """(level number, the rule that chose it): ``level`` when given (≥ 0), else the finest level at least
    ``downsample`` times coarser than level 0 whose region holds ≤ ``max_voxels`` (DEFAULT_MAX_VOXELS if 0/None)."""
    count = len(pyramid.levels)
    if level is not None and int(level) >= 0:
        if int(level) >= count:
            raise VolumeReadError(pyramid.path, f"a pyramid level 0 … {count - 1}", f"level {level}")
        return int(level), "the level asked for"
    budget = int(max_voxels or DEFAULT_MAX_VOXELS)
    base = pyramid.levels[0].mean_spacing
    for number in range(count):
        if pyramid.levels[number].mean_spacing < base * max(int(downsample), 1) * (1 - 1e-6):
            continue
        if math.prod(hi - lo for lo, hi in level_region(pyramid, number, crop)) <= budget:
            return number, f"the finest level of at most {budget} voxels" + (
                f", ≥ {downsample}× coarser" if downsample > 1 else ""
            )
    return count - 1, f"the coarsest level (none holds at most {budget} voxels)"


def _chunk_skipper(level, region_axes, planes):
    """skip(lo, hi) for ZarrArray.read: True when all that a chunk's voxels reach (their trilinear support, one
    voxel beyond its cells) lies on the cut-away side of one plane."""
    if not planes:
        return None, [0]
    spatial = [level.axes.index(name) for name in SPACE_AXES]
    planes = [(np.asarray(p, dtype=np.float64), np.asarray(n, dtype=np.float64)) for p, n in planes]
    skipped = [0]

    def skip(lo, hi):  # voxels lo … hi − 1 shape what trilinear samples show from index lo − 1 to hi
        corners = np.array(
            [[hi[a] if bit else lo[a] - 1 for bit, a in zip(bits, spatial)] for bits in np.ndindex(2, 2, 2)],
            dtype=np.float64,
        )
        mm = corners @ level.affine[:3, :3].T + level.affine[:3, 3]
        if any(np.all((mm - point) @ normal < 0) for point, normal in planes):
            skipped[0] += 1
            return True
        return False

    return skip, skipped


def read(path, level=None, crop=None, max_voxels=None, downsample=1, channel=None, timepoint=None, planes=None):
    """One level (see :func:`choose_level`) of an OME-Zarr image, cropped to level 0's ``crop``, as a Volume;
    only the chunks that region touches are read (none wholly behind one of ``planes``)."""
    pyramid = open_pyramid(path)
    number, rule = choose_level(pyramid, level, crop, max_voxels, downsample)
    chosen = pyramid.levels[number]
    region_xyz = level_region(pyramid, number, crop)
    axes, array = pyramid.axes, chosen.array
    warnings = list(pyramid.warnings)
    channels = pyramid.channel_names if "c" in axes else ()
    if channel is not None and channel >= 0:
        if channel >= len(channels or ("",)):
            raise VolumeReadError(pyramid.path, f"a channel 0 … {max(len(channels), 1) - 1}", f"channel {channel}")
        channels = ()
    elif len(channels) > MAX_CHANNELS:
        raise VolumeReadError(
            pyramid.path, f"at most {MAX_CHANNELS} channels (or one chosen)", f"{len(channels)} channels"
        )
    elif len(channels) == 1:
        channel, channels = 0, ()
    if timepoint is None or timepoint < 0:
        timepoint = None
        if pyramid.timepoints > 1 and channels:
            timepoint = 0
            warnings.append(f"time point 0 of {pyramid.timepoints} read (a volume has channels or time, not both)")
        elif pyramid.timepoints == 1:
            timepoint = 0
    elif timepoint >= pyramid.timepoints:
        raise VolumeReadError(pyramid.path, f"a time point 0 … {pyramid.timepoints - 1}", f"time point {timepoint}")
    region = []
    for name, n in zip(axes, array.shape):
        if name in SPACE_AXES:
            region.append(region_xyz[SPACE_AXES.index(name)])
        elif name == "c":
            region.append((0, n) if channel is None or channel < 0 else (channel, channel + 1))
        else:
            region.append((0, n) if timepoint is None else (timepoint, timepoint + 1))
    check_claimed_size(pyramid.path, [hi - lo for lo, hi in region], array.dtype.itemsize, claimed_by=f"level {number}")
    skip, skipped = _chunk_skipper(chosen, axes, planes)
    before = (array.chunks_read, array.chunks_missing, array.bytes_read)
    try:
        values = array.read(region, skip)
    except ZarrError as exc:
        raise VolumeReadError(pyramid.path, "chunks its reader can decode", str(exc)) from None
    # the store's axes (t, c, z, y, x in any NGFF order) → the Volume's x, y, z (+ channels or frames)
    extra = [a for a, name in enumerate(axes) if name not in SPACE_AXES and region[a][1] - region[a][0] > 1]
    order = [axes.index(name) for name in SPACE_AXES] + extra
    dropped = tuple(0 if a not in order else slice(None) for a in range(len(axes)))
    keep = [a for a in range(len(axes)) if a in order]
    data = np.transpose(values[dropped], [keep.index(a) for a in order])
    affine = chosen.affine.copy()
    affine[:3, 3] += affine[:3, :3] @ np.array([lo for lo, _ in region_xyz], dtype=np.float64)
    low_high = value_range(data)
    read_bytes = array.bytes_read - before[2]
    metadata = {
        "reader": "core.io.ome_zarr (own NGFF reader)",
        "ngff_version": pyramid.version,
        "zarr_format": pyramid.zarr_format,
        "spacing_source": "multiscales coordinateTransformations",
        "value_range": list(low_high),
        "pyramid": {
            "level": number,
            "rule": rule,
            "levels": [{"shape": list(lv.shape), "spacing_mm": lv.spacing.tolist()} for lv in pyramid.levels],
            "region": [list(r) for r in region_xyz],
            "crop": None if crop is None else [list(c) for c in crop],
            "chunks_read": array.chunks_read - before[0],
            "chunks_missing": array.chunks_missing - before[1],
            "chunks_skipped": skipped[0],
            "chunks_in_level": array.chunk_count(),
            "bytes_read": read_bytes,
        },
        "warnings": warnings,
    }
    if channel is not None and channel >= 0 and "c" in axes:
        metadata["channel"] = int(channel)
    kwargs = {}
    if channels and len(channels) > 1:
        kwargs["channels"] = channels
        metadata["channel_count"] = len(channels)
    elif data.ndim == 4:
        metadata["frame_count"] = int(data.shape[3])
    return Volume(
        data=data,
        affine=affine,
        name=pyramid.name,
        units="a.u.",
        modality="LABELS" if pyramid.is_label_image else "MICROSCOPY",
        metadata=metadata,
        **kwargs,
    )
