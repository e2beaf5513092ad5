"""Reads TIFF stacks (multi-page .tif/.tiff, OME-TIFF, ImageJ hyperstacks, folders of numbered 2D slices) with tifffile.

Pages (or slice files in natural order: 'z2' before 'z10') are the k axis, image rows j, columns i;
the affine is axis-aligned with the first voxel at the origin. Spacing, in order of precedence: the
`spacing` option (mm); OME-XML PhysicalSizeX/Y/Z with their units; ImageJ's `spacing`/`unit`
with the resolution tags; the TIFF resolution tags when ResolutionUnit is inch or cm (the z
spacing then copies x); else 1 mm per voxel, and metadata['spacing_source'] says which was used.
Deflate, LZW, PackBits and zstd pages decode without extra packages; JPEG-family pages need
imagecodecs, which is not bundled.
"""

import math
import os
import struct
import xml.etree.ElementTree as ElementTree

import numpy as np

from .. import cancel
from ..channels import MAX_CHANNELS
from ..volume import Volume
from ._common import (
    VolumeReadError,
    _block_mean_slab,
    check_array,
    check_claimed_size,
    check_file,
    check_spacing,
    crop_and_downsample,
    diagonal_affine,
    mm_per_unit,
    natural_key,
    stem,
    value_range,
)

TIFF_MAGICS = (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+")
TIFF_EXTENSIONS = (".tif", ".tiff")
DEPTH_AXES = "ZQI"  # tifffile's letters for a stack axis: depth, unknown, image sequence
SCREEN_DPI = (72.0, 96.0)  # writers' default resolutions, which say nothing about the sample


def is_tiff(head):
    return head[:4] in TIFF_MAGICS


def read(path, spacing=None, channel=None, crop=None, downsample=1):
    """A multi-page TIFF file, or a folder of 2D TIFF slices, as a Volume (spacing in mm overrides the file's),
    cropped to ``crop`` and block-mean downsampled by ``downsample`` (core.io._common.crop_and_downsample's
    meaning). A stack of one page per slice is read page by page — only the pages in the crop, ``downsample`` pages
    at a time — so that its crop of a file larger than memory needs only the result's memory (tifffile's own Zarr
    store would need zarr-python, which Blender 4.2–5.0's numpy cannot run); other files are read whole first."""
    import tifffile

    streamed = None
    if os.path.isdir(path):
        data, file_spacing, source, extra = _read_folder(path, tifffile)
    else:
        path = check_file(path, "a TIFF file")
        with open(path, "rb") as handle:
            head = handle.read(4)
        if not is_tiff(head):
            raise VolumeReadError(path, "a TIFF header (II*\\0 or MM\\0*)", f"first bytes {head!r}")
        check_structure(path)
        lazy = crop is not None or downsample != 1
        data, file_spacing, source, extra, streamed = _read_file(
            path, tifffile, channel, crop if lazy else None, downsample
        )
    if streamed is None and (crop is not None or downsample != 1):
        whole = Volume(data=check_array(data, path), affine=diagonal_affine(file_spacing), metadata={"path": path})
        if crop is not None:  # (an end of 0: to the end, as the import's crop box says)
            crop = tuple((int(lo), int(hi) or n) for (lo, hi), n in zip(crop, whole.shape))
        cut = crop_and_downsample(whole, crop, downsample)
        data, streamed = cut.data, {"crop": cut.metadata.get("crop"), "downsample": int(downsample), "pages": None}
    data = check_array(data, path)
    if spacing is not None:
        file_spacing, source = check_spacing(spacing, path), "option"
    low_high = value_range(data)
    metadata = {
        "reader": f"tifffile {tifffile.__version__}",
        "spacing_source": source,
        "value_range": list(low_high),
        **extra,
    }
    names = metadata.pop("channel_names", ())
    if names:
        metadata["channel_count"] = len(names)
    elif data.ndim == 4:
        metadata["frame_count"] = int(data.shape[3])
    affine = diagonal_affine(file_spacing)
    if streamed is not None:  # the affine crop_and_downsample gives: the crop's start, then the blocks' centres
        start = [lo for lo, _ in streamed["crop"]] if streamed["crop"] else [0, 0, 0]
        factor = streamed["downsample"]
        affine[:3, 3] += affine[:3, :3] @ (np.asarray(start, dtype=np.float64) + (factor - 1) / 2.0)
        affine[:3, :3] *= factor
        metadata.update(cropped_by_reader=True, downsample=factor)
        if streamed["crop"]:
            metadata["crop"] = streamed["crop"]
        if streamed["pages"] is not None:
            metadata["pages_read"] = streamed["pages"]
    return Volume(
        data=data,
        affine=affine,
        name=stem(path),
        units="a.u.",
        modality="MICROSCOPY",
        metadata=metadata,
        channels=names,
    )


def check_structure(path):
    """Walk the chain of pages (IFDs) before tifffile does: each page and its tags within the file, no page twice.
    tifffile loops over whatever tag count a page claims (a 1 kB file kept it busy for minutes: fuzzing found it).
    Returns the number of pages."""
    size = os.path.getsize(path)
    with open(path, "rb") as handle:
        head = handle.read(16)
        order = {b"II": "<", b"MM": ">"}.get(head[:2])
        if order is None or len(head) < 8:
            return 0  # tifffile says what is wrong
        (version,) = struct.unpack(order + "H", head[2:4])
        if version == 42:
            (offset,), count, entry, link = struct.unpack(order + "I", head[4:8]), "H", 12, "I"
        elif version == 43 and len(head) == 16:  # BigTIFF
            (offset,), count, entry, link = struct.unpack(order + "Q", head[8:16]), "Q", 20, "Q"
        else:
            return 0
        count_bytes, link_bytes = struct.calcsize(count), struct.calcsize(link)
        seen = set()
        while offset:
            page = len(seen) + 1
            if offset in seen:
                raise VolumeReadError(
                    path, "a chain of TIFF pages that ends", f"page {page} is the page at byte {offset} again"
                )
            if offset + count_bytes > size:
                raise VolumeReadError(path, "TIFF pages within the file", f"page {page} at byte {offset} of {size}")
            seen.add(offset)
            handle.seek(offset)
            (tags,) = struct.unpack(order + count, handle.read(count_bytes))
            end = offset + count_bytes + tags * entry + link_bytes
            if end > size:
                raise VolumeReadError(
                    path, f"page {page}'s {tags} tags within the file", f"they would end at byte {end} of {size}"
                )
            handle.seek(end - link_bytes)
            (offset,) = struct.unpack(order + link, handle.read(link_bytes))
    return len(seen)


def _check_segments(path, tif):
    """No more strips or tiles than the file has bytes for: tifffile decodes every one its tags imply (1.6 million
    for a 441-byte file took seconds: fuzzing found it), where each needs at least its offset and byte count."""
    size = os.path.getsize(path)
    segments = 0
    for page in tif.pages:
        segments += math.prod(getattr(page, "chunked", (1,)) or (1,))
        if segments > size:
            raise VolumeReadError(
                path, f"at most {size} strips or tiles (one per byte of the file)", f"{segments} or more in its tags"
            )


def _read_file(path, tifffile, channel, crop=None, downsample=1):
    """(array (x, y, z[, t]), spacing mm, spacing source, metadata, what was streamed or None) of one TIFF file;
    with ``crop`` or ``downsample``, a stack of one page per slice is streamed (:func:`_stream_pages`)."""
    streamed = None
    try:
        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            axes = series.axes
            streaming = (crop is not None or downsample != 1) and _streamable(series)
            if not streaming:  # (a streamed crop claims only what it keeps: _stream_pages checks that)
                check_claimed_size(path, series.shape, series.dtype.itemsize, None, "the TIFF's tags")
            _check_segments(path, tif)
            if streaming:
                stack, streamed = _stream_pages(path, series, crop, downsample)
            else:
                stack = series.asarray()
            spacing, source = _file_spacing(tif)
            extra = {"tiff_axes": axes, "page_count": len(tif.pages), "compression": _compression(tif.pages[0])}
            if "C" in axes and channel is None and series.shape[axes.index("C")] > 1:  # kept as channels
                extra["channel_names"] = _channel_names(tif, series.shape[axes.index("C")])
    except VolumeReadError:
        raise
    except (tifffile.TiffFileError, OSError, ValueError, IndexError, KeyError) as exc:
        raise VolumeReadError(path, "a complete, readable TIFF", f"{type(exc).__name__}: {exc}") from exc
    if streamed is not None:
        return stack, spacing, source, extra, streamed
    return _to_xyz(stack, axes, path, channel), spacing, source, extra, None


def _streamable(series):
    """A 3D stack of one grey page per slice (Z, Y, X), the layout of large microscopy and CT stacks."""
    return series.axes in ("ZYX", "IYX", "QYX") and len(series.pages) == series.shape[0] and len(series.shape) == 3


def _stream_pages(path, series, crop, factor):
    """(the stack (x, y, z) cropped to ``crop`` and block-mean downsampled by ``factor``, what was read), reading a
    block of ``factor`` pages at a time and only the pages in the crop: what crop_and_downsample gives of the whole
    stack, in the result's memory and one block's."""
    nz, ny, nx = series.shape
    bounds = []
    for axis, (given, n) in enumerate(zip(crop or (None, None, None), (nx, ny, nz))):
        start, stop = (0, n) if given is None else (int(given[0]), int(given[1]) or n)
        if not 0 <= start < stop <= n:
            raise VolumeReadError(path, f"crop on axis {axis} within 0…{n} with start < stop", f"({start}, {stop})")
        bounds.append((start, stop))
    factor = int(factor)
    if factor < 1:
        raise VolumeReadError(path, "downsample as an integer factor ≥ 1", repr(factor))
    (x0, x1), (y0, y1), (z0, z1) = bounds
    out_shape = [-(-(hi - lo) // factor) for lo, hi in bounds]
    check_claimed_size(path, out_shape, series.dtype.itemsize, None, "the crop and downsampling of the TIFF's stack")
    slabs = []
    for start in range(z0, z1, factor):
        cancel.checkpoint((start - z0) / (z1 - z0), f"reading pages {start + 1}…{min(start + factor, z1)} of {nz}")
        pages = np.stack([series.pages[z].asarray()[y0:y1, x0:x1] for z in range(start, min(start + factor, z1))])
        block = np.transpose(pages, (2, 1, 0))
        slabs.append(_block_mean_slab(block, factor) if factor > 1 else block)
    info = {"crop": [list(b) for b in bounds] if crop is not None else None, "downsample": factor, "pages": z1 - z0}
    return np.concatenate(slabs, axis=2), info


def _to_xyz(stack, axes, path, channel):
    """Reorders a tifffile array (named axes, e.g. 'ZYX', 'TZCYX') to (x, y, z[, t]), or with several channels
    and no ``channel`` chosen to (x, y, z, c): a multichannel volume."""
    if "C" in axes and channel is None and stack.shape[axes.index("C")] > 1:
        count = stack.shape[axes.index("C")]
        if "T" in axes and stack.shape[axes.index("T")] > 1:
            raise VolumeReadError(
                path,
                "channels or frames, not both (pass channel=N for one channel's time series)",
                f"{count} channels and {stack.shape[axes.index('T')]} frames (axes {axes})",
            )
        if count > MAX_CHANNELS:
            raise VolumeReadError(path, f"at most {MAX_CHANNELS} channels (or pass channel=N)", f"{count} channels")
        moved = np.moveaxis(stack, axes.index("C"), -1)
        return _to_xyz(moved, axes.replace("C", "") + "T", path, None)  # (the channels ride where frames go)
    if "C" in axes:
        count = stack.shape[axes.index("C")]
        index = 0 if channel is None else int(channel)
        if not 0 <= index < count:
            raise VolumeReadError(path, f"channel in 0…{count - 1}", repr(channel))
        stack = np.take(stack, index, axis=axes.index("C"))
        axes = axes.replace("C", "")
    keep = [n for n, letter in enumerate(axes) if stack.shape[n] > 1 or letter in "YX"]
    stack = stack.reshape([stack.shape[n] for n in keep])
    axes = "".join(axes[n] for n in keep)
    depth = [letter for letter in axes if letter in DEPTH_AXES]
    if "S" in axes:
        raise VolumeReadError(
            path,
            "one sample per pixel (grey values)",
            f"{stack.shape[axes.index('S')]} samples per pixel (RGB or similar)",
        )
    if len(depth) == 0:
        return stack  # a 2D page: check_array names it
    unexpected = set(axes) - set("YXT") - set(depth[:1])
    if unexpected or len(depth) > 1:
        raise VolumeReadError(path, "axes Z, Y, X (and optionally T)", f"axes {axes} of shape {stack.shape}")
    order = [axes.index(letter) for letter in ("X", "Y", depth[0])]
    if "T" in axes:
        order.append(axes.index("T"))
    return np.transpose(stack, order)


def _channel_names(tif, count):
    """The channels' names from OME-XML's Channel elements or ImageJ's Labels, else "channel 1", …"""
    names = []
    if tif.is_ome and tif.ome_metadata:
        try:
            root = ElementTree.fromstring(tif.ome_metadata)
            names = [e.attrib.get("Name", "") for e in root.iter() if e.tag.rsplit("}", 1)[-1] == "Channel"]
        except ElementTree.ParseError:
            names = []
    names = [str(n).strip()[:40] for n in names[:count]]
    return [n or f"channel {c + 1}" for c, n in enumerate(names + [""] * (count - len(names)))]


def _file_spacing(tif):
    """(spacing (x, y, z) mm, source) from OME, ImageJ or the resolution tags of an open TiffFile."""
    if tif.is_ome and tif.ome_metadata:
        found = _ome_spacing(tif.ome_metadata)
        if found:
            return found, "OME-XML"
    page = tif.pages[0]
    xy = _resolution_mm(page)
    if tif.is_imagej and tif.imagej_metadata:
        meta = tif.imagej_metadata
        unit = meta.get("unit", "")
        try:
            per_unit = mm_per_unit(unit, tif.filehandle.path)
        except VolumeReadError:
            per_unit = None
        if per_unit:
            resolution = _resolution_pixels_per_unit(page)
            if resolution:
                x, y = (per_unit / r for r in resolution)
                z = (_number(meta.get("spacing"), float) or x / per_unit) * per_unit
                return (x, y, z), "ImageJ"
    if xy:
        return (xy[0], xy[1], xy[0]), "resolution tags (z spacing copies x)"
    return (1.0, 1.0, 1.0), "default 1 mm (none stored)"


def _resolution_pixels_per_unit(page):
    """(x, y) pixels per unit from XResolution/YResolution, or None when absent or degenerate."""
    try:
        values = [page.tags[name].value for name in ("XResolution", "YResolution")]
        per_unit = [float(numerator) / float(denominator) for numerator, denominator in values if denominator]
    except (KeyError, TypeError, ValueError):  # absent, or not a rational (a damaged tag: the default spacing)
        return None
    if len(per_unit) != 2 or min(per_unit) <= 0 or per_unit == [1.0, 1.0]:
        return None
    return per_unit


def _number(value, kind=int):
    """A tag's or metadata entry's value as one number (a damaged file may give a tuple or text): None if not."""
    if isinstance(value, (tuple, list)) and len(value) == 1:
        value = value[0]
    try:
        return kind(value)
    except (TypeError, ValueError):
        return None


def _resolution_mm(page):
    """(x, y) pixel size in mm from resolution tags with ResolutionUnit inch (2) or cm (3), else None."""
    tag = page.tags.get("ResolutionUnit")
    mm_per = {2: 25.4, 3: 10.0}.get(_number(tag.value) if tag is not None else 2)
    resolution = _resolution_pixels_per_unit(page)
    if mm_per is None or resolution is None or (mm_per == 25.4 and resolution[0] in SCREEN_DPI):
        return None
    return tuple(mm_per / r for r in resolution)


def _ome_spacing(xml_text):
    """(x, y, z) mm from the first OME Pixels element's PhysicalSize attributes (default unit µm), or None."""
    try:
        root = ElementTree.fromstring(xml_text)
    except ElementTree.ParseError:
        return None
    pixels = next((e for e in root.iter() if e.tag.rsplit("}", 1)[-1] == "Pixels"), None)
    if pixels is None or "PhysicalSizeX" not in pixels.attrib:
        return None
    sizes = []
    for axis in "XYZ":
        value = pixels.attrib.get(f"PhysicalSize{axis}")
        if value is None:
            sizes.append(sizes[0])
            continue
        unit = pixels.attrib.get(f"PhysicalSize{axis}Unit", "µm")
        sizes.append(float(value) * mm_per_unit(unit, "OME-XML"))
    return tuple(sizes)


def _read_folder(path, tifffile):
    """(array (x, y, z), spacing mm, source, metadata) of a folder of 2D TIFF slices in natural order."""
    names = sorted(
        (n for n in os.listdir(path) if n.lower().endswith(TIFF_EXTENSIONS) and os.path.isfile(os.path.join(path, n))),
        key=natural_key,
    )
    if not names:
        raise VolumeReadError(path, "a folder of numbered 2D TIFF slices", "no .tif/.tiff files")
    data = None
    spacing, source = (1.0, 1.0, 1.0), "default 1 mm (none stored)"
    for k, name in enumerate(names):
        cancel.checkpoint(k / len(names), "reading TIFF slices")
        file_path = os.path.join(path, name)
        try:
            with tifffile.TiffFile(file_path) as tif:
                page = tif.asarray()
                if k == 0:
                    spacing, source = _file_spacing(tif)
        except (tifffile.TiffFileError, OSError, ValueError, IndexError) as exc:
            raise VolumeReadError(file_path, "a readable 2D TIFF slice", f"{type(exc).__name__}: {exc}") from exc
        if page.ndim != 2:
            raise VolumeReadError(file_path, "a 2D grey-value slice", f"an image of shape {page.shape}")
        if data is None:
            data = np.empty((page.shape[1], page.shape[0], len(names)), dtype=page.dtype, order="F")
        elif page.shape != (data.shape[1], data.shape[0]) or page.dtype != data.dtype:
            raise VolumeReadError(
                file_path,
                f"a slice like the first: {data.shape[1]}×{data.shape[0]} {data.dtype}",
                f"{page.shape[0]}×{page.shape[1]} {page.dtype}",
            )
        data[:, :, k] = page.T
    extra = {"slice_files": [names[0], names[-1]], "slice_count": len(names)}
    return data, spacing, source, extra


def _compression(page):
    """The page's compression by name (tifffile gives a plain number for a code it does not know: fuzzing found it)."""
    code = page.compression
    return str(getattr(code, "name", f"unknown ({code})"))
