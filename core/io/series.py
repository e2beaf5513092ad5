"""A time series given as one file per frame (``vol_000.nii.gz``, ``vol_001.nii.gz`` …): read as one 4D Volume.

A series is named by a pattern with ``*`` (and ``?``) in its file name, as a spec or the import writes it
(``frames/vol_*.nii.gz``); its frames are the matching files in natural order (``vol_2`` before ``vol_10``). Every
frame must have the first's shape, dtype class, affine and units, or the series is refused with a message naming
the frame that differs. The frames are stacked on a fourth axis, as a 4D NIfTI's are, and become a VDB sequence
on import.
"""

import glob
import os
import re

import numpy as np

from .. import cancel
from ._common import VolumeReadError, max_volume_bytes

MAX_FRAMES = 10_000
"""Most files one series may have (more is a pattern that matches too much)."""


def is_series(path):
    """True when ``path`` names a series: a ``*`` or ``?`` in its file name."""
    return any(c in os.path.basename(os.fspath(path)) for c in "*?")


def _natural(name):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def series_paths(pattern):
    """The files of series ``pattern``, in natural order; VolumeReadError unless at least two match."""
    pattern = os.fspath(pattern)
    found = sorted((p for p in glob.glob(pattern) if os.path.isfile(p)), key=lambda p: _natural(os.path.basename(p)))
    if len(found) < 2:
        raise VolumeReadError(
            pattern, "a pattern matching two or more files, one per frame", f"{len(found)} matching file(s)"
        )
    if len(found) > MAX_FRAMES:
        raise VolumeReadError(pattern, f"at most {MAX_FRAMES} frames", f"{len(found)} matching files")
    return found


def pattern_of(paths):
    """The series pattern of the selected ``paths`` (one folder): their common start and end around ``*``;
    VolumeReadError when that pattern would match other files too, or the files are not in one folder."""
    paths = [os.path.abspath(p) for p in paths]
    folders = {os.path.dirname(p) for p in paths}
    if len(folders) != 1:
        raise VolumeReadError(paths[0], "the frames of a series in one folder", f"{len(folders)} folders")
    names = [os.path.basename(p) for p in paths]
    start = os.path.commonprefix(names)
    end = os.path.commonprefix([n[::-1] for n in names])[::-1]
    end = end[max(0, len(end) - (min(len(n) for n in names) - len(start))) :]  # start and end may not overlap
    start, end = start.rstrip("0123456789"), end.lstrip("0123456789")  # the frame number is the star's
    pattern = os.path.join(folders.pop(), f"{start}*{end}")
    matched = sorted(os.path.abspath(p) for p in glob.glob(pattern) if os.path.isfile(p))
    if matched != sorted(paths):
        extra = sorted(set(matched) - set(paths))
        raise VolumeReadError(
            pattern,
            "the selected files to be every file the pattern matches (select all frames of one series)",
            f"{len(matched)} files match, {len(paths)} selected"
            + (f", e.g. also {os.path.basename(extra[0])}" if extra else ""),
        )
    return pattern


def read_series(pattern, read, **options):
    """The frames of ``pattern`` (:func:`series_paths`), each read by ``read(path, **options)`` (core.io.read), as
    one Volume whose data is (nx, ny, nz, frames); its metadata lists the frame files."""
    paths = series_paths(pattern)
    first = read(paths[0], **options)
    if first.data.ndim != 3:
        raise VolumeReadError(paths[0], "one 3D volume per frame file", f"shape {first.data.shape}")
    frame_bytes = first.data.nbytes
    if frame_bytes * len(paths) > max_volume_bytes():
        raise VolumeReadError(
            pattern, f"a series that fits in memory ({max_volume_bytes()} bytes)", f"{len(paths)} × {frame_bytes} bytes"
        )
    data = np.empty(first.data.shape + (len(paths),), dtype=first.data.dtype)
    data[..., 0] = first.data
    for index, path in enumerate(paths[1:], start=1):
        cancel.checkpoint(index / len(paths), f"reading frame {index + 1} of {len(paths)}")
        frame = read(path, **options)
        for what, want, got in (
            ("shape", first.data.shape, frame.data.shape),
            ("affine", np.round(first.affine, 6).tolist(), np.round(frame.affine, 6).tolist()),
            ("units", first.units, frame.units),
            ("data type", first.data.dtype.name, frame.data.dtype.name),
        ):
            if want != got:
                raise VolumeReadError(
                    path, f"frame {index + 1} of the series with the {what} of {os.path.basename(paths[0])} ({want})",
                    f"{got}",
                )  # fmt: skip
        data[..., index] = frame.data
    metadata = dict(first.metadata, series=[os.path.abspath(p) for p in paths], path=os.path.abspath(pattern))
    metadata["shape"] = [int(n) for n in data.shape]
    stem = re.sub(r"(\.[A-Za-z0-9]+)+$", "", os.path.basename(pattern))
    name = re.sub(r"[*?]+", "", stem).strip("_-. ") or first.name
    return type(first)(
        data=data, affine=first.affine, name=name, units=first.units, modality=first.modality, metadata=metadata
    )
