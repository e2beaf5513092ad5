"""Reads DICOM series (a folder of slices, several series in one folder, or one multi-frame file) with pydicom.

World space is DICOM's patient LPS in mm. Index i runs along a row (ImageOrientationPatient's first
vector, spaced by PixelSpacing[1]), j down the columns (its second vector, PixelSpacing[0]), k along
the slice normal (row × column): slices are sorted by their ImagePositionPatient projected on the
normal, and the k axis is the mean step between sorted positions (so a gantry tilt stays in the
affine). Enhanced multi-frame files take their geometry from the functional groups; legacy
multi-frame files (RT dose, NM) from GridFrameOffsetVector or the slice spacing.

Stored values become physical ones by RescaleSlope/RescaleIntercept (per slice): CT in HU, kept as
integers when the slope is 1 and the intercept whole (int16 when the range fits), else float32.
A folder with several series reads the one with the most images unless `series_uid` names another;
metadata says which was read and lists the others. Compressed transfer syntaxes other than RLE and
deflate need decoder plugins (pylibjpeg, GDCM) that are not bundled: such files raise a clear error.
"""

import os

import numpy as np

from .. import cancel
from ..volume import Volume
from ._common import VolumeReadError, check_array, check_file, value_range

DICM_OFFSET = 128
DICM_MAGIC = b"DICM"
POSITION_TOLERANCE_MM = 1e-3


def is_dicom(head):
    """True when the first bytes (≥ 132) carry the DICOM preamble's 'DICM'."""
    return head[DICM_OFFSET : DICM_OFFSET + 4] == DICM_MAGIC


def file_is_dicom(path):
    try:
        with open(path, "rb") as handle:
            return is_dicom(handle.read(DICM_OFFSET + 4))
    except OSError:
        return False


def read(path, series_uid=None):
    """A DICOM folder (or one of its slices, or a multi-frame file) as a Volume of one series."""
    import pydicom

    if os.path.isdir(path):
        files = [os.path.join(root, name) for root, _, names in os.walk(path) for name in sorted(names)]
        where = path
    else:
        path = check_file(path, "a DICOM file")
        if not file_is_dicom(path):
            raise VolumeReadError(path, "a DICOM file ('DICM' at byte 128)", "no DICOM preamble")
        first = _read_header(path, pydicom)
        if _number(first, "NumberOfFrames", 1, path) > 1:
            return _read_multiframe(path, pydicom)
        where = os.path.dirname(path) or "."
        files = [os.path.join(where, name) for name in sorted(os.listdir(where))]
        series_uid = series_uid or str(first.get("SeriesInstanceUID", ""))
    series = _group_series(files, pydicom)
    if not series:
        raise VolumeReadError(where, "a folder holding a DICOM image series", "no DICOM images")
    summary = [
        {
            "series_uid": uid,
            "description": str(items[0][1].get("SeriesDescription", "")),
            "modality": str(items[0][1].get("Modality", "")),
            "images": _image_count(items),
        }
        for uid, items in series.items()
    ]
    if series_uid is None:
        series_uid = max(summary, key=lambda s: s["images"])["series_uid"]
    elif series_uid not in series:
        raise VolumeReadError(
            where, f"a series with SeriesInstanceUID {series_uid!r}", f"series {[s['series_uid'] for s in summary]}"
        )
    items = series[series_uid]
    if len(items) == 1 and _number(items[0][1], "NumberOfFrames", 1, items[0][0]) > 1:
        volume = _read_multiframe(items[0][0], pydicom)
    else:
        volume = _read_slices(where, items, pydicom)
    volume.metadata["series_count"] = len(series)
    volume.metadata["other_series"] = [s for s in summary if s["series_uid"] != series_uid]
    return volume


def _number(header, name, default, path, kind=int):
    """One numeric attribute as kind, default when absent or empty; a clear error for a list or a non-number
    (a damaged or hostile header can hold several values or text where one number belongs)."""
    value = header.get(name, default)
    if value is None or value == "":
        return kind(default)
    if not isinstance(value, (str, bytes, int, float)):
        try:
            count = len(value)
        except TypeError:
            count = None
        if count is not None:
            raise VolumeReadError(path, f"one {name} value", f"{count} values")
    try:
        number = kind(value)
    except (TypeError, ValueError, OverflowError):
        raise VolumeReadError(path, f"a numeric {name}", repr(value)[:80]) from None
    if kind is float and not np.isfinite(number):
        raise VolumeReadError(path, f"a finite {name}", repr(value)[:80])
    return number


def _vector(values, name, path, size=None):
    """A list of numbers (positions, offsets) as float64, a clear error when one is not a number."""
    try:
        vector = np.array([float(v) for v in values], dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise VolumeReadError(path, f"numbers in {name}", repr(values)[:80]) from None
    if (size is not None and vector.size != size) or not np.all(np.isfinite(vector)):
        raise VolumeReadError(path, f"{size or 'finite'} finite numbers in {name}", repr(vector.tolist())[:80])
    return vector


def _read_header(path, pydicom):
    try:
        return pydicom.dcmread(path, stop_before_pixels=True)
    except (pydicom.errors.InvalidDicomError, OSError, ValueError, EOFError, KeyError) as exc:
        raise VolumeReadError(path, "a readable DICOM header", f"{type(exc).__name__}: {exc}") from exc


def _group_series(files, pydicom):
    """{SeriesInstanceUID: [(path, header), …]} of the DICOM images (with Rows/Columns) among files."""
    series = {}
    for file_path in files:
        if not os.path.isfile(file_path) or not file_is_dicom(file_path):
            continue
        try:
            header = pydicom.dcmread(file_path, stop_before_pixels=True)
        except (pydicom.errors.InvalidDicomError, OSError, ValueError, EOFError, KeyError):
            continue  # an unreadable stray file does not spoil the series beside it
        if "Rows" not in header or "Columns" not in header:
            continue  # DICOMDIR, structured reports, presentation states
        series.setdefault(str(header.get("SeriesInstanceUID", "")), []).append((file_path, header))
    return series


def _image_count(items):
    return sum(_number(header, "NumberOfFrames", 1, file_path) for file_path, header in items)


def _orientation(header, path):
    """(row direction, column direction, normal) unit vectors from ImageOrientationPatient."""
    try:
        cosines = np.array([float(v) for v in header.ImageOrientationPatient], dtype=np.float64)
    except (AttributeError, TypeError, ValueError):
        raise VolumeReadError(path, "ImageOrientationPatient (6 direction cosines)", "none") from None
    if cosines.shape != (6,):
        raise VolumeReadError(path, "ImageOrientationPatient with 6 values", f"{cosines.size}")
    row, column = cosines[:3], cosines[3:]
    normal = np.cross(row, column)
    if not np.isclose(np.linalg.norm(normal), 1.0, atol=1e-3):
        raise VolumeReadError(path, "orthonormal ImageOrientationPatient", f"{cosines.tolist()}")
    return row, column, normal


def _pixel_spacing(header, path):
    """(row spacing, column spacing) in mm: PixelSpacing (or ImagerPixelSpacing)."""
    spacing = header.get("PixelSpacing") or header.get("ImagerPixelSpacing")
    if spacing is None or isinstance(spacing, (str, bytes, int, float)) or len(spacing) != 2:
        raise VolumeReadError(path, "PixelSpacing (2 values, mm)", repr(spacing)[:80])
    row_spacing, column_spacing = _vector(spacing, "PixelSpacing", path, 2)
    if row_spacing <= 0 or column_spacing <= 0:
        raise VolumeReadError(path, "positive PixelSpacing (mm)", f"{spacing!r}"[:80])
    return float(row_spacing), float(column_spacing)


def _rescale(headers, path):
    """(slopes, intercepts) per image."""
    slopes = np.array([_number(h, "RescaleSlope", 1, path, float) for h in headers])
    intercepts = np.array([_number(h, "RescaleIntercept", 0, path, float) for h in headers])
    return slopes, intercepts


def _output_dtype(header, slopes, intercepts, path):
    """The dtype of rescaled values: integer when every slope is 1 and every intercept whole."""
    if np.all(slopes == 1.0) and np.all(intercepts == np.round(intercepts)):
        bits = _number(header, "BitsStored", _number(header, "BitsAllocated", 16, path), path)
        if not 1 <= bits <= 64:
            raise VolumeReadError(path, "BitsStored between 1 and 64", f"{bits}")
        signed = _number(header, "PixelRepresentation", 0, path) == 1
        low = -(2 ** (bits - 1)) if signed else 0
        high = 2 ** (bits - 1) - 1 if signed else 2**bits - 1
        low, high = low + intercepts.min(), high + intercepts.max()
        for dtype in (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32):
            info = np.iinfo(dtype)
            if info.min <= low and high <= info.max:
                return np.dtype(dtype)
        return np.dtype(np.int64)
    return np.dtype(np.float32)


def _pixels(dataset, path):
    """The decoded pixel array of a full dataset, as a clear error when no decoder is available."""
    if _number(dataset, "SamplesPerPixel", 1, path) != 1:
        raise VolumeReadError(
            path,
            "grey-value images (SamplesPerPixel 1)",
            f"SamplesPerPixel {dataset.SamplesPerPixel} ({dataset.get('PhotometricInterpretation')})",
        )
    try:
        return dataset.pixel_array
    except (NotImplementedError, RuntimeError, ValueError, AttributeError) as exc:
        syntax = dataset.file_meta.get("TransferSyntaxUID", "unknown")
        name = getattr(syntax, "name", str(syntax))
        raise VolumeReadError(
            path, "pixel data pydicom can decode (uncompressed, RLE, deflate)", f"{name}: {type(exc).__name__}: {exc}"
        ) from exc


def _units_and_modality(header):
    modality = str(header.get("Modality", ""))
    rescale_type = str(header.get("RescaleType", "") or "")
    if modality == "CT":
        units = rescale_type if rescale_type and rescale_type != "US" else "HU"
    elif modality == "RTDOSE":
        units = str(header.get("DoseUnits", "GY"))
    else:
        units = rescale_type or str(header.get("Units", "") or "") or "a.u."
    return units, modality


def _base_metadata(header, pydicom, path):
    return {
        "reader": f"pydicom {pydicom.__version__}",
        "space": "LPS",
        "series_uid": str(header.get("SeriesInstanceUID", "")),
        "series_description": str(header.get("SeriesDescription", "")),
        "study_description": str(header.get("StudyDescription", "")),
        "modality_dicom": str(header.get("Modality", "")),
        "manufacturer": str(header.get("Manufacturer", "")),
        "photometric": str(header.get("PhotometricInterpretation", "")),
        "stored_bits": _number(header, "BitsStored", 0, path),
    }


def _slice_affine(row, column, pixel_spacing, first_position, k_step):
    affine = np.eye(4)
    affine[:3, 0] = row * pixel_spacing[1]
    affine[:3, 1] = column * pixel_spacing[0]
    affine[:3, 2] = k_step
    affine[:3, 3] = first_position
    return affine


def _sorted_positions(positions, normal, where):
    """(order, k step vector, metadata) for slice positions sorted along the normal."""
    distances = positions @ normal
    order = np.argsort(distances, kind="stable")
    steps = np.diff(distances[order])
    if np.any(steps < POSITION_TOLERANCE_MM):
        repeats = int(np.sum(steps < POSITION_TOLERANCE_MM))
        raise VolumeReadError(
            where, "one image per slice position", f"{repeats} images repeating a position (multi-echo or time series)"
        )
    step = (positions[order[-1]] - positions[order[0]]) / (len(order) - 1)
    extra = {"slice_spacing_mm": float(np.mean(steps))}
    if steps.max() - steps.min() > 0.01 * steps.mean():
        extra["warnings"] = [f"slice spacing varies from {steps.min():.4g} to {steps.max():.4g} mm; the mean is used"]
    return order, step, extra


def _read_slices(where, items, pydicom):
    """A Volume from single-frame images of one series (the largest group sharing one orientation)."""
    if len(items) < 2:
        raise VolumeReadError(items[0][0], "a 3D series (several slices)", "a single 2D image")
    groups = {}
    for file_path, header in items:
        row, column, _ = _orientation(header, file_path)
        size = (_number(header, "Rows", 0, file_path), _number(header, "Columns", 0, file_path))
        key = tuple(np.round(np.concatenate([row, column]), 4)) + size
        groups.setdefault(key, []).append((file_path, header))
    chosen = max(groups.values(), key=len)
    if len(chosen) < 2:
        raise VolumeReadError(
            where,
            "a 3D series (several slices sharing one orientation and size)",
            f"{len(items)} images in {len(groups)} orientations or sizes",
        )
    first = chosen[0][1]
    row, column, normal = _orientation(first, chosen[0][0])
    pixel_spacing = _pixel_spacing(first, chosen[0][0])
    try:
        positions = np.array([_vector(h.ImagePositionPatient, "ImagePositionPatient", p, 3) for p, h in chosen])
    except AttributeError:
        raise VolumeReadError(where, "ImagePositionPatient on every slice", "a slice without it") from None
    order, k_step, extra = _sorted_positions(positions, normal, where)
    chosen = [chosen[n] for n in order]
    headers = [h for _, h in chosen]
    slopes, intercepts = _rescale(headers, where)
    dtype = _output_dtype(first, slopes, intercepts, chosen[0][0])
    rows, columns = (_number(first, "Rows", 0, where), _number(first, "Columns", 0, where))
    data = np.empty((columns, rows, len(chosen)), dtype=dtype, order="F")
    for k, (file_path, _) in enumerate(chosen):
        cancel.checkpoint(k / len(chosen), "reading DICOM slices")
        try:
            dataset = pydicom.dcmread(file_path)
        except (pydicom.errors.InvalidDicomError, OSError, ValueError, EOFError) as exc:
            raise VolumeReadError(file_path, "a readable DICOM slice", f"{type(exc).__name__}: {exc}") from exc
        pixels = _pixels(dataset, file_path)
        if pixels.shape != (rows, columns):
            raise VolumeReadError(file_path, f"{rows}×{columns} pixels like the series' first slice", f"{pixels.shape}")
        if slopes[k] == 1.0 and intercepts[k] == 0.0:
            data[:, :, k] = pixels.T
        else:
            data[:, :, k] = (pixels.T * slopes[k] + intercepts[k]).astype(dtype, copy=False)
    data = check_array(data, where)
    units, modality = _units_and_modality(first)
    metadata = {
        **_base_metadata(first, pydicom, chosen[0][0]),
        **extra,
        "slice_count": len(chosen),
        "rescale_slope": sorted(set(slopes.tolist())),
        "rescale_intercept": sorted(set(intercepts.tolist())),
        "value_range": list(value_range(data)),
    }
    dropped = len(items) - len(chosen)
    if dropped:
        metadata["dropped_images"] = f"{dropped} images of other orientations or sizes (e.g. localizers)"
    name = str(first.get("SeriesDescription", "") or os.path.basename(os.path.normpath(where)) or "dicom")
    affine = _slice_affine(row, column, pixel_spacing, positions[order[0]], k_step)
    return Volume(data, affine, name, units, modality, metadata)


def _frame_attribute(dataset, frame, sequence, attribute):
    """An attribute of a functional-group sequence, per-frame first, then shared; None when absent."""
    for groups, index in (("PerFrameFunctionalGroupsSequence", frame), ("SharedFunctionalGroupsSequence", 0)):
        group = dataset.get(groups)
        if group is not None and len(group) > index and sequence in group[index]:
            item = group[index][sequence][0]
            if attribute in item:
                return item[attribute].value
    return None


def _enhanced_geometry(dataset, frames, path, pydicom):
    """(row, column, normal, pixel spacing, frame positions, slopes, intercepts) of an enhanced multi-frame
    file, from its shared and per-frame functional groups."""
    orientation = _frame_attribute(dataset, 0, "PlaneOrientationSequence", "ImageOrientationPatient")
    spacing = _frame_attribute(dataset, 0, "PixelMeasuresSequence", "PixelSpacing")
    positions = [_frame_attribute(dataset, f, "PlanePositionSequence", "ImagePositionPatient") for f in range(frames)]
    if orientation is None or spacing is None or any(p is None for p in positions):
        raise VolumeReadError(
            path, "plane orientation, pixel measures and a plane position per frame", "incomplete functional groups"
        )
    header = pydicom.Dataset()
    header.ImageOrientationPatient, header.PixelSpacing = orientation, spacing

    def rescale(attribute, default):
        values = [_frame_attribute(dataset, f, "PixelValueTransformationSequence", attribute) for f in range(frames)]
        return np.array([default if v is None or v == "" else _vector([v], attribute, path, 1)[0] for v in values])

    row, column, normal = _orientation(header, path)
    positions = np.array([_vector(p, "ImagePositionPatient", path, 3) for p in positions])
    return (
        row,
        column,
        normal,
        _pixel_spacing(header, path),
        positions,
        rescale("RescaleSlope", 1),
        rescale("RescaleIntercept", 0),
    )


def _legacy_geometry(dataset, frames, path, pydicom):
    """(row, column, normal, pixel spacing, frame positions, slopes, intercepts) of a legacy multi-frame file:
    the first frame's position and the frame offsets (GridFrameOffsetVector, else the slice spacing)."""
    row, column, normal = _orientation(dataset, path)
    pixel_spacing = _pixel_spacing(dataset, path)
    if "ImagePositionPatient" not in dataset:
        raise VolumeReadError(path, "ImagePositionPatient", "none")
    first = _vector(dataset.ImagePositionPatient, "ImagePositionPatient", path, 3)
    offsets = dataset.get("GridFrameOffsetVector")
    if offsets is None:
        step = _number(dataset, "SpacingBetweenSlices", 0, path, float) or _number(
            dataset, "SliceThickness", 0, path, float
        )
        if step <= 0:
            raise VolumeReadError(path, "GridFrameOffsetVector, SpacingBetweenSlices or SliceThickness", "none of them")
        offsets = np.arange(frames) * step
    positions = first + np.outer(_vector(offsets, "GridFrameOffsetVector", path, frames), normal)
    slopes, intercepts = _rescale([dataset] * frames, path)
    if "DoseGridScaling" in dataset:
        slopes = slopes * _number(dataset, "DoseGridScaling", 1, path, float)
    return row, column, normal, pixel_spacing, positions, slopes, intercepts


def _read_multiframe(path, pydicom):
    """A Volume from one multi-frame file (enhanced functional groups, or legacy with frame offsets)."""
    try:
        dataset = pydicom.dcmread(path)
    except (pydicom.errors.InvalidDicomError, OSError, ValueError, EOFError) as exc:
        raise VolumeReadError(path, "a readable multi-frame DICOM file", f"{type(exc).__name__}: {exc}") from exc
    frames = _number(dataset, "NumberOfFrames", 1, path)
    pixels = _pixels(dataset, path)
    if pixels.ndim != 3 or pixels.shape[0] != frames:
        raise VolumeReadError(
            path, f"{frames} frames of {dataset.Rows}×{dataset.Columns} pixels", f"pixel data of shape {pixels.shape}"
        )
    enhanced = "PerFrameFunctionalGroupsSequence" in dataset or "SharedFunctionalGroupsSequence" in dataset
    geometry = _enhanced_geometry if enhanced else _legacy_geometry
    row, column, normal, pixel_spacing, positions, slopes, intercepts = geometry(dataset, frames, path, pydicom)
    order, k_step, extra = _sorted_positions(positions, normal, path)
    dtype = _output_dtype(dataset, slopes, intercepts, path)
    stack = np.transpose(pixels, (2, 1, 0))[:, :, order]
    if np.all(slopes == 1.0) and np.all(intercepts == 0.0):
        data = stack.astype(dtype, copy=False)
    else:
        data = (stack * slopes[order] + intercepts[order]).astype(dtype, copy=False)
    data = check_array(data, path)
    units, modality = _units_and_modality(dataset)
    metadata = {
        **_base_metadata(dataset, pydicom, path),
        **extra,
        "frame_source": "enhanced" if enhanced else "legacy",
        "slice_count": frames,
        "rescale_slope": sorted(set(slopes.tolist())),
        "rescale_intercept": sorted(set(intercepts.tolist())),
        "value_range": list(value_range(data)),
    }
    name = str(dataset.get("SeriesDescription", "") or os.path.splitext(os.path.basename(path))[0])
    affine = _slice_affine(row, column, pixel_spacing, positions[order[0]], k_step)
    return Volume(data, affine, name, units, modality, metadata)
