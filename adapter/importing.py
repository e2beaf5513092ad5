"""Importing a file or a sample as a Voxel Optics volume: read (core.io), crop and downsample, choose the scene
scale, make the Volume object (volume_object.create_volume_object) and record the options used.

One path for the Import operator and for render specs: ``ImportOptions`` holds the operator's settings, made
from its properties (:meth:`ImportOptions.of_operator`) or from a spec (:meth:`ImportOptions.of_spec`, its
decimals rounded to single precision as the operator's float properties would hold them, so that a spec
re-imports exactly what the UI imported).
"""

import json
import os
from dataclasses import dataclass, fields

import numpy as np

from ..core import cancel
from ..core import io as core_io
from ..core import labels as core_labels
from ..core.io._common import crop_and_downsample
from ..core.spec import SAMPLE_PREFIX, UNIT_SCALE, automatic_scale, float32_decimal
from ..sample_data import synthetic
from .paths import cache_dir
from .progress import Progress
from .volume_object import create_volume_object, write_frames

UNIT_ITEMS = [
    ("AUTO", "Automatic", "Millimetres, unless the voxels are too small for OpenVDB at that scale: then µm or Å → mm"),
    ("MM", "Millimetres", "1 mm of the scan = 1 mm in the scene (0.001 scene units)"),
    ("UM", "Micrometres to mm", "1 µm of the scan = 1 mm in the scene (microscopy)"),
    ("ANGSTROM", "Ångström to mm", "1 Å of the scan = 1 mm in the scene (molecules, maps)"),
    ("CUSTOM", "Custom", "Scene units per millimetre of the scan"),
]
IMPORT_ERRORS = (core_io.VolumeReadError, ValueError, TypeError, OSError, RuntimeError)  # LabelError: a ValueError
"""What a bad file or bad options raise while importing."""


def _single(value):
    """A number as a single-precision property holds it."""
    return float(np.float32(value))


@dataclass
class ImportOptions:
    """The Import operator's settings (its property names and defaults)."""

    unit_scale: str = "AUTO"
    scene_units_per_mm: float = 0.001
    max_voxels: int = 0
    downsample: int = 1
    use_crop: bool = False
    crop_min: tuple = (0, 0, 0)
    crop_max: tuple = (0, 0, 0)
    raw_shape: tuple = (0, 0, 0)
    raw_dtype: str = "uint8"
    raw_byte_order: str = "LITTLE"
    raw_offset: int = 0
    raw_spacing: tuple = (1.0, 1.0, 1.0)
    series_uid: str = ""
    prune_tolerance: float = 0.0
    labels: str = "AUTO"
    label_table: str = ""
    channel: int = -1
    fourth_axis: str = "TIME"
    level: int = -1
    timepoint: int = -1

    @classmethod
    def of_operator(cls, operator):
        """The settings of an operator with these properties (vectors as tuples)."""
        values = {f.name: getattr(operator, f.name) for f in fields(cls)}
        return cls(
            **{k: tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v for k, v in values.items()}
        )

    @classmethod
    def of_spec(cls, input_spec):
        """The settings of a spec's input (core.spec.InputSpec), rounded as the operator's float properties are."""
        options = cls(**input_spec.import_options())
        options.scene_units_per_mm = _single(options.scene_units_per_mm)
        options.raw_spacing = tuple(_single(v) for v in options.raw_spacing)
        return options

    def reader_options(self, path):
        """core.io.read's keyword arguments for ``path``."""
        options = {}
        if path.lower().endswith(".raw") or any(self.raw_shape):
            options.update(
                raw_shape=tuple(self.raw_shape),
                raw_dtype=self.raw_dtype,
                raw_byte_order=self.raw_byte_order,
                raw_offset=self.raw_offset,
                raw_spacing=tuple(self.raw_spacing),
            )
        if self.series_uid:
            options["series_uid"] = self.series_uid
        if core_io.is_ome_zarr(path):  # read lazily: one level (the camera's: adapter.ome_zarr), the crop's chunks
            options.update(level=self.level, max_voxels=self.max_voxels or None)
            if self.channel >= 0:
                options["channel"] = self.channel
            if self.timepoint >= 0:
                options["timepoint"] = self.timepoint
        elif self.channel >= 0 or self.fourth_axis != "TIME":
            kind = core_io.detect(path) if os.path.isfile(path) else ""
            if self.channel >= 0 and kind == "tiff":
                options["channel"] = self.channel
            if self.fourth_axis == "CHANNELS" and kind == "nifti":
                options["channels"] = True
        return options

    def recorded(self, path):
        """The options as core.spec.InputSpec's fields (but path): what Save Spec writes back (single-precision
        numbers as core.spec.float32_decimal, so that a spec re-imports the very same value)."""
        options = {
            "unit_scale": self.unit_scale,
            "scene_units_per_mm": float32_decimal(self.scene_units_per_mm),
            "max_voxels": self.max_voxels,
            "downsample": self.downsample,
            "crop": None,
            "raw": None,
            "series_uid": self.series_uid,
            "labels": self.labels,
            "label_table": os.path.abspath(self.label_table) if self.label_table else "",
            "channel": self.channel,
            "fourth_axis": self.fourth_axis,
            "level": self.level,
            "timepoint": self.timepoint,
        }
        if self.use_crop:
            options["crop"] = [[int(lo), int(hi)] for lo, hi in zip(self.crop_min, self.crop_max)]
        if "raw_shape" in self.reader_options(path):
            options["raw"] = {
                "shape": list(self.raw_shape),
                "dtype": self.raw_dtype,
                "byte_order": self.raw_byte_order,
                "offset": self.raw_offset,
                "spacing": [float32_decimal(v) for v in self.raw_spacing],
            }
        return options

    def streams(self, path):
        """Whether a TIFF file is cropped and downsampled while it is read (core.io.tiff): when the options are
        known before reading — no max_voxels, whose factor needs the shape — and it cannot become a label map,
        whose downsampling picks voxels rather than averaging them."""
        if not (self.use_crop or self.downsample != 1) or self.max_voxels or not os.path.isfile(path):
            return False
        if self.labels == "LABELS" or (
            self.labels == "AUTO" and core_labels.LABEL_NAME.search(os.path.basename(path).lower())
        ):
            return False
        return core_io.detect(path) == "tiff"

    def crop(self):
        """The crop box as core.io.read takes it (end 0: to the end), or None."""
        if not self.use_crop:
            return None
        return tuple((int(lo), int(hi)) for lo, hi in zip(self.crop_min, self.crop_max))

    def level_of_detail(self, volume):
        """Apply the crop box, then the downsample factor (or the one that meets max_voxels); an OME-Zarr's reader
        has done both (a pyramid level, the crop's chunks)."""
        if volume.metadata.get("cropped_by_reader"):  # (an OME-Zarr's level, a TIFF stack's pages)
            return volume
        crop = None
        if self.use_crop:
            crop = tuple((lo, hi if hi > 0 else n) for lo, hi, n in zip(self.crop_min, self.crop_max, volume.shape))
        factor = self.downsample
        if self.max_voxels:
            voxels = np.prod(volume.shape if crop is None else [hi - lo for lo, hi in crop], dtype=np.float64)
            factor = max(factor, int(np.ceil((voxels / self.max_voxels) ** (1.0 / 3.0) - 1e-9)))
        if crop is None and factor == 1:
            return volume
        return crop_and_downsample(volume, crop, factor, labels=volume.modality == "LABELS")

    def scene_scale(self, volume):
        """Scene units per millimetre of the scan."""
        if self.unit_scale == "AUTO":
            return automatic_scale(volume.mean_spacing)
        if self.unit_scale == "CUSTOM":
            return self.scene_units_per_mm
        return UNIT_SCALE[self.unit_scale]


def read_and_convert(path, options, cache, progress=None):
    """The part of an import that needs no bpy (a worker thread runs it: adapter.jobs): read ``path`` with
    ``options`` and write its grids into the folder ``cache``; (volume, scene units per mm, write_frames' result).
    Stops at the next checkpoint once the cancel token in force is cancelled (core.cancel), leaving no file.
    ``progress`` (a Progress, in the main thread only) hears of each of the two steps."""
    with cancel.phase(0.0, 0.6, "reading"):
        volume = read_source(path, options)
    if progress is not None:
        progress.step(f"read {volume.shape} {volume.data.dtype}")
    scale = options.scene_scale(volume)
    with cancel.phase(0.6, 1.0, "converting to OpenVDB"):
        frames = write_frames(volume, cache, scale, options.prune_tolerance)
    if progress is not None:
        progress.step("converted to OpenVDB")
    return volume, scale, frames


def import_file(context, path, options, converted=None):
    """Read ``path`` with ``options`` (ImportOptions) and make its Volume object: (object, write report, the
    Volume read), with progress (wm.progress_* in the UI, a console line per step in batch mode). ``converted``:
    what :func:`read_and_convert` returned, when a worker thread did that part. Raises one of IMPORT_ERRORS (or
    core.cancel.Cancelled) and makes nothing when the file or the options are bad (or the import was cancelled)."""
    cache = cache_dir(context)
    with Progress(context, f"importing {os.path.basename(path)}", 3) as progress:
        volume, scale, frames = converted or read_and_convert(path, options, cache, progress)
        obj, report = create_volume_object(
            context,
            volume,
            cache,
            scene_units_per_mm=scale,
            prune_tolerance=options.prune_tolerance,
            frames_written=frames,
        )
        obj.data.voxel_optics.import_options_json = json.dumps(options.recorded(path))
        obj.data.voxel_optics.import_warnings_json = json.dumps(volume.metadata.get("warnings", []))
        if "pyramid" in volume.metadata:  # an OME-Zarr: the level read (adapter.ome_zarr chooses it from the camera)
            obj.data.voxel_optics.pyramid_json = json.dumps(dict(volume.metadata["pyramid"], planes=[]))
        progress.step(f"made {obj.name}")
    return obj, report, volume


def recorded_options(obj):
    """The options a volume was imported with (core.spec.InputSpec's fields but path), as import_file recorded them
    on it; none for a sample volume, or for one imported before they were recorded (the defaults)."""
    settings = obj.data.voxel_optics
    if settings.source_path.startswith(SAMPLE_PREFIX) or not settings.import_options_json:
        return {}
    options = json.loads(settings.import_options_json)
    if options.get("crop") is not None:
        options["crop"] = tuple((int(lo), int(hi)) for lo, hi in options["crop"])
    return options


def read_source(path, options, planes=None):
    """The volume a file gives with ``options`` (ImportOptions): read, taken as a label map or not (core.labels:
    the options' labels and label_table), then cropped and downsampled (a label map by picking voxels).
    ``planes``: cutting planes (point, normal in the file's millimetres) behind which an OME-Zarr's chunks stay
    unread (adapter.ome_zarr)."""
    reader_options = options.reader_options(path)
    if "level" in reader_options:  # an OME-Zarr: its reader crops and picks the pyramid level itself
        reader_options.update(crop=options.crop(), downsample=options.downsample, planes=planes or None)
    elif options.streams(path):  # a TIFF stack read page by page, only the pages the crop keeps
        reader_options.update(crop=options.crop(), downsample=options.downsample)
    volume = core_io.read(path, **reader_options)
    return options.level_of_detail(core_labels.as_label_map(volume, options.labels, options.label_table))


def sample_volume(kind, resolution=64, size_mm=200.0):
    """A synthetic sample volume (sample_data.synthetic), its path "sample:KIND:RESOLUTION:SIZE" (size_mm in single
    precision, as the Add Sample operator's property holds it)."""
    size_mm = _single(size_mm)
    volume = synthetic.GENERATORS[kind](resolution, size_mm)
    volume.metadata["path"] = f"sample:{kind}:{resolution}:{size_mm}"
    return volume


def add_sample(context, kind, resolution=64, size_mm=200.0):
    """A synthetic sample volume as a Volume object."""
    obj, _ = create_volume_object(context, sample_volume(kind, resolution, size_mm), cache_dir(context))
    return obj
