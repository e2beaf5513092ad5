"""A volume's transfer function in Blender: its editable stops, storing a new one, re-applying the mode with it."""

import json

import numpy as np

from ..core import spec as core_spec
from ..core import transfer as core_transfer
from .backends import apply_mode
from .volume_object import describe_transfer_function, transfer_function, transfer_spec_tf, values_volume


def rebuild_material(context, obj):
    """Re-apply the volume's mode (adapter.backends.apply_mode) with its stored TF, classification, phase and
    jitter; returns the mode's settings report."""
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    return apply_mode(
        context,
        obj,
        settings.mode,
        settings.engine,
        settings.quality,
        settings.classification,
        classify.phase,
        classify.anisotropy,
        settings.jitter,
    )


_SYNCING = []  # while sync_stops fills the stops, their update callbacks are not edits


def sync_stops(obj):
    """Fill the volume's editable colour and opacity stops from its transfer function."""
    _SYNCING.append(obj.name)
    try:
        _fill_stops(obj)
    finally:
        _SYNCING.pop()


def _fill_stops(obj):
    tf, classify = transfer_function(obj), obj.data.voxel_optics_classify
    classify.color_stops.clear()
    for value, r, g, b in tf.color_points:
        stop = classify.color_stops.add()
        stop.value, stop.color = value, (r, g, b)
    classify.opacity_stops.clear()
    for value, alpha in tf.opacity_points:
        stop = classify.opacity_stops.add()
        stop.value, stop.alpha = value, alpha
    classify.active_color_stop = min(classify.active_color_stop, len(classify.color_stops) - 1)
    classify.active_opacity_stop = min(classify.active_opacity_stop, len(classify.opacity_stops) - 1)


def tf_from_stops(obj):
    """The volume's transfer function with its control points replaced by the edited stops."""
    old, classify = transfer_function(obj), obj.data.voxel_optics_classify
    if not classify.color_stops or not classify.opacity_stops:
        raise ValueError("a transfer function needs at least one colour stop and one opacity stop")
    colors = [(s.value, *s.color) for s in classify.color_stops]
    opacities = [(s.value, s.alpha) for s in classify.opacity_stops]
    metadata = dict(old.metadata, edited=True)
    return core_transfer.TransferFunction(
        old.name, colors, opacities, old.unit_distance_voxels, old.units, old.gradient_opacity_points, metadata
    )


LIVE_ENGINES = ("VOXEL_OPTICS",)
"""Renderers that follow stop edits at once: the engine classifies at draw time (new tables, the grid kept). Cycles
and EEVEE render prepared grids and materials built for one transfer function: Apply Stops rebuilds them."""


def follow_stops(obj):
    """A stop edited in the panel: when the volume's renderer follows edits live, store the stops as its transfer
    function (its viewport redraws with them); returns whether it did. Half-edited stops that make no function
    (none of a kind) wait."""
    if _SYNCING or obj.data.voxel_optics.engine not in LIVE_ENGINES:
        return False
    try:
        tf = tf_from_stops(obj)
    except ValueError:
        return False
    old = transfer_function(obj)
    if np.array_equal(tf.color_points, old.color_points) and np.array_equal(tf.opacity_points, old.opacity_points):
        return False  # (the stops as they were: no edit)
    obj.data.voxel_optics.transfer_function_json = json.dumps(tf.to_dict())
    obj.data.voxel_optics_classify.preset = "CUSTOM"
    return True


def store_transfer_function(context, obj, tf, opacity_scale=None, rebuild=True):
    """Make ``tf`` the volume's transfer function: stored JSON, stops and (``rebuild``) its material. A label map
    given a transfer function (a preset, a file, stops) is read as an intensity volume from then on."""
    settings = obj.data.voxel_optics
    if settings.channels_json:
        raise ValueError(
            f"{obj.name} has {len(obj.data.voxel_optics_classify.channels)} channels, each with its own colour map, "
            "window and opacity: edit the channel rows (Classify panel), or import one channel (Channel N)"
        )
    if settings.label_table_json:
        settings.label_table_json = ""
        obj.data.voxel_optics_classify.labels.clear()
    settings.transfer_function_json = json.dumps(tf.to_dict())
    if opacity_scale is not None:
        settings.opacity_scale = opacity_scale
    sync_stops(obj)
    if rebuild:
        rebuild_material(context, obj)


def automatic_transfer_function(obj):
    """What the import chooses for the volume's modality from its values (core.transfer_presets.default_for)."""
    settings = obj.data.voxel_optics
    values = values_volume(obj).data
    return core_transfer.default_for(settings.modality, (settings.value_min, settings.value_max), values)


def apply_preset(context, obj, preset, window=None):
    """Give ``obj`` the transfer-function preset over ``window`` (min, max; None: the automatic one) and record
    both in its Classify settings; returns the transfer function. ``preset`` 'AUTOMATIC' is the import's choice
    (its own window; with ``window``, its preset over that window), 'CUSTOM' the edited stops (a window does not
    apply to them). The window's ends are single precision, as the panel's properties hold them. Raises
    ValueError for an empty window, an unknown preset or a window on custom stops."""
    if window is not None:
        window = tuple(float(np.float32(v)) for v in window)
        if window[0] == window[1]:
            raise ValueError(
                f"The window is empty ({window[0]} … {window[1]}): give Minimum and Maximum different values"
            )
    classify, choice = obj.data.voxel_optics_classify, None
    if preset == "CUSTOM":
        if window is not None:
            raise ValueError("A window maps a preset onto the data: choose a preset (or Automatic) to use one")
        tf = tf_from_stops(obj)
    elif preset == "AUTOMATIC":
        tf = automatic_transfer_function(obj)
        choice = describe_transfer_function(tf)
        rule = tf.metadata.get("rule", "")
        if window is not None and tf.name in core_transfer.PRESETS:
            tf = transfer_spec_tf(obj, core_spec.TransferSpec(preset=tf.name, window=window))
    else:
        tf = transfer_spec_tf(obj, core_spec.TransferSpec(preset=preset, window=window))
    store_transfer_function(context, obj, tf)
    if choice is not None:
        classify.automatic_choice, classify.automatic_rule = choice, rule
    classify.preset, classify.use_window = preset, window is not None
    if window is not None:
        classify.window_min, classify.window_max = window
    else:
        classify.window_min, classify.window_max = tf.value_range if tf.value_range[1] > tf.value_range[0] else (0, 1)
    return tf
