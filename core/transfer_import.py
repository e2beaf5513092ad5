"""Readers of other programs' transfer functions and colour tables.

3D Slicer   ``presets.xml`` (:func:`load_slicer_presets`) and single ``.vp`` files
            (:func:`load_slicer_vp`). In ``scalarOpacity``, ``gradientOpacity`` and
            ``colorTransfer`` the first number counts the numbers that follow: pairs
            (x, α), pairs (|∇f|, factor) and quadruples (x, r, g, b). A count that does not
            match raises a ValueError naming the file, the preset and the field.
ParaView    colour-map JSON (:func:`load_paraview_colormaps`): ``RGBPoints`` (x, r, g, b, …)
            and optional ``Points`` (x, α, midpoint, sharpness, …) opacity.
MRIcron /   ``.lut`` colour tables (:func:`load_lut`): 768 bytes, 256 red then 256 green
ImageJ      then 256 blue (uint8); or NIH Image's form with a 32-byte "ICOL" header.

All of these hold screen colours, sRGB-encoded; with ``srgb=True`` (the default) they are
decoded to the linear RGB a :class:`~.transfer.TransferFunction` holds, so that Blender's
"Standard" view shows what the source program shows. ``srgb=False`` keeps the numbers as
they are. Control-point values and opacities are always kept exactly. None of these files
stores VTK's opacity unit distance; the TFs use one voxel.
"""

import json
import os
import xml.etree.ElementTree as ElementTree

import numpy as np

from .transfer import TransferFunction, srgb_to_linear, window_opacity_points

SLICER_FIELDS = {"scalarOpacity": 2, "gradientOpacity": 2, "colorTransfer": 4}
"""The counted lists of a Slicer volume property and the numbers per control point of each."""

VTK_CURVE_SAMPLES = 32
"""Samples per segment used to follow a ParaView opacity segment with midpoint ≠ 0.5 or sharpness ≠ 0."""


def _counted_list(text, field, where):
    """The (n, k) control points of one Slicer counted list "N v1 v2 … vN" (k from SLICER_FIELDS)."""
    per_point = SLICER_FIELDS[field]
    tokens = text.split()
    try:
        numbers = [float(t) for t in tokens]
    except ValueError as exc:
        raise ValueError(f"{where}: {field} holds a non-number ({exc})") from None
    if not numbers:
        raise ValueError(f"{where}: {field} is empty")
    count = numbers[0]
    if count != int(count) or count < 0:
        raise ValueError(f"{where}: {field} count {tokens[0]!r} is not a whole number")
    values = numbers[1:]
    if len(values) != int(count):
        raise ValueError(f"{where}: {field} says {int(count)} values follow but {len(values)} do")
    if len(values) % per_point or not values:
        raise ValueError(f"{where}: {field} holds {len(values)} values, not a positive multiple of {per_point}")
    return np.array(values, dtype=np.float64).reshape(-1, per_point)


def _numbers(values, where, field):
    """``values`` (a JSON list) as float64, or a ValueError naming the file, map and field."""
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {field} holds a non-number ({exc})") from None


def _slicer_tf(name, lists, shading, path, srgb):
    """A TransferFunction from Slicer's counted lists (dict field → text) and shading numbers."""
    where = f"{path}: preset {name!r}"
    for field in ("scalarOpacity", "colorTransfer"):
        if not (lists.get(field) or "").strip():
            raise ValueError(f"{where}: {field} is missing")
    opacity = _counted_list(lists["scalarOpacity"], "scalarOpacity", where)
    color = _counted_list(lists["colorTransfer"], "colorTransfer", where)
    if srgb:
        color[:, 1:] = srgb_to_linear(color[:, 1:])
    gradient_text = (lists.get("gradientOpacity") or "").strip()
    gradient = _counted_list(gradient_text, "gradientOpacity", where) if gradient_text else None
    metadata = {"source": "3D Slicer", "file": str(path), "srgb_decoded": bool(srgb), **shading}
    return TransferFunction(
        name,
        color,
        opacity,
        units="HU" if name.upper().startswith("CT") else "",
        gradient_opacity_points=gradient,
        metadata=metadata,
    )


def _slicer_shading(interpolation, shade, ambient, diffuse, specular, specular_power):
    """Slicer's shading numbers as metadata (interpolation 0 = nearest, 1 = linear)."""
    return {
        "interpolation": "nearest" if int(float(interpolation)) == 0 else "linear",
        "shade": bool(int(float(shade))),
        "ambient": float(ambient),
        "diffuse": float(diffuse),
        "specular": float(specular),
        "specular_power": float(specular_power),
    }


def load_slicer_presets(path, srgb=True):
    """All presets of a 3D Slicer ``presets.xml`` (its VolumeProperty elements): dict name → TF.

    Shading hints (interpolation, shade, ambient, diffuse, specular, specular_power) go to
    ``metadata``; ``gradientOpacity`` becomes ``gradient_opacity_points``. Presets whose name
    starts with "CT" get units "HU".
    """
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, LookupError) as exc:  # LookupError: an encoding Python lacks (fuzzing found it)
        raise ValueError(f"{path}: not valid XML ({exc})") from None
    presets = {}
    for element in root.iter("VolumeProperty"):
        name = element.get("name") or element.get("id") or f"preset {len(presets) + 1}"
        where = f"{path}: preset {name!r}"
        defaults = {
            "interpolation": "0",
            "shade": "0",
            "ambient": "0.1",
            "diffuse": "0.7",
            "specular": "0.2",
            "specularPower": "10",
        }  # vtkVolumeProperty's defaults
        numbers = {key: element.get(key, default) for key, default in defaults.items()}
        try:
            shading = _slicer_shading(
                numbers["interpolation"],
                numbers["shade"],
                numbers["ambient"],
                numbers["diffuse"],
                numbers["specular"],
                numbers["specularPower"],
            )
        except ValueError as exc:
            raise ValueError(f"{where}: bad shading attribute ({exc})") from None
        presets[name] = _slicer_tf(name, {field: element.get(field) for field in SLICER_FIELDS}, shading, path, srgb)
    if not presets:
        raise ValueError(f"{path}: no VolumeProperty element found (not a 3D Slicer presets file?)")
    return presets


def load_slicer_vp(path, srgb=True):
    """One 3D Slicer volume property file (``.vp``): a TF named after the file.

    The file has nine lines: interpolation type, shade, diffuse, ambient, specular,
    specular power, then the counted lists scalarOpacity, gradientOpacity, colorTransfer
    (an empty gradientOpacity line means none).
    """
    with open(path, encoding="utf-8") as handle:
        lines = [line.strip() for line in handle.read().splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    name = os.path.splitext(os.path.basename(path))[0]
    where = f"{path}: preset {name!r}"
    if len(lines) != 9:
        raise ValueError(
            f"{where}: a .vp file has 9 lines (6 shading numbers, scalarOpacity, "
            f"gradientOpacity, colorTransfer), found {len(lines)}"
        )
    interpolation, shade, diffuse, ambient, specular, specular_power = lines[:6]
    try:
        shading = _slicer_shading(interpolation, shade, ambient, diffuse, specular, specular_power)
    except ValueError as exc:
        raise ValueError(f"{where}: bad shading line ({exc})") from None
    lists = dict(zip(("scalarOpacity", "gradientOpacity", "colorTransfer"), lines[6:]))
    return _slicer_tf(name, lists, shading, path, srgb)


def _vtk_segment_curve(y1, y2, midpoint, sharpness, s):
    """VTK's vtkPiecewiseFunction value between nodes of values y1, y2 at positions ``s`` in [0, 1] along the segment.

    ``midpoint`` moves where the curve reaches (y1 + y2)/2; ``sharpness`` in [0, 0.99] bends the
    segment from linear (0) toward a step (a Hermite curve with slope (1 − sharpness)·(y2 − y1)).
    """
    midpoint = min(max(midpoint, 1e-5), 1 - 1e-5)
    s = np.where(s < midpoint, 0.5 * s / midpoint, 0.5 + 0.5 * (s - midpoint) / (1 - midpoint))
    if sharpness < 0.01:
        return (1 - s) * y1 + s * y2
    power = 1 + 10 * sharpness
    s = np.where(s < 0.5, 0.5 * (2 * s) ** power, 1 - 0.5 * (2 * (1 - s)) ** power)
    tangent = (1 - sharpness) * (y2 - y1)
    value = (
        (2 * s**3 - 3 * s**2 + 1) * y1
        + (-2 * s**3 + 3 * s**2) * y2
        + (s**3 - 2 * s**2 + s) * tangent
        + (s**3 - s**2) * tangent
    )
    return np.clip(value, min(y1, y2), max(y1, y2))


def _paraview_opacity(points, where):
    """(m, 2) opacity points of ParaView ``Points`` (x, α, midpoint, sharpness, …).

    Segments with midpoint 0.5 and sharpness 0 are linear and kept as they are; sharpness > 0.99
    (VTK's step at the midpoint) becomes two points at the step; others are followed with
    VTK_CURVE_SAMPLES samples of VTK's curve.
    """
    if not isinstance(points, list) or len(points) % 4 or not points:
        raise ValueError(
            f"{where}: Points must hold a positive multiple of 4 numbers (x, alpha, midpoint, "
            f"sharpness), found {len(points) if isinstance(points, list) else points!r}"
        )
    nodes = _numbers(points, where, "Points").reshape(-1, 4)
    nodes = nodes[np.argsort(nodes[:, 0], kind="stable")]
    out = [nodes[0, :2]]
    for (x1, y1, midpoint, sharpness), (x2, y2, _, _) in zip(nodes[:-1], nodes[1:]):
        if sharpness > 0.99 and x2 > x1:
            step_x = x1 + min(max(midpoint, 1e-5), 1 - 1e-5) * (x2 - x1)
            out.extend([np.array([step_x, y1]), np.array([step_x, y2])])
        elif (midpoint, sharpness) != (0.5, 0.0) and x2 > x1:
            s = np.arange(1, VTK_CURVE_SAMPLES) / VTK_CURVE_SAMPLES
            curve = _vtk_segment_curve(y1, y2, midpoint, sharpness, s)
            out.extend(np.column_stack([x1 + s * (x2 - x1), curve]))
        out.append(np.array([x2, y2]))
    return np.array(out)


def load_paraview_colormaps(path, opacity=((0.0, 0.0), (1.0, 1.0)), srgb=True):
    """The colour maps of a ParaView colour-map JSON file (a list of maps, or one map): dict name → TF.

    ``RGBPoints`` become the colour points. ``Points`` (x, α, midpoint, sharpness), when
    present, become the opacity; otherwise ``opacity`` over the RGBPoints range (a constant α
    or (t, α) pairs, see :func:`~.transfer.window_opacity_points`; default a 0 → 1 ramp).
    Maps without RGBPoints (categorical "IndexedColors" maps) are skipped. ``ColorSpace``
    and ``NanColor`` go to metadata; colours are interpolated linearly in linear RGB
    whatever ColorSpace says. A repeated name gets " (2)", " (3)", … appended.
    """
    try:
        with open(path, encoding="utf-8") as handle:
            document = json.load(handle)
    except (json.JSONDecodeError, RecursionError) as exc:  # RecursionError: nesting deeper than Python's stack
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    entries = [document] if isinstance(document, dict) else document
    if not isinstance(entries, list):
        raise ValueError(f"{path}: expected a colour map or a list of them, found {type(document).__name__}")
    maps = {}
    for index, entry in enumerate(entries):
        if not isinstance(entry, dict) or "RGBPoints" not in entry:
            continue
        name = str(entry.get("Name", f"colormap {index}"))
        where = f"{path}: colour map {name!r}"
        rgb_points = entry["RGBPoints"]
        if not isinstance(rgb_points, list) or len(rgb_points) % 4 or not rgb_points:
            raise ValueError(
                f"{where}: RGBPoints must hold a positive multiple of 4 numbers (x, r, g, b), "
                f"found {len(rgb_points) if isinstance(rgb_points, list) else rgb_points!r}"
            )
        color = _numbers(rgb_points, where, "RGBPoints").reshape(-1, 4)
        if srgb:
            color[:, 1:] = srgb_to_linear(color[:, 1:])
        if "Points" in entry:
            alpha = _paraview_opacity(entry["Points"], where)
        else:
            alpha = window_opacity_points(opacity, (color[:, 0].min(), color[:, 0].max()))
        metadata = {
            "source": "ParaView",
            "file": str(path),
            "color_space": entry.get("ColorSpace", "RGB"),
            "srgb_decoded": bool(srgb),
        }
        if "NanColor" in entry:
            nan_color = entry["NanColor"]
            if not isinstance(nan_color, list) or len(nan_color) not in (3, 4):
                raise ValueError(f"{where}: NanColor must be 3 numbers (r, g, b), found {nan_color!r}")
            metadata["nan_color"] = _numbers(nan_color, where, "NanColor").tolist()
        key, repeat = name, 2
        while key in maps:
            key, repeat = f"{name} ({repeat})", repeat + 1
        maps[key] = TransferFunction(name, color, alpha, metadata=metadata)
    if not maps:
        raise ValueError(f"{path}: no colour map with RGBPoints found")
    return maps


LUT_RAW_BYTES = 768
NIH_HEADER_BYTES = 32
NIH_MAGIC = b"ICOL"


def load_lut(path, value_range=(0.0, 1.0), opacity=((0.0, 0.0), (1.0, 1.0)), srgb=True):
    """An MRIcron / ImageJ binary colour table (``.lut``) spread over ``value_range`` (lo, hi).

    Entry i of n sits at lo + i/(n − 1)·(hi − lo). Accepted layouts: 768 bytes (256 red,
    256 green, 256 blue, uint8) and NIH Image's 32-byte "ICOL" header (big-endian colour
    count at byte 6) followed by that many red, green and blue bytes. ``opacity`` as in
    :func:`~.transfer.window_opacity_points` (default a 0 → 1 ramp).
    """
    raw = np.fromfile(path, dtype=np.uint8)
    if raw.size == LUT_RAW_BYTES:
        table = raw.reshape(3, 256)
    elif raw.size > NIH_HEADER_BYTES and raw[:4].tobytes() == NIH_MAGIC:
        count = int(raw[6]) << 8 | int(raw[7])
        if count < 2 or raw.size != NIH_HEADER_BYTES + 3 * count:
            raise ValueError(
                f"{path}: NIH Image LUT header says {count} colours, so "
                f"{NIH_HEADER_BYTES + 3 * count} bytes, but the file has {raw.size}"
            )
        table = raw[NIH_HEADER_BYTES:].reshape(3, count)
    else:
        raise ValueError(
            f"{path}: a binary .lut has {LUT_RAW_BYTES} bytes (256 red, 256 green, 256 blue) "
            f"or an 'ICOL' header; this file has {raw.size} bytes"
        )
    rgb = table.T.astype(np.float64) / 255.0
    if srgb:
        rgb = srgb_to_linear(rgb)
    lo, hi = float(value_range[0]), float(value_range[1])
    color = np.column_stack([np.linspace(lo, hi, len(rgb)), rgb])
    name = os.path.splitext(os.path.basename(path))[0]
    metadata = {"source": "LUT", "file": str(path), "srgb_decoded": bool(srgb)}
    return TransferFunction(name, color, window_opacity_points(opacity, (lo, hi)), metadata=metadata)
