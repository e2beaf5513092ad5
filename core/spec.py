"""RenderSpec: one JSON description of a render (input, classification, mode, camera, cuts, lights, output), validated.

The same spec drives the UI (``voxel_optics.load_spec`` / ``save_spec``), the batch command
(``blender -b -c voxel_optics render SPEC.json``) and the bpy module (``tools/render_spec.py``), so
the three give the same image. The format, field by field, is in docs/batch.md; in short::

    {
      "format": "voxel_optics.RenderSpec/1",
      "input": {"path": "../volumes/head.nii.gz", "unit_scale": "AUTO", "downsample": 1},
      "transfer_function": {"preset": "mri_t1_head", "window": {"percentile": [1, 99.5]}},
      "mode": "EMISSION_ABSORPTION", "engine": "CYCLES", "classification": "POST", "quality": "STANDARD",
      "camera": {"orbit": {"azimuth_deg": 30, "elevation_deg": 20, "distance_factor": 1.15}, "type": "PERSP"},
      "resolution": [512, 512],
      "cutting_planes": [{"point": [0.5, 0.5, 0.5], "normal": [1, 0, 0], "space": "VOLUME"}],
      "crop_boxes": [{"center": [0.5, 0.5, 0.5], "size": [0.8, 0.8, 0.5], "space": "VOLUME"}],
      "light_rig": "THREE_POINT",
      "background": {"color": [0, 0, 0], "transparent": false},
      "animation": {"kind": "TURNTABLE", "frames": 36, "degrees": 360},
      "overlays": {"legend": {"enabled": true}, "scale_bar": {"enabled": true}},
      "output": {"path": "out/head_####.png"}
    }

Relative paths (input, transfer-function file, output, font) are relative to the spec file's folder.
Every error is a :class:`SpecError` naming the field, what was expected and what was found.
No bpy here: the Blender side is operators/render.py.
"""

import copy
import glob
import json
import math
import numbers
import os
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import atomic
from . import modes as registry
from .channels import MAX_CHANNELS
from .io.series import is_series

FORMAT = "voxel_optics.RenderSpec/1"

ENGINE_MODES = {r.name: r.modes for r in registry.RENDERERS}  # core/modes.py: each renderer's modes
ENGINE_CLASSIFICATIONS = {r.name: r.classifications for r in registry.RENDERERS}
ENGINE_MAX_SAMPLES = {"OSL": 4}  # nodes.osl_material.MAX_SAMPLES: the ray-marcher is exact per ray
ENGINES = tuple(ENGINE_MODES)
MODES = tuple(dict.fromkeys(m for modes in ENGINE_MODES.values() for m in modes))
QUALITIES = ("DRAFT", "STANDARD", "FINAL")  # nodes.modes.QUALITY's keys (a Blender test checks they agree)
PHASE_FUNCTIONS = registry.PHASES  # every renderer's (core/modes.py): Blender's Volume Scatter's, the engine's
UNIT_SCALES = ("AUTO", "MM", "UM", "ANGSTROM", "CUSTOM")  # the Import operator's unit_scale items
LABEL_CHOICES = ("AUTO", "LABELS", "INTENSITY")  # the Import operator's labels items (core.labels)
FOURTH_AXES = ("TIME", "CHANNELS")  # what a 4D NIfTI's 4th axis is (the Import operator's fourth_axis)
UNIT_SCALE = {"MM": 0.001, "UM": 1.0, "ANGSTROM": 1.0e4}
"""Scene units per millimetre of the scan for each fixed unit scale (1 mm, 1 µm or 1 Å of the scan → 1 mm)."""
SMALLEST_VOXEL = 1e-4
"""Scene units: the smallest voxel AUTO accepts (OpenVDB refuses transforms whose voxels are below about 1.5e-5)."""


def automatic_scale(mean_spacing_mm):
    """AUTO's scene units per mm: the first of mm, µm→mm, Å→mm that gives voxels of at least SMALLEST_VOXEL."""
    for key in ("MM", "UM", "ANGSTROM"):
        if mean_spacing_mm * UNIT_SCALE[key] >= SMALLEST_VOXEL:
            return UNIT_SCALE[key]
    return UNIT_SCALE["ANGSTROM"]


RAW_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")
SAMPLES = {"HEAD_PHANTOM": (64, 200.0), "MARSCHNER_LOBB": (41, 100.0)}  # kind: default (resolution, size_mm)
CAMERA_TYPES = ("PERSP", "ORTHO")
SPACES = ("VOLUME", "SCENE")
LIGHT_RIGS = ("NONE", "KEY", "THREE_POINT")
ANIMATIONS = ("STILL", "TURNTABLE", "SWEEP", "FRAMES")
LEGEND_POSITIONS = ("RIGHT", "LEFT")
CORNERS = ("BOTTOM_LEFT", "BOTTOM_RIGHT", "TOP_LEFT", "TOP_RIGHT")
IMAGE_FORMATS = {".png": "PNG", ".exr": "OPEN_EXR", ".tif": "TIFF", ".tiff": "TIFF", ".jpg": "JPEG", ".jpeg": "JPEG"}
COLOR_DEPTHS = {"PNG": ("8", "16"), "OPEN_EXR": ("16", "32"), "TIFF": ("8", "16"), "JPEG": ("8",)}
DEFAULT_COLOR_DEPTH = {"PNG": "8", "OPEN_EXR": "32", "TIFF": "16", "JPEG": "8"}
TF_FILE_KINDS = {".xml": "SLICER_PRESETS", ".vp": "SLICER_VP", ".json": "PARAVIEW", ".lut": "LUT"}
MAX_RESOLUTION = 16384
MAX_FRAMES = 10000
SAMPLE_PREFIX = "sample:"
AUTO_PERCENTILES = (1.0, 99.5)  # the window of presets made for [0, 1] (as core.transfer.default_for)
SIGNED_PERCENTILES = (0.5, 99.5)  # the symmetric window of presets made for [−1, 1]


class SpecError(ValueError):
    """A spec that cannot be rendered; the message names the field, what was expected and what was found."""

    def __init__(self, field_name, expected, found=None, source=None, *, found_text=None):
        self.field, self.expected, self.found, self.source = field_name, expected, found, source
        shown = found_text if found_text is not None else _show(found)
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field_name}: expected {expected}, found {shown}")


def _show(value):
    try:
        text = json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else repr(o))
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def _is_number(value):
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


class _Fields:
    """Reads one JSON object field by field, each check naming its dotted path; `done()` refuses unknown keys."""

    def __init__(self, value, path, source):
        if not isinstance(value, dict):
            raise SpecError(path or "spec", "a JSON object {…}", value, source)
        self.d, self.path, self.source, self.used = value, path, source, set()

    def name(self, key):
        return f"{self.path}.{key}" if self.path else key

    def error(self, key, expected, found):
        return SpecError(self.name(key), expected, found, self.source)

    def has(self, key):
        return key in self.d and self.d[key] is not None

    def raw(self, key, default=None):
        self.used.add(key)
        return self.d.get(key, default)

    def sub(self, key, required=False):
        self.used.add(key)
        if key not in self.d or self.d[key] is None:
            if required:
                raise self.error(key, "a JSON object {…}", None)
            return None
        return _Fields(self.d[key], self.name(key), self.source)

    def number(self, key, default=None, lo=None, hi=None, lo_open=False, required=False):
        value = self.raw(key, default)
        if value is None and not required:
            return None
        bounds = _bounds_text(lo, hi, lo_open)
        if not _is_number(value):
            raise self.error(key, f"a number{bounds}", value)
        if (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi):
            raise self.error(key, f"a number{bounds}", value)
        return float(value)

    def integer(self, key, default=None, lo=None, hi=None, required=False):
        value = self.raw(key, default)
        if value is None and not required:
            return None
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        bounds = _bounds_text(lo, hi, False)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"a whole number{bounds}", value)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"a whole number{bounds}", value)
        return value

    def boolean(self, key, default=False):
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, "true or false", value)
        return value

    def string(self, key, default=None, required=False, nonempty=False):
        value = self.raw(key, default)
        if value is None and not required:
            return None
        if not isinstance(value, str) or (nonempty and not value.strip()):
            raise self.error(key, "a non-empty string" if nonempty else "a string", value)
        return value

    def choice(self, key, options, default=None):
        value = self.raw(key, default)
        if isinstance(value, str) and value.upper() in options:
            return value.upper()
        raise self.error(key, f"one of {', '.join(options)}", value)

    def vector(self, key, size, default=None, lo=None, hi=None, required=False):
        value = self.raw(key, default)
        if value is None and not required:
            return None
        what = f"a list of {size} numbers{_bounds_text(lo, hi, False)}"
        if not isinstance(value, (list, tuple)) or len(value) != size:
            raise self.error(key, what, value)
        for item in value:
            if not _is_number(item):
                raise self.error(key, what, value)
            if (lo is not None and item < lo) or (hi is not None and item > hi):
                raise self.error(key, what, value)
        return tuple(float(v) for v in value)

    def done(self):
        unknown = sorted(set(self.d) - self.used)
        if unknown:
            raise SpecError(
                self.name(unknown[0]),
                f"one of the known fields ({', '.join(sorted(self.used))})",
                found_text=f"an unknown field {unknown[0]!r}",
                source=self.source,
            )


def _number_text(value):
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _bounds_text(lo, hi, lo_open):
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{_number_text(lo)}, {_number_text(hi)}]"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {_number_text(lo)}"
    if hi is not None:
        return f" <= {_number_text(hi)}"
    return ""


def _unit_vector(fields, key, required=True):
    vector = fields.vector(key, 3, required=required)
    if vector is None:
        return None
    if not np.linalg.norm(vector) > 0:
        raise fields.error(key, "a non-zero direction (3 numbers)", list(vector))
    return vector


def _drop_none(d):
    return {k: v for k, v in d.items() if v is not None}


def _resolve(base_dir, path):
    return path if os.path.isabs(path) else os.path.normpath(os.path.join(base_dir, path))


PORTABLE_LEVELS_UP = 3


def _relative(path, base_dir):
    """``path`` (absolute) relative to ``base_dir`` when that climbs at most PORTABLE_LEVELS_UP folders
    (a spec beside its data moves with it), else absolute."""
    try:
        relative = os.path.relpath(path, base_dir)
    except ValueError:  # another drive
        return path
    parts = relative.split(os.sep)
    return relative if parts[: PORTABLE_LEVELS_UP + 1].count(os.pardir) <= PORTABLE_LEVELS_UP else path


# -- parts --------------------------------------------------------------------------------------


SERIES_MODES = ("CLIP", "EXTEND", "REPEAT", "PING_PONG")
"""How a time series plays past its ends (Blender's Volume.sequence_mode, core.sequence)."""


@dataclass
class InputSpec:
    """What to render: a volume file (any format core.io reads) or a synthetic sample, and import options.

    path                file path (relative to the spec's folder), a time series of one file per frame as a pattern
                        (``frames/vol_*.nii.gz``: core.io.series), or "sample:KIND[:RESOLUTION[:SIZE_MM]]".
    unit_scale          AUTO, MM, UM, ANGSTROM or CUSTOM (then scene_units_per_mm), as the import operator.
    max_voxels          downsample until at most this many voxels (0: all); downsample: block-mean factor.
    crop                None or ((i0, i1), (j0, j1), (k0, k1)) index ranges, end exclusive (0: to the end).
    raw                 None or {"shape": [nx, ny, nz], "dtype": "uint8", "byte_order": "LITTLE",
                        "offset": 0, "spacing": [1, 1, 1]} for headerless .raw files.
    series_uid          DICOM series to read ("" the largest).
    labels              AUTO (a label map when the file says so, or an integer volume named *label*/*seg*/*mask*
                        with few values), LABELS or INTENSITY (core.labels; the Import operator's Label Map).
    label_table         a 3D Slicer colour table or ITK-SNAP label file for a label map ("" default colours),
                        relative to the spec's folder.
    time_series         how a time series plays against the scene's frames, Blender's own sequence settings:
                        {"start": the scene frame its first frame shows at (1), "offset": frames of it skipped (0),
                        "mode": CLIP, EXTEND, REPEAT or PING_PONG past its ends (CLIP)}; None: those defaults.
    channel             a file with a channel axis (TIFF, OME-TIFF): −1 (the default) imports every channel as one
                        multichannel volume (core.channels), N channel N alone.
    fourth_axis         a 4D NIfTI's 4th axis: TIME (a time series, the default) or CHANNELS.
    level               an OME-Zarr's pyramid level: −1 (the default) the level the camera needs, at most max_voxels
                        (else core.io.ome_zarr.DEFAULT_MAX_VOXELS); N level N. crop is in level 0's voxels.
    timepoint           an OME-Zarr's time point: −1 (the default) all of them as a time series (time point 0 when
                        it has channels too), N time point N.
    """

    path: str
    unit_scale: str = "AUTO"
    scene_units_per_mm: float = 0.001
    max_voxels: int = 0
    downsample: int = 1
    crop: Optional[tuple] = None
    raw: Optional[dict] = None
    series_uid: str = ""
    labels: str = "AUTO"
    label_table: str = ""
    time_series: Optional[dict] = None
    channel: int = -1
    fourth_axis: str = "TIME"
    level: int = -1
    timepoint: int = -1

    @property
    def sample(self):
        """(kind, resolution, size_mm) for a "sample:" input, else None."""
        if not self.path.startswith(SAMPLE_PREFIX):
            return None
        parts = self.path[len(SAMPLE_PREFIX) :].split(":")
        kind = parts[0].upper()
        resolution, size_mm = SAMPLES[kind]
        if len(parts) > 1 and parts[1]:
            resolution = int(parts[1])
        if len(parts) > 2 and parts[2]:
            size_mm = float(parts[2])
        return kind, resolution, size_mm

    def import_options(self):
        """Keyword arguments of ``bpy.ops.voxel_optics.import_volume`` (without filepath)."""
        options = {
            "unit_scale": self.unit_scale,
            "scene_units_per_mm": self.scene_units_per_mm,
            "max_voxels": self.max_voxels,
            "downsample": self.downsample,
        }
        if self.crop is not None:
            options.update(
                use_crop=True, crop_min=tuple(lo for lo, _ in self.crop), crop_max=tuple(hi for _, hi in self.crop)
            )
        if self.raw is not None:
            options.update(
                raw_shape=tuple(self.raw["shape"]),
                raw_dtype=self.raw["dtype"],
                raw_byte_order=self.raw["byte_order"],
                raw_offset=self.raw["offset"],
                raw_spacing=tuple(self.raw["spacing"]),
            )
        if self.series_uid:
            options["series_uid"] = self.series_uid
        if self.labels != "AUTO":
            options["labels"] = self.labels
        if self.label_table:
            options["label_table"] = self.label_table
        if self.channel != -1:
            options["channel"] = self.channel
        if self.fourth_axis != "TIME":
            options["fourth_axis"] = self.fourth_axis
        if self.level != -1:
            options["level"] = self.level
        if self.timepoint != -1:
            options["timepoint"] = self.timepoint
        return options

    @classmethod
    def parse(cls, f):
        path = f.string("path", required=True, nonempty=True)
        if path.startswith(SAMPLE_PREFIX):
            parts = path[len(SAMPLE_PREFIX) :].split(":")
            ok = parts[0].upper() in SAMPLES and len(parts) <= 3
            try:
                if ok and len(parts) > 1 and parts[1]:
                    ok = 4 <= int(parts[1]) <= 512
                if ok and len(parts) > 2 and parts[2]:
                    ok = float(parts[2]) > 0
            except ValueError:
                ok = False
            if not ok:
                raise f.error(
                    "path",
                    f"a file path or sample:KIND[:RESOLUTION 4–512[:SIZE_MM]] with KIND one of {', '.join(SAMPLES)}",
                    path,
                )
        unit_scale = f.choice("unit_scale", UNIT_SCALES, "AUTO")
        scene_units_per_mm = f.number("scene_units_per_mm", 0.001, lo=0.0, lo_open=True)
        max_voxels = f.integer("max_voxels", 0, lo=0)
        downsample = f.integer("downsample", 1, lo=1, hi=16)
        crop = None
        crop_fields = f.sub("crop")
        if crop_fields is not None:
            lo = crop_fields.vector("min", 3, (0, 0, 0), lo=0)
            hi = crop_fields.vector("max", 3, (0, 0, 0), lo=0)
            crop_fields.done()
            for axis, (a, b) in enumerate(zip(lo, hi)):
                if a != int(a) or b != int(b) or (b and b <= a):
                    raise crop_fields.error(
                        "max",
                        "whole-number index ranges with max > min on each axis (0 in max: to the end)",
                        {"min": list(lo), "max": list(hi)},
                    )
            crop = tuple((int(a), int(b)) for a, b in zip(lo, hi))
        raw = None
        raw_fields = f.sub("raw")
        if raw_fields is not None:
            shape = raw_fields.vector("shape", 3, required=True, lo=1)
            if any(n != int(n) for n in shape):
                raise raw_fields.error("shape", "3 whole numbers >= 1", list(shape))
            raw = {
                "shape": [int(n) for n in shape],
                "dtype": raw_fields.string("dtype", "uint8"),
                "byte_order": raw_fields.choice("byte_order", ("LITTLE", "BIG"), "LITTLE"),
                "offset": raw_fields.integer("offset", 0, lo=0),
                "spacing": list(raw_fields.vector("spacing", 3, (1.0, 1.0, 1.0))),
            }
            if raw["dtype"] not in RAW_DTYPES:
                raise raw_fields.error("dtype", f"one of {', '.join(RAW_DTYPES)}", raw["dtype"])
            if min(raw["spacing"]) <= 0:
                raise raw_fields.error("spacing", "3 numbers > 0 (mm)", raw["spacing"])
            raw_fields.done()
        series_uid = f.string("series_uid", "")
        labels = f.choice("labels", LABEL_CHOICES, "AUTO")
        label_table = f.string("label_table", "")
        time_series = None
        series_fields = f.sub("time_series")
        if series_fields is not None:
            time_series = {
                "start": series_fields.integer("start", 1),
                "offset": series_fields.integer("offset", 0, lo=0),
                "mode": series_fields.choice("mode", SERIES_MODES, "CLIP"),
            }
            series_fields.done()
        channel = f.integer("channel", -1, lo=-1, hi=MAX_CHANNELS - 1)
        fourth_axis = f.choice("fourth_axis", FOURTH_AXES, "TIME")
        level = f.integer("level", -1, lo=-1)
        timepoint = f.integer("timepoint", -1, lo=-1)
        f.done()
        return cls(
            path,
            unit_scale,
            scene_units_per_mm,
            max_voxels,
            downsample,
            crop,
            raw,
            series_uid,
            labels,
            label_table,
            time_series,
            int(channel),
            fourth_axis,
            int(level),
            int(timepoint),
        )

    def to_dict(self):
        d = {"path": self.path, "unit_scale": self.unit_scale}
        if self.unit_scale == "CUSTOM":
            d["scene_units_per_mm"] = self.scene_units_per_mm
        if self.max_voxels:
            d["max_voxels"] = self.max_voxels
        if self.downsample != 1:
            d["downsample"] = self.downsample
        if self.crop is not None:
            d["crop"] = {"min": [a for a, _ in self.crop], "max": [b for _, b in self.crop]}
        if self.raw is not None:
            d["raw"] = copy.deepcopy(self.raw)
        if self.series_uid:
            d["series_uid"] = self.series_uid
        if self.labels != "AUTO":
            d["labels"] = self.labels
        if self.label_table:
            d["label_table"] = self.label_table
        if self.time_series is not None:
            d["time_series"] = dict(self.time_series)
        if self.channel != -1:
            d["channel"] = self.channel
        if self.fourth_axis != "TIME":
            d["fourth_axis"] = self.fourth_axis
        if self.level != -1:
            d["level"] = self.level
        if self.timepoint != -1:
            d["timepoint"] = self.timepoint
        return d


@dataclass
class TransferSpec:
    """The transfer function: a preset, a file, or inline control points, with an optional value window.

    preset         one of core.transfer.PRESETS (or None).
    file           a 3D Slicer presets .xml or .vp, a ParaView colour-map .json or an MRIcron/ImageJ .lut.
    name           which preset/colour map of a .xml or .json file (default: the first).
    inline         a core.transfer.TransferFunction dict (TransferFunction.to_dict()), e.g. edited stops.
    window         None (automatic: presets made for [0, 1], colour maps and LUTs take the 1–99.5
                   percentile window of the data, signed presets a symmetric one, HU presets and
                   Slicer presets stay in HU), (lo, hi) in the data's units, or ("percentile", p_lo, p_hi).
                   A preset's reference window (HU −1024…3071, [0, 1] or [−1, 1]) maps onto the window
                   (core.transfer.preset); a file's or inline function's control-point span maps onto it.
    opacity_scale  multiplies the extinction (the volume's "Opacity Scale").
    boundaries     None, or a 2D transfer function over value × gradient magnitude shown on top of the colours
                   of the above (core.transfer2d.levoy_iso_contours): {"iso_values": 1–3 values, "opacity": α on
                   the surfaces (0.6), "thickness": voxels either side (1.5), "gradient_max": the table's gradient
                   axis (absent: the volume's 99.5th percentile)}. The engine and OSL render it.
    """

    preset: Optional[str] = None
    file: Optional[str] = None
    name: Optional[str] = None
    inline: Optional[dict] = None
    window: Optional[tuple] = None
    opacity_scale: float = 1.0
    boundaries: Optional[dict] = None

    @classmethod
    def parse(cls, f):
        from . import transfer

        preset, file, name = f.string("preset", nonempty=True), f.string("file", nonempty=True), f.string("name")
        inline = f.raw("inline")
        chosen = [k for k, v in (("preset", preset), ("file", file), ("inline", inline)) if v is not None]
        if len(chosen) != 1:
            raise SpecError(
                f.path,
                "exactly one of preset, file or inline",
                found_text=("none of them" if not chosen else " and ".join(chosen)),
                source=f.source,
            )
        if preset is not None and preset not in transfer.PRESETS:
            raise f.error("preset", f"one of the presets {', '.join(transfer.PRESETS)}", preset)
        if file is not None and os.path.splitext(file)[1].lower() not in TF_FILE_KINDS:
            raise f.error("file", f"a transfer-function file ending in {', '.join(TF_FILE_KINDS)}", file)
        if name is not None and file is None:
            raise f.error("name", "no name without a file (it picks a preset or colour map inside the file)", name)
        if inline is not None:
            try:
                transfer.TransferFunction.from_dict(inline)
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                raise f.error(
                    "inline",
                    "a TransferFunction dict (name, color_points, opacity_points, …)",
                    f"{type(exc).__name__}: {exc}",
                ) from None
        window = None
        raw_window = f.raw("window")
        if isinstance(raw_window, dict):
            window_fields = _Fields(raw_window, f.name("window"), f.source)
            p = window_fields.vector("percentile", 2, required=True, lo=0.0, hi=100.0)
            window_fields.done()
            if not p[0] < p[1]:
                raise window_fields.error("percentile", "two percentiles with the first below the second", list(p))
            window = ("percentile", p[0], p[1])
        elif raw_window is not None:
            lo, hi = f.vector("window", 2)
            if lo == hi:
                raise f.error(
                    "window",
                    '[lo, hi] with lo != hi (hi < lo mirrors the function), or {"percentile": [1, 99.5]}',
                    raw_window,
                )
            window = (lo, hi)
        opacity_scale = f.number("opacity_scale", 1.0, lo=0.0)
        boundaries = None
        b = f.sub("boundaries")
        if b is not None:
            iso = b.raw("iso_values")
            if not (isinstance(iso, list) and 1 <= len(iso) <= 3 and all(_is_number(v) for v in iso)):
                raise b.error("iso_values", "a list of 1–3 numbers (data values)", iso)
            boundaries = {
                "iso_values": [float(v) for v in iso],
                "opacity": b.number("opacity", 0.6, lo=0.0, hi=1.0),
                "thickness": b.number("thickness", 1.5, lo=0.0, lo_open=True),
                "gradient_max": b.number("gradient_max", None, lo=0.0, lo_open=True),
            }
            b.done()
        f.done()
        return cls(preset, file, name, inline, window, opacity_scale, boundaries)

    @classmethod
    def describe(cls, tf, opacity_scale=1.0, tolerance=1e-9):
        """The shortest TransferSpec giving ``tf``: preset + window when ``tf`` is a preset (re-windowed or not,
        unedited), else its control points inline."""
        from . import transfer, transfer_presets

        if (
            tf.name in transfer.PRESETS
            and tf.metadata.get("source") == "voxel_optics preset"
            and not tf.metadata.get("edited")
        ):
            template = transfer.preset(tf.name)
            if template.units == "HU":
                reference = transfer_presets.HU_WINDOW
            else:
                signed = template.value_range[0] < 0
                reference = transfer_presets.SIGNED_WINDOW if signed else transfer_presets.UNIT_WINDOW
            (a0, b0), (a1, b1) = template.value_range, tf.value_range
            if b0 > a0 and b1 != a1:
                scale = (b1 - a1) / (b0 - a0)
                window = (a1 + (reference[0] - a0) * scale, a1 + (reference[1] - a0) * scale)
                if _same_function(transfer.preset(tf.name, window), tf, tolerance):
                    span = abs(reference[1] - reference[0])
                    if template.units == "HU" and all(
                        abs(w - r) <= tolerance * span for w, r in zip(window, reference)
                    ):
                        window = None  # the preset as it is, in HU
                    return cls(preset=tf.name, window=window, opacity_scale=opacity_scale)
        return cls(inline=tf.to_dict(), opacity_scale=opacity_scale)

    def to_dict(self):
        d = _drop_none({"preset": self.preset, "file": self.file, "name": self.name, "inline": self.inline})
        if self.window is not None:
            d["window"] = {"percentile": list(self.window[1:])} if self.window[0] == "percentile" else list(self.window)
        if self.opacity_scale != 1.0:
            d["opacity_scale"] = self.opacity_scale
        if self.boundaries is not None:
            d["boundaries"] = _drop_none(dict(self.boundaries))
        return d

    def needs_data(self):
        """True when building the function needs the voxel values (a percentile window)."""
        if self.window is not None:
            return self.window[0] == "percentile"
        return self.automatic_percentiles() is not None

    def automatic_percentiles(self):
        """(p_lo, p_hi, symmetric) of the automatic window, or None when the function keeps its own values."""
        from . import transfer_presets

        if self.inline is not None:
            return None
        if self.preset is not None:
            template = transfer_presets.preset(self.preset)
            if template.units == "HU":
                return None
            if template.value_range[0] < 0:
                return (*SIGNED_PERCENTILES, True)
            return (*AUTO_PERCENTILES, False)
        kind = TF_FILE_KINDS[os.path.splitext(self.file)[1].lower()]
        return (*AUTO_PERCENTILES, False) if kind in ("PARAVIEW", "LUT") else None

    def transfer_function(self, base_dir=".", data=None, source=None):
        """The core TransferFunction this describes; ``data`` (the voxel values) is needed when :meth:`needs_data`."""
        from . import transfer

        where = "transfer_function"
        if self.inline is not None:
            tf = transfer.TransferFunction.from_dict(self.inline)
        elif self.preset is not None:
            tf = transfer.preset(self.preset)
        else:
            tf = self._from_file(base_dir, source)
        window = self.window
        if window is None:
            automatic = self.automatic_percentiles()
            if automatic is not None:
                window = ("percentile", automatic[0], automatic[1], automatic[2])
        if window is not None and window[0] == "percentile":
            if data is None:
                raise SpecError(
                    f"{where}.window",
                    "the volume's values for a percentile window",
                    found_text="no data",
                    source=source,
                )
            lo, hi = transfer.percentile_window(data, window[1], window[2])
            if len(window) > 3 and window[3]:
                m = max(abs(lo), abs(hi)) or 1.0
                lo, hi = -m, m
            window = (lo, hi)
        if window is None:
            return tf
        if self.preset is not None:  # the preset's reference window (HU, [0, 1] or [−1, 1]) onto the window
            return transfer.preset(self.preset, window)
        return tf.windowed(*window)

    def _from_file(self, base_dir, source):
        from . import transfer

        path = _resolve(base_dir, self.file)
        if not os.path.isfile(path):
            raise SpecError(
                "transfer_function.file",
                "an existing transfer-function file",
                found_text=f"{path!r}, which does not exist",
                source=source,
            )
        kind = TF_FILE_KINDS[os.path.splitext(path)[1].lower()]
        try:
            if kind == "SLICER_VP":
                return transfer.load_slicer_vp(path)
            if kind == "LUT":
                return transfer.load_lut(path)
            loader = transfer.load_slicer_presets if kind == "SLICER_PRESETS" else transfer.load_paraview_colormaps
            found = loader(path)
        except (OSError, ValueError) as exc:
            raise SpecError(
                "transfer_function.file", "a readable transfer-function file", found_text=str(exc), source=source
            ) from None
        if self.name is None:
            return next(iter(found.values()))
        if self.name not in found:
            raise SpecError(
                "transfer_function.name",
                f"one of the names in {os.path.basename(path)} ({', '.join(found)})",
                self.name,
                source,
            )
        return found[self.name]


def _same_function(a, b, tolerance):
    """Do TransferFunctions ``a`` and ``b`` have the same control points (to ``tolerance`` of their value span)?"""
    if (a.unit_distance_voxels, a.units) != (b.unit_distance_voxels, b.units):
        return False
    if (a.gradient_opacity_points is None) != (b.gradient_opacity_points is None):
        return False
    span = max(abs(b.value_range[1] - b.value_range[0]), 1e-300)
    pairs = [(a.color_points, b.color_points), (a.opacity_points, b.opacity_points)]
    if a.gradient_opacity_points is not None:
        pairs.append((a.gradient_opacity_points, b.gradient_opacity_points))
    for p, q in pairs:
        if (
            p.shape != q.shape
            or not np.allclose(p[:, 0], q[:, 0], rtol=0, atol=tolerance * span)
            or not np.allclose(p[:, 1:], q[:, 1:], rtol=0, atol=1e-12)
        ):
            return False
    return True


@dataclass
class ChannelsSpec:
    """A multichannel volume's channels (core.channels), as the Classify panel's channel rows hold them.

    channels  one {"color": GREEN, MAGENTA, …, "window": [low, high], "opacity": α at high (0.5), "visible": true}
              per channel of the data, in order; a window left out is the channel's own 1–99.5 percentiles.
    blend     ADDITIVE (one medium) or INDEPENDENT (each channel drawn alone, the images added).
    """

    channels: list
    blend: str = "ADDITIVE"

    @classmethod
    def parse(cls, f):
        from .channels import BLENDS, CHANNEL_COLORS

        items = f.raw("channels")
        if not isinstance(items, list) or not 1 <= len(items) <= MAX_CHANNELS:
            raise f.error("channels", f"a list of 1…{MAX_CHANNELS} channels, one per channel of the data", items)
        parsed = []
        for n, item in enumerate(items):
            c = _Fields(item, f"{f.name('channels')}[{n}]", f.source)
            window = c.vector("window", 2)
            if window is not None and not window[1] > window[0]:
                raise c.error("window", "[low, high] with high > low", list(window))
            parsed.append(
                {
                    "color": c.choice("color", tuple(CHANNEL_COLORS), "GRAY"),
                    "window": None if window is None else list(window),
                    "opacity": c.number("opacity", 0.5, lo=0.0, hi=1.0),
                    "visible": c.boolean("visible", True),
                }
            )
            c.done()
        blend = f.choice("blend", BLENDS, "ADDITIVE")
        f.done()
        return cls(parsed, blend)

    def to_dict(self):
        return {"channels": [_drop_none(dict(c)) for c in self.channels], "blend": self.blend}

    @classmethod
    def describe(cls, channels):
        """The spec of core.channels.Channels (colour maps, windows, opacities, visibility, blend)."""
        rows = [
            {
                "color": tf.metadata.get("channel_color", "GRAY"),
                "window": [float(v) for v in tf.value_range],
                "opacity": float(tf.opacity_points[:, 1].max()),
                "visible": bool(visible),
            }
            for tf, visible in zip(channels.tfs, channels.visible)
        ]
        return cls(rows, channels.blend)

    def channels_for(self, data, names=(), source=None):
        """The core.channels.Channels of this spec for ``data`` (nx, ny, nz, C); a SpecError when C differs."""
        from .channels import Channels, channel_tf, channel_window

        if data.ndim != 4 or data.shape[3] != len(self.channels):
            count = data.shape[3] if data.ndim == 4 else 1
            raise SpecError(
                "channels.channels",
                f"one entry per channel of the input ({count})",
                source=source,
                found_text=f"{len(self.channels)} entries",
            )
        tfs = [
            channel_tf(c["color"], c["window"] or channel_window(data[..., n]), c["opacity"])
            for n, c in enumerate(self.channels)
        ]
        return Channels(tfs, [c["visible"] for c in self.channels], self.blend, list(names))


@dataclass
class LabelColoursSpec:
    """A label map on the input's voxels that colours it (core.labelled): imported beside it as a label map, hidden.

    path         the segmentation's file (relative to the spec's folder).
    label_table  a 3D Slicer .ctbl or ITK-SNAP label file naming and colouring its labels ("": default colours).
    strength     1: the labels' colours alone … 0: the input's own (hidden labels still cut away).
    unlabelled   SHOW (the voxels no label claims keep the input's colours) or HIDE.
    hidden       label values to cut away.
    """

    path: str
    label_table: str = ""
    strength: float = 1.0
    unlabelled: str = "SHOW"
    hidden: list = field(default_factory=list)

    @classmethod
    def parse(cls, f):
        from .labelled import UNLABELLED

        path = f.string("path", required=True, nonempty=True)
        table = f.string("label_table", "")
        strength = f.number("strength", 1.0, lo=0.0, hi=1.0)
        unlabelled = f.choice("unlabelled", UNLABELLED, "SHOW")
        hidden = f.raw("hidden", [])
        if not isinstance(hidden, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in hidden):
            raise f.error("hidden", "a list of label values (whole numbers) to hide", hidden)
        f.done()
        return cls(path, table, strength, unlabelled, list(hidden))

    def to_dict(self):
        d = {"path": self.path, "strength": self.strength, "unlabelled": self.unlabelled}
        if self.label_table:
            d["label_table"] = self.label_table
        if self.hidden:
            d["hidden"] = list(self.hidden)
        return d


@dataclass
class CameraSpec:
    """Orbit (around the volume's bounding sphere, as "Camera to Volume") or an explicit camera-to-scene matrix.

    Orbit: azimuth 0° looks from −Y (Blender's front view) and turns toward +X at 90°; elevation lifts
    toward +Z; distance_factor 1 makes the bounding sphere just fill the view (1.15: a margin).
    Matrix: matrix_world (4×4, looks down local −Z), with clip_start/clip_end and, for ORTHO, ortho_scale.
    """

    kind: str = "ORBIT"
    azimuth_deg: float = 30.0
    elevation_deg: float = 20.0
    distance_factor: float = 1.15
    matrix_world: Optional[tuple] = None
    type: str = "PERSP"
    lens_mm: float = 50.0
    ortho_scale: Optional[float] = None
    clip_start: Optional[float] = None
    clip_end: Optional[float] = None

    @classmethod
    def parse(cls, f):
        orbit, matrix = f.sub("orbit"), f.raw("matrix_world")
        if orbit is not None and matrix is not None:
            raise SpecError(f.path, "either orbit or matrix_world", found_text="both", source=f.source)
        camera_type = f.choice("type", CAMERA_TYPES, "PERSP")
        lens_mm = f.number("lens_mm", 50.0, lo=1.0, hi=5000.0)
        ortho_scale = f.number("ortho_scale", lo=0.0, lo_open=True)
        clip_start = f.number("clip_start", lo=0.0)
        clip_end = f.number("clip_end", lo=0.0, lo_open=True)
        if matrix is not None:
            m = np.array(matrix, dtype=object)
            ok = m.shape == (4, 4) and all(_is_number(v) for v in m.ravel())
            if not ok:
                raise f.error("matrix_world", "a 4×4 list of numbers (rows)", matrix)
            m = np.array(matrix, dtype=np.float64)
            if abs(np.linalg.det(m[:3, :3])) < 1e-12 or not np.allclose(m[3], (0, 0, 0, 1)):
                raise f.error("matrix_world", "an invertible rigid transform with last row [0, 0, 0, 1]", matrix)
            if camera_type == "ORTHO" and ortho_scale is None:
                raise f.error("ortho_scale", "a number > 0 (scene units) for an ORTHO camera with matrix_world", None)
            if clip_start is None or clip_end is None or not clip_start < clip_end:
                raise f.error(
                    "clip_end" if clip_start is not None else "clip_start",
                    "clip_start and clip_end (scene units) with clip_start < clip_end, for matrix_world",
                    {"clip_start": clip_start, "clip_end": clip_end},
                )
            f.done()
            return cls(
                "MATRIX",
                matrix_world=tuple(tuple(row) for row in m.tolist()),
                type=camera_type,
                lens_mm=lens_mm,
                ortho_scale=ortho_scale,
                clip_start=clip_start,
                clip_end=clip_end,
            )
        for key, value in (("ortho_scale", ortho_scale), ("clip_start", clip_start), ("clip_end", clip_end)):
            if value is not None:
                raise f.error(key, "no value with orbit (it is computed from the volume's size)", value)
        azimuth, elevation, factor = 30.0, 20.0, 1.15
        if orbit is not None:
            azimuth = orbit.number("azimuth_deg", 30.0)
            elevation = orbit.number("elevation_deg", 20.0, lo=-90.0, hi=90.0)
            factor = orbit.number("distance_factor", 1.15, lo=0.0, hi=1000.0, lo_open=True)
            orbit.done()
        f.done()
        return cls("ORBIT", azimuth, elevation, factor, type=camera_type, lens_mm=lens_mm)

    def to_dict(self):
        d = {"type": self.type}
        if self.type == "PERSP":
            d["lens_mm"] = self.lens_mm
        if self.kind == "ORBIT":
            d["orbit"] = {
                "azimuth_deg": self.azimuth_deg,
                "elevation_deg": self.elevation_deg,
                "distance_factor": self.distance_factor,
            }
        else:
            d["matrix_world"] = [list(row) for row in self.matrix_world]
            d.update(
                _drop_none({"ortho_scale": self.ortho_scale, "clip_start": self.clip_start, "clip_end": self.clip_end})
            )
        return d


@dataclass
class PlaneSpec:
    """A cutting plane: keeps the side ``normal`` points to (docs/CONVENTIONS.md), ``inverted`` keeps the other.

    space "VOLUME": point as fractions (0…1) of the volume's voxel-cell box along i, j, k, normal along the
    volume's i, j, k axes; space "SCENE": point in scene units, normal in scene axes.
    """

    point: tuple = (0.5, 0.5, 0.5)
    normal: tuple = (0.0, 0.0, 1.0)
    space: str = "VOLUME"
    inverted: bool = False

    @classmethod
    def parse(cls, f):
        space = f.choice("space", SPACES, "VOLUME")
        point = f.vector("point", 3, (0.5, 0.5, 0.5) if space == "VOLUME" else None, required=True)
        normal = _unit_vector(f, "normal")
        inverted = f.boolean("inverted", False)
        f.done()
        return cls(point, normal, space, inverted)

    def to_dict(self):
        return {"point": list(self.point), "normal": list(self.normal), "space": self.space, "inverted": self.inverted}

    def scene_point_normal(self, index_to_scene, shape):
        """(point, unit normal) in scene space, given the volume's 4×4 index→scene matrix and (nx, ny, nz)."""
        if self.space == "SCENE":
            normal = np.asarray(self.normal, dtype=np.float64)
            return np.asarray(self.point, dtype=np.float64), normal / np.linalg.norm(normal)
        m = np.asarray(index_to_scene, dtype=np.float64)
        index = -0.5 + np.asarray(self.point) * np.asarray(shape, dtype=np.float64)
        point = (m @ np.append(index, 1.0))[:3]
        normal = np.linalg.inv(m[:3, :3]).T @ np.asarray(self.normal, dtype=np.float64)
        return point, normal / np.linalg.norm(normal)


def euler_xyz_matrix(angles_rad):
    """3×3 rotation of Euler angles (x, y, z) in radians, order XYZ as Blender's: x first, then y, then z."""
    cx, cy, cz = np.cos(angles_rad)
    sx, sy, sz = np.sin(angles_rad)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def matrix_euler_xyz(rotation):
    """The XYZ Euler angles (radians) of a 3×3 rotation: the inverse of :func:`euler_xyz_matrix` (at y = ±90°,
    where only x ± z is fixed, z is 0)."""
    r = np.asarray(rotation, dtype=np.float64)
    sin_y = float(np.clip(-r[2, 0], -1.0, 1.0))
    y = math.asin(sin_y)
    if math.hypot(r[0, 0], r[1, 0]) > 1e-9:
        return (math.atan2(r[2, 1], r[2, 2]), y, math.atan2(r[1, 0], r[0, 0]))
    return (math.atan2(math.copysign(1.0, sin_y) * r[0, 1], r[1, 1]), y, 0.0)


@dataclass
class BoxSpec:
    """A crop box: keeps what lies inside it, as the Empty of Cut › Crop Box (its local cube |x|, |y|, |z| ≤ 1).

    space "VOLUME": center as fractions (0…1) of the volume's voxel-cell box along i, j, k, size as fractions of
    that box's extent along i, j, k (1: all of it), the box's edges along the volume's axes; space "SCENE": center
    in scene units, size the box's edge lengths in scene units, rotation_deg its XYZ Euler angles in degrees (as
    Blender's Rotation of an object in XYZ Euler mode). Only SCENE boxes turn: in VOLUME space a turned box would
    not stay a box where the voxels are not cubes.
    """

    center: tuple = (0.5, 0.5, 0.5)
    size: tuple = (1.0, 1.0, 1.0)
    rotation_deg: tuple = (0.0, 0.0, 0.0)
    space: str = "VOLUME"

    @classmethod
    def parse(cls, f):
        space = f.choice("space", SPACES, "VOLUME")
        center = f.vector("center", 3, (0.5, 0.5, 0.5) if space == "VOLUME" else None, required=True)
        size = f.vector("size", 3, required=True)
        if min(size) <= 0:
            raise f.error(
                "size",
                "a list of 3 numbers > 0 ("
                + (
                    "fractions of the volume's extent along i, j, k)"
                    if space == "VOLUME"
                    else "edge lengths in scene units)"
                ),
                list(size),
            )
        rotation = f.vector("rotation_deg", 3, (0.0, 0.0, 0.0))
        if space == "VOLUME" and any(rotation):
            raise f.error(
                "rotation_deg",
                "no rotation in space VOLUME (the box's edges follow the volume's i, j, k "
                "axes; use space SCENE to turn it)",
                list(rotation),
            )
        f.done()
        return cls(center, size, rotation, space)

    def to_dict(self):
        d = {"center": list(self.center), "size": list(self.size), "space": self.space}
        if self.space == "SCENE":
            d["rotation_deg"] = list(self.rotation_deg)
        return d

    def scene_box(self, index_to_scene, shape, name="crop_box", source=None):
        """(center, XYZ Euler angles in radians, half edge lengths) in scene space, given the volume's 4×4
        index→scene matrix and (nx, ny, nz): the crop box Empty's location, rotation and scale. A VOLUME box on a
        volume whose axes are not perpendicular would be sheared, which an Empty cannot be: SpecError ``name``."""
        if self.space == "SCENE":
            return (
                np.asarray(self.center, dtype=np.float64),
                tuple(math.radians(a) for a in self.rotation_deg),
                0.5 * np.asarray(self.size, dtype=np.float64),
            )
        m = np.asarray(index_to_scene, dtype=np.float64)
        n = np.asarray(shape, dtype=np.float64)
        center = (m @ np.append(-0.5 + np.asarray(self.center) * n, 1.0))[:3]
        edges = m[:3, :3] @ np.diag(0.5 * np.asarray(self.size) * n)
        half = np.linalg.norm(edges, axis=0)
        rotation = edges / half
        if np.linalg.det(rotation) < 0:  # a mirrored volume: the box is the same with one axis turned round
            rotation[:, 0] = -rotation[:, 0]
        if not np.allclose(rotation.T @ rotation, np.eye(3), rtol=0.0, atol=1e-6):
            raise SpecError(
                f"{name}.space",
                "SCENE for a volume whose i, j, k axes are not perpendicular (a VOLUME "
                "box would be sheared, which a crop box Empty cannot be)",
                self.space,
                source,
            )
        return center, matrix_euler_xyz(rotation), half


@dataclass
class AnimationSpec:
    """STILL (one frame), TURNTABLE (``frames`` views turning ``degrees`` about the volume's vertical axis),
    SWEEP (cutting plane ``plane`` moving along its normal from fraction ``start`` to ``end`` of the volume's
    extent in ``frames`` steps) or FRAMES (the scene's frames ``first``…``last``, e.g. a 4D series)."""

    kind: str = "STILL"
    frame: int = 1
    frames: int = 1
    degrees: float = 360.0
    plane: int = 0
    start: float = 0.0
    end: float = 1.0
    first: int = 1
    last: int = 1

    @classmethod
    def parse(cls, f):
        kind = f.choice("kind", ANIMATIONS, "STILL")
        spec = cls(kind)
        if kind == "STILL":
            spec.frame = f.integer("frame", 1, lo=0, hi=1_000_000)
        elif kind == "TURNTABLE":
            spec.frames = f.integer("frames", 36, lo=1, hi=MAX_FRAMES)
            spec.degrees = f.number("degrees", 360.0, lo=-36000.0, hi=36000.0)
        elif kind == "SWEEP":
            spec.frames = f.integer("frames", 24, lo=1, hi=MAX_FRAMES)
            spec.plane = f.integer("plane", 0, lo=0)
            spec.start = f.number("start", 0.0, lo=-1.0, hi=2.0)
            spec.end = f.number("end", 1.0, lo=-1.0, hi=2.0)
        else:
            spec.first = f.integer("first", 1, lo=0, hi=1_000_000)
            spec.last = f.integer("last", spec.first, lo=spec.first, hi=spec.first + MAX_FRAMES - 1)
        f.done()
        return spec

    def frame_numbers(self):
        """The scene frame numbers rendered, in order."""
        if self.kind == "STILL":
            return [self.frame]
        if self.kind == "FRAMES":
            return list(range(self.first, self.last + 1))
        return list(range(1, self.frames + 1))

    def to_dict(self):
        if self.kind == "STILL":
            return {"kind": "STILL", "frame": self.frame}
        if self.kind == "TURNTABLE":
            return {"kind": "TURNTABLE", "frames": self.frames, "degrees": self.degrees}
        if self.kind == "SWEEP":
            return {"kind": "SWEEP", "frames": self.frames, "plane": self.plane, "start": self.start, "end": self.end}
        return {"kind": "FRAMES", "first": self.first, "last": self.last}


@dataclass
class OverlaySpec:
    """Drawn into the written image (core.overlay): a colour-bar legend of the TF and a scale bar.

    legend: labels (number of value labels, about), position RIGHT/LEFT, units (None: the TF's or the
    volume's), range (None: the TF's window clipped to the data's range). scale_bar: length_mm (None: a
    round length near a fifth of the width), position a corner. font: a font file (None: Blender's).
    """

    legend: bool = False
    legend_labels: int = 5
    legend_position: str = "RIGHT"
    legend_units: Optional[str] = None
    legend_range: Optional[tuple] = None
    scale_bar: bool = False
    scale_bar_length_mm: Optional[float] = None
    scale_bar_position: str = "BOTTOM_LEFT"
    font: Optional[str] = None

    @classmethod
    def parse(cls, f):
        spec = cls()
        legend = f.sub("legend")
        if legend is not None:
            spec.legend = legend.boolean("enabled", True)
            spec.legend_labels = legend.integer("labels", 5, lo=2, hi=20)
            spec.legend_position = legend.choice("position", LEGEND_POSITIONS, "RIGHT")
            spec.legend_units = legend.string("units")
            spec.legend_range = legend.vector("range", 2)
            if spec.legend_range is not None and spec.legend_range[0] == spec.legend_range[1]:
                raise legend.error("range", "[lo, hi] with lo != hi", list(spec.legend_range))
            legend.done()
        bar = f.sub("scale_bar")
        if bar is not None:
            spec.scale_bar = bar.boolean("enabled", True)
            spec.scale_bar_length_mm = bar.number("length_mm", lo=0.0, lo_open=True)
            spec.scale_bar_position = bar.choice("position", CORNERS, "BOTTOM_LEFT")
            bar.done()
        spec.font = f.string("font", nonempty=True)
        f.done()
        return spec

    def to_dict(self):
        d = {}
        if self.legend:
            d["legend"] = _drop_none(
                {
                    "enabled": True,
                    "labels": self.legend_labels,
                    "position": self.legend_position,
                    "units": self.legend_units,
                    "range": None if self.legend_range is None else list(self.legend_range),
                }
            )
        if self.scale_bar:
            d["scale_bar"] = _drop_none(
                {"enabled": True, "length_mm": self.scale_bar_length_mm, "position": self.scale_bar_position}
            )
        if self.font is not None:
            d["font"] = self.font
        return d


# -- the spec -----------------------------------------------------------------------------------


@dataclass
class RenderSpec:
    """One render (or animation), everything the image depends on; paths relative to ``base_dir``."""

    input: InputSpec
    transfer_function: TransferSpec = field(default_factory=lambda: TransferSpec(preset="grey_ramp"))
    channels: Optional[ChannelsSpec] = None
    label_colours: Optional[LabelColoursSpec] = None
    mode: str = "EMISSION_ABSORPTION"
    engine: str = "CYCLES"
    classification: str = "POST"
    method: str = "AUTO"
    quality: str = "STANDARD"
    samples: Optional[int] = None
    phase: str = "HENYEY_GREENSTEIN"
    anisotropy: float = 0.0
    camera: CameraSpec = field(default_factory=CameraSpec)
    resolution: tuple = (512, 512)
    cutting_planes: list = field(default_factory=list)
    crop_boxes: list = field(default_factory=list)
    light_rig: str = "NONE"
    background_color: Optional[tuple] = None
    transparent: bool = False
    animation: AnimationSpec = field(default_factory=AnimationSpec)
    overlays: OverlaySpec = field(default_factory=OverlaySpec)
    output: str = "render.png"
    color_depth: Optional[str] = None
    base_dir: str = "."
    source: Optional[str] = None

    # -- reading --------------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, d, base_dir=".", source=None):
        """The spec of a parsed JSON object; raises SpecError naming the first bad field."""
        f = _Fields(d, "", source)
        fmt = f.raw("format", FORMAT)
        if fmt != FORMAT:
            raise f.error("format", repr(FORMAT), fmt)
        spec = cls(InputSpec.parse(f.sub("input", required=True)), base_dir=os.fspath(base_dir), source=source)
        tf_fields = f.sub("transfer_function")
        if tf_fields is not None:
            spec.transfer_function = TransferSpec.parse(tf_fields)
        channels = f.sub("channels")
        if channels is not None:
            spec.channels = ChannelsSpec.parse(channels)
        label_colours = f.sub("label_colours")
        if label_colours is not None:
            spec.label_colours = LabelColoursSpec.parse(label_colours)
        _read_rendering(f, spec)
        _read_staging(f, spec, source)
        animation = f.sub("animation")
        if animation is not None:
            spec.animation = AnimationSpec.parse(animation)
        if spec.animation.kind == "SWEEP" and spec.animation.plane >= len(spec.cutting_planes):
            raise SpecError(
                "animation.plane",
                f"the index of one of the {len(spec.cutting_planes)} cutting_planes"
                + (" (a sweep moves a cutting plane: add one)" if not spec.cutting_planes else ""),
                spec.animation.plane,
                source,
            )
        overlays = f.sub("overlays")
        if overlays is not None:
            spec.overlays = OverlaySpec.parse(overlays)
        _read_output(f, spec, source)
        f.done()
        return spec

    @classmethod
    def loads(cls, text, base_dir=".", source=None):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SpecError(
                "spec", "valid JSON", found_text=f"{exc.msg} at line {exc.lineno} column {exc.colno}", source=source
            ) from None
        return cls.from_dict(d, base_dir, source)

    @classmethod
    def load(cls, path):
        """The spec in the JSON file ``path``; its relative paths are relative to the file's folder."""
        path = os.path.abspath(os.fspath(path))
        try:
            with open(path, encoding="utf-8") as handle:
                text = handle.read()
        except OSError as exc:
            raise SpecError("spec", "a readable spec file", found_text=f"{path!r} ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise SpecError(
                "spec", "a UTF-8 JSON text file", found_text="bytes that are not UTF-8", source=path
            ) from None
        return cls.loads(text, os.path.dirname(path), source=path)

    # -- writing --------------------------------------------------------------------------------

    def to_dict(self):
        d = {
            "format": FORMAT,
            "input": self.input.to_dict(),
            "transfer_function": self.transfer_function.to_dict(),
            **({"channels": self.channels.to_dict()} if self.channels is not None else {}),
            **({"label_colours": self.label_colours.to_dict()} if self.label_colours is not None else {}),
            "mode": self.mode,
            "engine": self.engine,
            "quality": self.quality,
        }
        if self.classification != "POST":
            d["classification"] = self.classification
        if self.method != "AUTO":
            d["method"] = self.method
        if self.samples is not None:
            d["samples"] = self.samples
        if self.mode == "LIT":
            d["phase"], d["anisotropy"] = self.phase, self.anisotropy
        d["camera"] = self.camera.to_dict()
        d["resolution"] = list(self.resolution)
        if self.cutting_planes:
            d["cutting_planes"] = [p.to_dict() for p in self.cutting_planes]
        if self.crop_boxes:
            d["crop_boxes"] = [b.to_dict() for b in self.crop_boxes]
        d["light_rig"] = self.light_rig
        d["background"] = _drop_none(
            {
                "color": None if self.background_color is None else list(self.background_color),
                "transparent": self.transparent,
            }
        )
        d["animation"] = self.animation.to_dict()
        overlays = self.overlays.to_dict()
        if overlays:
            d["overlays"] = overlays
        d["output"] = _drop_none({"path": self.output, "color_depth": self.color_depth})
        return d

    def dumps(self):
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def rebased(self, base_dir):
        """A copy whose paths are rewritten relative to ``base_dir`` (same files; far-away ones absolute)."""
        base_dir = os.path.abspath(os.fspath(base_dir))
        spec = copy.deepcopy(self)

        def move(path):
            if path is None or path.startswith(SAMPLE_PREFIX):
                return path
            return _relative(self.resolve(path), base_dir)

        spec.input.path = move(self.input.path)
        spec.input.label_table = move(self.input.label_table) if self.input.label_table else ""
        spec.transfer_function.file = move(self.transfer_function.file)
        if spec.label_colours is not None:
            spec.label_colours.path = move(self.label_colours.path)
            spec.label_colours.label_table = (
                move(self.label_colours.label_table) if self.label_colours.label_table else ""
            )
        spec.output = move(self.output)
        spec.overlays.font = move(self.overlays.font)
        spec.base_dir = base_dir
        return spec

    def save(self, path):
        """Write the spec as JSON to ``path``, its relative paths rewritten relative to that file's folder."""
        path = os.path.abspath(os.fspath(path))
        spec = self.rebased(os.path.dirname(path))
        atomic.write_text(path, spec.dumps())  # whole or not at all
        spec.source = path
        return spec

    # -- paths ----------------------------------------------------------------------------------

    def resolve(self, path):
        """``path`` made absolute against the spec's folder (sample inputs as they are)."""
        if path.startswith(SAMPLE_PREFIX):
            return path
        return _resolve(os.path.abspath(self.base_dir), path)

    def input_path(self):
        return self.resolve(self.input.path)

    @property
    def image_format(self):
        return IMAGE_FORMATS[os.path.splitext(self.output)[1].lower()]

    @property
    def image_color_depth(self):
        return self.color_depth or DEFAULT_COLOR_DEPTH[self.image_format]

    def output_path(self, frame=None):
        """The image file for ``frame``: a run of '#' in the name becomes the zero-padded frame number;
        without one, animations get ``_0001`` before the extension and stills keep the name."""
        path = self.resolve(self.output)
        if frame is None or (self.animation.kind == "STILL" and "#" not in os.path.basename(path)):
            return path
        return frame_path(path, frame)

    def output_paths(self):
        return [self.output_path(frame) for frame in self.animation.frame_numbers()]

    def check_files(self):
        """Raise SpecError for a missing input or transfer-function file (before any work is done)."""
        path = self.input_path()
        if self.input.sample is None and is_series(path) and len(glob.glob(path)) < 2:
            raise SpecError(
                "input.path",
                "a time series pattern matching two or more files, one per frame",
                found_text=f"{path!r}, which matches {len(glob.glob(path))}",
                source=self.source,
            )
        if self.input.sample is None and not is_series(path) and not os.path.exists(path):
            raise SpecError(
                "input.path",
                "an existing volume file, a time series pattern such as frames/vol_*.nii.gz (or sample:HEAD_PHANTOM)",
                found_text=f"{path!r}, which does not exist",
                source=self.source,
            )
        for key in ("path", "label_table"):
            named = getattr(self.label_colours, key, "") if self.label_colours is not None else ""
            if named and not os.path.isfile(self.resolve(named)):
                raise SpecError(
                    f"label_colours.{key}",
                    "an existing label map file" if key == "path" else "an existing label table file",
                    found_text=f"{self.resolve(named)!r}, which does not exist",
                    source=self.source,
                )
        if self.transfer_function.file is not None:
            tf_path = self.resolve(self.transfer_function.file)
            if not os.path.isfile(tf_path):
                raise SpecError(
                    "transfer_function.file",
                    "an existing transfer-function file",
                    found_text=f"{tf_path!r}, which does not exist",
                    source=self.source,
                )
        if self.overlays.font is not None and not os.path.isfile(self.resolve(self.overlays.font)):
            raise SpecError(
                "overlays.font",
                "an existing font file (.ttf, .otf, .woff2)",
                found_text=f"{self.resolve(self.overlays.font)!r}, which does not exist",
                source=self.source,
            )


def float32_decimal(value):
    """The shortest decimal that reads back as the same float32 as ``value`` (1.1 for 1.100000023841858).

    The UI holds a spec's numbers in single-precision properties; the scene a spec builds uses them as the UI
    would, and a saved spec writes them this way, so that UI, spec and saved spec place things identically."""
    return float(str(np.float32(value)))


def frame_path(path, frame):
    """``path`` with its last run of '#' replaced by the zero-padded frame (or ``_0001`` added before the extension)."""
    folder, name = os.path.split(path)
    stem, extension = os.path.splitext(name)
    end = stem.rfind("#")
    if end < 0:
        return os.path.join(folder, f"{stem}_{frame:04d}{extension}")
    start = end
    while start > 0 and stem[start - 1] == "#":
        start -= 1
    return os.path.join(folder, f"{stem[:start]}{frame:0{end - start + 1}d}{stem[end + 1 :]}{extension}")


def turntable_angles_deg(frames, degrees):
    """The turn (degrees) of each of ``frames`` frames: 0, d/N, …; a full turn does not repeat its first view."""
    return [degrees * i / frames for i in range(frames)]


def sweep_fractions(frames, start, end):
    """Where a swept plane sits in each frame, as a fraction of the volume's extent along its normal."""
    if frames == 1:
        return [start]
    return [start + (end - start) * i / (frames - 1) for i in range(frames)]


def _read_rendering(f, spec):
    """The engine, the mode it can render, classification, quality, samples and phase function of a spec."""
    spec.engine = f.choice("engine", ENGINES, "CYCLES")
    modes = ENGINE_MODES[spec.engine]
    mode = f.raw("mode", "EMISSION_ABSORPTION")
    if not (isinstance(mode, str) and mode.upper() in modes):
        others = [e for e, m in ENGINE_MODES.items() if isinstance(mode, str) and mode.upper() in m]
        extra = f" (that mode needs engine {' or '.join(others)})" if others else ""
        raise f.error("mode", f"one of {', '.join(modes)} for engine {spec.engine}{extra}", mode)
    spec.mode = mode.upper()
    spec.classification = f.choice("classification", ENGINE_CLASSIFICATIONS[spec.engine], "POST")
    spec.method = f.choice("method", registry.methods_of(spec.engine), "AUTO")
    try:
        registry.check_method(spec.engine, spec.mode, spec.method)
    except ValueError as error:
        raise f.error("method", f"a method of engine {spec.engine} that renders {spec.mode}", spec.method) from error
    try:
        registry.check_method_classification(spec.engine, spec.method, spec.classification)
    except ValueError:
        raise f.error("classification", f"'POST' with method {spec.method}", spec.classification) from None
    spec.quality = f.choice("quality", QUALITIES, "STANDARD")
    spec.samples = f.integer("samples", None, lo=1, hi=ENGINE_MAX_SAMPLES.get(spec.engine, 1 << 20))
    phases = registry.RENDERER_BY_NAME[spec.engine].phases if spec.mode == "LIT" else PHASE_FUNCTIONS
    spec.phase = f.choice("phase", phases, "HENYEY_GREENSTEIN")
    spec.anisotropy = f.number("anisotropy", 0.0, lo=-1.0, hi=1.0)


def _read_staging(f, spec, source):
    """The camera, resolution, cutting planes, crop boxes, light rig and background of a spec."""
    camera = f.sub("camera")
    if camera is not None:
        spec.camera = CameraSpec.parse(camera)
    resolution = f.vector("resolution", 2, (512, 512), lo=1, hi=MAX_RESOLUTION)
    if any(n != int(n) for n in resolution):
        raise f.error("resolution", f"two whole numbers in [1, {MAX_RESOLUTION}] (width, height)", list(resolution))
    spec.resolution = (int(resolution[0]), int(resolution[1]))
    planes = f.raw("cutting_planes", [])
    if not isinstance(planes, list):
        raise f.error("cutting_planes", "a list of planes [{point, normal, space, inverted}, …]", planes)
    spec.cutting_planes = [PlaneSpec.parse(_Fields(p, f"cutting_planes[{i}]", source)) for i, p in enumerate(planes)]
    boxes = f.raw("crop_boxes", [])
    if not isinstance(boxes, list):
        raise f.error("crop_boxes", "a list of crop boxes [{center, size, rotation_deg, space}, …]", boxes)
    spec.crop_boxes = [BoxSpec.parse(_Fields(b, f"crop_boxes[{i}]", source)) for i, b in enumerate(boxes)]
    spec.light_rig = f.choice("light_rig", LIGHT_RIGS, "NONE")
    background = f.sub("background")
    if background is not None:
        spec.background_color = background.vector("color", 3, lo=0.0, hi=1.0)
        spec.transparent = background.boolean("transparent", False)
        background.done()


def _read_output(f, spec, source):
    """The output path, its image format's colour depth, and whether the format can hold a transparent
    background."""
    output = f.sub("output", required=True)
    spec.output = output.string("path", required=True, nonempty=True)
    extension = os.path.splitext(spec.output)[1].lower()
    if extension not in IMAGE_FORMATS:
        raise output.error("path", f"an image path ending in {', '.join(IMAGE_FORMATS)}", spec.output)
    image_format = IMAGE_FORMATS[extension]
    depth = output.raw("color_depth")
    if depth is not None:
        depth = str(depth)
        if depth not in COLOR_DEPTHS[image_format]:
            expected = f"one of {', '.join(COLOR_DEPTHS[image_format])} for {extension}"
            raise output.error("color_depth", expected, output.raw("color_depth"))
    spec.color_depth = depth
    output.done()
    if spec.transparent and image_format == "JPEG":
        raise SpecError(
            "background.transparent",
            "an output with alpha (.png, .exr, .tif) for a transparent background",
            spec.output,
            source,
        )


def parse_frame_list(text):
    """Scene frame numbers from a list such as ``"1-4,9,12-13"`` (ranges inclusive, in the order given, no
    repeats): what `render --only-frames` takes and tools/farm.py writes. Raises ValueError with the reason."""
    frames, seen = [], set()
    for part in str(text).split(","):
        part = part.strip()
        first, dash, last = part.partition("-")
        try:
            lo, hi = (int(first), int(last)) if dash else (int(part), int(part))
        except ValueError:
            raise ValueError(
                f"a frame list such as 1-4,9 (numbers and ranges, comma-separated), found {text!r}"
            ) from None
        if lo < 0 or hi < lo:
            raise ValueError(f"a frame range FIRST-LAST with 0 <= FIRST <= LAST, found {part!r} in {text!r}")
        for frame in range(lo, hi + 1):
            if frame not in seen:
                frames.append(frame)
                seen.add(frame)
    return frames


def format_frame_list(frames):
    """The shortest ``parse_frame_list`` text for ``frames`` (consecutive runs as ranges): [1, 2, 3, 7] → "1-3,7"."""
    runs = []
    for frame in frames:
        if runs and frame == runs[-1][1] + 1:
            runs[-1][1] = frame
        else:
            runs.append([frame, frame])
    return ",".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)


REPORT_SUFFIX = ".report.json"

SERVE_RESULT_PREFIX = "voxel_optics.serve.result "
"""How `blender -c voxel_optics serve` (addon/serve.py) marks a task's result line for tools/farm.py."""


def report_path(image_path):
    """The JSON report written beside each rendered image."""
    return os.path.splitext(image_path)[0] + REPORT_SUFFIX


def frame_done(image_path):
    """A frame is done when its image and its report exist (the report is written last, in one step)."""
    return os.path.isfile(image_path) and os.path.isfile(report_path(image_path))


def apply_overrides(spec, output=None, output_dir=None, resolution=None, samples=None):
    """The spec with a quick-look change: another output path or folder (keeping the file name), resolution
    or sample count; checked as a loaded spec is."""
    if output:
        spec.output = os.path.abspath(output)
    if output_dir:
        spec.output = os.path.join(os.path.abspath(output_dir), os.path.basename(spec.output))
    if resolution:
        spec.resolution = tuple(int(n) for n in resolution)
    if samples:
        spec.samples = int(samples)
    if output or output_dir or resolution or samples:
        checked = RenderSpec.from_dict(spec.to_dict(), spec.base_dir, spec.source)
        checked.source = spec.source
        return checked
    return spec
