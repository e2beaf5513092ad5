"""A volume's 2D transfer function (core.transfer2d) on its Volume: stored as JSON beside the 1D one, whose colours
it takes; its joint histogram for the Classify panel.

``settings.transfer_2d_json`` holds the TransferFunction2D (empty: the volume is classified by its 1D function
alone); the Voxel Optics engine and the OSL ray-marcher render it, Cycles and EEVEE (which classify in a node
material, by value only) refuse it at Apply Mode. ``voxel_optics_classify.histogram2d_json`` holds the counts
over value × gradient magnitude that the panel draws with the function's opacity over them.
"""

import json

import numpy as np

from ..core import transfer2d as core_2d
from ..nodes.modes import ModeError

RENDERERS = ("VOXEL_OPTICS", "OSL")
HISTOGRAM_BINS = (128, 64)


def is_2d(obj):
    return bool(obj.data.voxel_optics.transfer_2d_json)


def transfer_2d(obj):
    """The volume's TransferFunction2D as stored (no Opacity Scale), or None."""
    text = obj.data.voxel_optics.transfer_2d_json
    return core_2d.TransferFunction2D.from_dict(json.loads(text)) if text else None


def optical_2d(obj):
    """The 2D function the marchers render: the Opacity Scale applied, as to the 1D one."""
    found = transfer_2d(obj)
    return None if found is None else found.scaled(obj.data.voxel_optics.opacity_scale)


def store_histogram2d(obj, data, spacing):
    """Count ``data`` (the volume's values) over value × gradient magnitude into the Classify settings."""
    settings = obj.data.voxel_optics
    value_range = (settings.value_min, settings.value_max) if settings.value_max > settings.value_min else None
    counts, v_edges, g_edges = core_2d.histogram2d(data, spacing, HISTOGRAM_BINS, value_range)
    record = {"counts": counts.astype(int).tolist(), "value_range": [float(v_edges[0]), float(v_edges[-1])]}
    record["gradient_max"] = float(g_edges[-1])
    obj.data.voxel_optics_classify.histogram2d_json = json.dumps(record)
    return record


def histogram2d(obj):
    text = obj.data.voxel_optics_classify.histogram2d_json
    return json.loads(text) if text else None


def store_boundaries(obj, base, data, spacing, iso_values, opacity, thickness, gradient_max=0.0):
    """Give ``obj`` Levoy's iso-contour 2D function (core.transfer2d.levoy_iso_contours) around ``iso_values``,
    colours from ``base`` (its 1D function), over the volume's value range and gradients up to ``gradient_max``
    (0: the joint histogram's, its 99.5th percentile); counts the histogram first when there is none."""
    settings = obj.data.voxel_optics
    if settings.channels_json or settings.label_table_json:
        kind = "channels" if settings.channels_json else "labels"
        raise ValueError(f"{obj.name} has {kind}: a 2D transfer function classifies one field of values")
    record = histogram2d(obj) or store_histogram2d(obj, data, spacing)
    lo, hi = record["value_range"]
    inside = [float(v) for v in iso_values if lo <= v <= hi]
    if not inside:
        raise ValueError(
            f"expected iso values within the volume's values {lo:.4g} … {hi:.4g}, found {list(iso_values)}"
        )
    tf2d = core_2d.levoy_iso_contours(
        base, inside, float(opacity), float(thickness), (lo, hi), gradient_max or record["gradient_max"]
    )
    settings.transfer_2d_json = json.dumps(tf2d.to_dict())
    return tf2d


def clear(obj):
    obj.data.voxel_optics.transfer_2d_json = ""


def check(obj, engine, classification):
    """A ModeError, before anything changes, where a 2D function cannot be rendered."""
    if not is_2d(obj):
        return
    if engine not in RENDERERS:
        raise ModeError(
            f"{obj.name} has a 2D transfer function (value × gradient): the Voxel Optics engine or the OSL "
            f"ray-marcher render it, {engine} classifies by value only (Clear 2D to render it there)"
        )
    if classification != "POST":
        raise ModeError(f"a 2D transfer function is post-classified: 'POST', found {classification!r}")


def default_iso(data):
    """An iso value for the first boundary: Otsu's threshold of the values (the split between the two largest
    populations: air and tissue, background and cells)."""
    from ..core.transfer_presets import otsu_threshold

    found = otsu_threshold(np.asarray(data))
    return 0.0 if found is None else float(found)
