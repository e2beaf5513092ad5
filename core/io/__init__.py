"""Reads every common volume format into a Volume, true to physical size: a registry that picks the reader.

`read(path, **options)` chooses the reader by magic bytes first and extension second (raw binary
whenever a raw_* option is given), applies `crop` and `downsample` after reading, and returns a
`core.volume.Volume`. `detect(path)` names the format; `FORMATS` lists them with their extensions
and options. Every failure to read raises `VolumeReadError` (a ValueError) naming the file, what
was expected and what was found.

| format | module | library |
|---|---|---|
| NIfTI-1/2 (.nii, .nii.gz) | nifti | nibabel |
| DICOM series / multi-frame | dicom | pydicom |
| NRRD (.nrrd, .nhdr) | nrrd | pynrrd |
| TIFF stacks, OME-TIFF, slice folders | tiff | tifffile |
| raw binary | raw | numpy |
| NumPy (.npy, .npz) | numpy_io | numpy |
| MRC/CCP4 (.mrc, .map, .ccp4) | mrc | mrcfile |
| OpenDX (.dx, .dx.gz) | opendx | own parser (numpy) |
| OpenVDB (.vdb) | core.vdb | openvdb (Blender's) |
| OME-Zarr (NGFF 0.4/0.5, Zarr 2/3 folders) | ome_zarr, zarr_array | own reader (numcodecs for blosc, zstd, lz4) |

OME-Zarr is read lazily: one pyramid level, only the chunks of the crop box (``crop`` and ``downsample`` go to
the reader, which picks the level, instead of being applied after reading).
"""

import importlib
import os
from dataclasses import dataclass

from .. import cancel
from . import series
from ._common import (
    VDB_MAGIC,
    VolumeReadError,
    check_file,
    check_values_and_spacing,
    crop_and_downsample,
    format_bytes,
    max_volume_bytes,
    read_head,
    value_range,
)
from .dicom import file_is_dicom, is_dicom
from .mrc import is_mrc
from .nifti import is_nifti
from .nrrd import NRRD_MAGIC
from .numpy_io import NPY_MAGIC, ZIP_MAGIC
from .ome_zarr import ZARR_FILES, is_ome_zarr
from .opendx import looks_like_dx
from .tiff import TIFF_EXTENSIONS, is_tiff

__all__ = ["FORMATS", "Format", "VolumeReadError", "detect", "is_ome_zarr", "read"]


@dataclass(frozen=True)
class Format:
    """One format family: its name, a label for menus, extensions, reader (module, function) and options."""

    name: str
    label: str
    extensions: tuple
    module: str
    function: str = "read"
    options: tuple = ()

    def reader(self):
        return getattr(importlib.import_module(self.module, __package__), self.function)


FORMATS = {
    f.name: f
    for f in (
        Format("nifti", "NIfTI", (".nii", ".nii.gz"), ".nifti", options=("channels",)),
        Format("dicom", "DICOM series", (".dcm", ".dicom", ".ima"), ".dicom", options=("series_uid",)),
        Format("nrrd", "NRRD", (".nrrd", ".nhdr"), ".nrrd"),
        Format(
            "tiff", "TIFF stack", (".tif", ".tiff", ".ome.tif", ".ome.tiff"), ".tiff", options=("spacing", "channel")
        ),
        Format(
            "raw",
            "Raw binary",
            (".raw", ".bin", ".img", ".dat"),
            ".raw",
            options=("raw_shape", "raw_dtype", "raw_byte_order", "raw_offset", "raw_spacing"),
        ),
        Format("numpy", "NumPy", (".npy", ".npz"), ".numpy_io", options=("array_name", "spacing")),
        Format(
            "mrc", "MRC/CCP4 map", (".mrc", ".map", ".ccp4", ".mrcs", ".rec", ".mrc.gz", ".map.gz", ".ccp4.gz"), ".mrc"
        ),
        Format("opendx", "OpenDX", (".dx", ".dx.gz"), ".opendx"),
        Format(
            "ome_zarr",
            "OME-Zarr",
            (".zarr", ".ome.zarr"),
            ".ome_zarr",
            options=("level", "channel", "timepoint", "max_voxels", "planes"),
        ),
        Format(
            "vdb", "OpenVDB", (".vdb",), "..vdb", function="read_vdb_file", options=("grid_name", "scene_units_per_mm")
        ),
    )
}

READERS_THAT_CROP = ("ome_zarr", "tiff")
"""Readers that take ``crop`` and ``downsample`` themselves and read only what they keep."""
HEAD_BYTES = 4096
_STRICT = os.environ.get("VOXEL_OPTICS_STRICT_READERS") == "1"
"""Set by the tests: a TypeError, AttributeError or NameError inside a reader is a bug of ours, not a bad file."""


def detect(path):
    """The FORMATS name of a file or folder, from its magic bytes, else its extension."""
    path = os.fspath(path)
    if is_ome_zarr(path):  # a Zarr folder, or one of its metadata files
        return "ome_zarr"
    if os.path.isdir(path):
        return _detect_folder(path)
    check_file(path)
    first = read_head(path, HEAD_BYTES, decompress=False)
    head = read_head(path, HEAD_BYTES)
    lower = os.path.basename(path).lower()
    if first.startswith(NRRD_MAGIC):
        return "nrrd"
    if first[:4] == VDB_MAGIC:
        return "vdb"
    if first.startswith(NPY_MAGIC) or (first.startswith(ZIP_MAGIC) and lower.endswith(".npz")):
        return "numpy"
    if is_dicom(first):
        return "dicom"
    if is_tiff(first):
        return "tiff"
    if is_nifti(head):
        return "nifti"
    if is_mrc(head):
        return "mrc"
    if looks_like_dx(head):
        return "opendx"
    by_extension = [f for f in FORMATS.values() if lower.endswith(f.extensions)]
    if by_extension:
        return max(by_extension, key=lambda f: max(len(e) for e in f.extensions if lower.endswith(e))).name
    raise VolumeReadError(
        path,
        "a volume format: " + ", ".join(f.label for f in FORMATS.values()),
        f"extension {os.path.splitext(lower)[1]!r} and first bytes {first[:16]!r}",
    )


def _raised_here(exc):
    """True when the exception was raised in this package's own code (not in a library it calls)."""
    tb = exc.__traceback__
    while tb.tb_next is not None:
        tb = tb.tb_next
    return os.path.abspath(tb.tb_frame.f_code.co_filename).startswith(_PACKAGE_ROOT)


_PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


def _detect_folder(path):
    """'dicom' for a folder (tree) with DICOM files, 'tiff' for one of TIFF slices (a Zarr folder: see detect)."""
    names = sorted(os.listdir(path))
    if any(file_is_dicom(os.path.join(root, name)) for root, _, files in os.walk(path) for name in files):
        return "dicom"
    if any(name.lower().endswith(TIFF_EXTENSIONS) for name in names):
        return "tiff"
    raise VolumeReadError(
        path,
        "a folder with a DICOM series, numbered TIFF slices or an OME-Zarr image (" + ", ".join(ZARR_FILES) + ")",
        f"{len(names)} entries and no readable series" + (f" (e.g. {names[:3]})" if names else ""),
    )


def read(path, format_name=None, crop=None, downsample=1, **options):
    """Reads a volume file or folder, or a time series of files (a pattern with ``*``: core.io.series); options go
    to its reader (see FORMATS[name].options).

    format_name forces a reader; raw binary is chosen whenever a raw_* option is given. crop
    ((i0, i1), (j0, j1), (k0, k1)), half-open index ranges, and downsample (integer block-mean
    factor) are applied after reading, the affine adjusted to keep the volume where it was.
    """
    path = os.fspath(path)
    if series.is_series(path):  # one file per frame: a 4D Volume, each frame read (cropped, downsampled) as below
        return series.read_series(path, read, format_name=format_name, crop=crop, downsample=downsample, **options)
    if format_name is None:
        format_name = "raw" if any(key.startswith("raw_") for key in options) else detect(path)
    if format_name not in FORMATS:
        raise ValueError(f"unknown format {format_name!r}; known: {sorted(FORMATS)}")
    fmt = FORMATS[format_name]
    unexpected = sorted(set(options) - set(fmt.options))
    if unexpected:
        raise TypeError(
            f"the {fmt.label} reader takes no option {', '.join(unexpected)} "
            f"(it takes: {', '.join(fmt.options) or 'none'})"
        )
    lazy = fmt.name in READERS_THAT_CROP and (crop is not None or downsample != 1 or fmt.name == "ome_zarr")
    if lazy:  # the reader crops and downsamples while it reads (an OME-Zarr's level, a TIFF stack's pages)
        options.update(crop=crop, downsample=downsample)
    limit = max_volume_bytes()  # a bad $VOXEL_OPTICS_MAX_VOLUME_BYTES is said as such, not as a bad file
    try:
        with cancel.phase(0.0, 0.9, "reading"):  # (Cancelled is no Exception: it passes the handlers below)
            volume = fmt.reader()(path, **options)
    except VolumeReadError:
        raise
    except MemoryError as exc:  # a reader's allocation this machine cannot give: a message, never the exception
        raise VolumeReadError(
            path, f"a volume that fits in memory (readers may use {format_bytes(limit)})", f"{exc}"
        ) from None
    except Exception as exc:  # whatever a parser of an untrusted file raises (numpy's tokenizer, struct, zlib, a
        # library's own errors: tools/fuzz.py finds them) means the file cannot be read: said as such, chained
        if _STRICT and isinstance(exc, (TypeError, AttributeError, NameError)) and _raised_here(exc):
            raise  # the tests' setting: in our own code these are mistakes of ours, not a bad file's
        raise VolumeReadError(path, f"a {fmt.label} file its reader can parse", f"{type(exc).__name__}: {exc}") from exc
    volume = check_values_and_spacing(volume, path)
    volume.metadata.update({"path": os.path.abspath(path), "format": fmt.name})
    if not lazy and (crop is not None or downsample != 1):
        volume = crop_and_downsample(volume, crop, downsample)
        volume.metadata["value_range"] = list(value_range(volume.data))
    volume.metadata["shape"] = [int(n) for n in volume.data.shape]
    volume.metadata["spacing_mm"] = [float(s) for s in volume.spacing]
    volume.metadata["original_dtype"] = volume.data.dtype.name
    return volume
