"""An intensity volume coloured by a label map (core.labelled) on its Volume: which label map, how strongly.

``settings.label_colouring_json`` holds {"source": the label map object's name, "strength": k, "unlabelled":
"SHOW"|"HIDE"} (empty: the volume's own colours). The label map is another Voxel Optics volume (a label map,
adapter.labels) on the same voxels; its table's colours and visibility colour this one (its opacities do not: the
intensity gives the opacity). The engine samples both (engine.kernel.prepare_labelled); Cycles and EEVEE read the
label map's indicator grids, written into this volume's prepared file (core.prepare's ``label_data``), through
nodes.transfer.build_labelled_group; OSL does not draw it (refused).
"""

import json

import bpy

from ..core import labelled as core_labelled
from ..core import labels as core_labels
from ..nodes.modes import ModeError
from . import labels as label_rows


class LabelColourError(ModeError):
    """What stops a label map colouring this volume (the message says what was expected and found)."""


def colouring(obj):
    """The stored colouring ({"source", "strength", "unlabelled"}), or None."""
    text = obj.data.voxel_optics.label_colouring_json
    return json.loads(text) if text else None


def source(obj):
    """The label map object that colours ``obj`` (None when none does); LabelColourError when it is gone."""
    found = colouring(obj)
    if found is None:
        return None
    label_obj = bpy.data.objects.get(found["source"])
    if label_obj is None or label_obj.type != "VOLUME" or not label_rows.is_label_map(label_obj):
        raise LabelColourError(
            f"{obj.name!r} is coloured by the label map {found['source']!r}, which is no longer a label map volume "
            "in this file: choose another, or clear the label colours"
        )
    return label_obj


def check_pair(obj, label_obj):
    """LabelColourError unless ``label_obj`` is a label map on ``obj``'s voxels (and ``obj`` is not one)."""
    if label_obj is None or label_obj.type != "VOLUME" or not label_obj.data.voxel_optics.is_voxel_optics:
        raise LabelColourError("expected a Voxel Optics label map volume to colour by, found none")
    if not label_rows.is_label_map(label_obj):
        raise LabelColourError(
            f"expected a label map to colour by, found {label_obj.name!r}, an intensity volume (import a "
            "segmentation as a label map: File › Import › Volume, Label Map)"
        )
    if label_rows.is_label_map(obj):
        raise LabelColourError(f"{obj.name!r} is a label map itself: colour its intensity volume by it instead")
    if obj.data.voxel_optics.channels_json or obj.data.voxel_optics.transfer_2d_json:
        raise LabelColourError(
            f"label colours take a volume with one 1D transfer function; {obj.name!r} has "
            f"{'channels' if obj.data.voxel_optics.channels_json else 'a 2D transfer function'}"
        )
    a, b = obj.data.voxel_optics, label_obj.data.voxel_optics
    try:
        core_labelled.check_grids(
            tuple(a.grid_shape),
            json.loads(a.affine_json),
            tuple(b.grid_shape),
            json.loads(b.affine_json),
            label_obj.name,
        )
    except core_labelled.LabelledError as error:
        raise LabelColourError(str(error)) from error


def store(obj, label_obj, strength=1.0, unlabelled="SHOW"):
    """Colour ``obj`` by ``label_obj`` (checked first: nothing changes when it is refused)."""
    check_pair(obj, label_obj)
    if unlabelled not in core_labelled.UNLABELLED:
        raise LabelColourError(f"unlabelled must be one of {core_labelled.UNLABELLED}, found {unlabelled!r}")
    if not 0.0 <= float(strength) <= 1.0:
        raise LabelColourError(f"the label colours' strength must be within 0 … 1, found {strength}")
    record = {"source": label_obj.name, "strength": float(strength), "unlabelled": unlabelled}
    obj.data.voxel_optics.label_colouring_json = json.dumps(record)


def adopt(obj, label_obj):
    """After a successful :func:`store`: the Classify panel's Label Colours fields show what is in use, and the
    label map is hidden (drawn through ``obj`` now, not on its own); True when it was visible before."""
    found, classify = colouring(obj), obj.data.voxel_optics_classify
    classify.label_source, classify.label_strength, classify.label_unlabelled = (
        label_obj,
        found["strength"],
        found["unlabelled"],
    )
    was_shown = not (label_obj.hide_render and label_obj.hide_viewport)
    label_obj.hide_render = label_obj.hide_viewport = True
    return was_shown


def clear(obj):
    obj.data.voxel_optics.label_colouring_json = ""


def check(obj, mode, engine, classification):
    """A ModeError for what label colours rule out: the projections, OSL, other classifications."""
    if colouring(obj) is None:
        return
    label_obj = source(obj)
    if mode not in core_labelled.MODES:
        raise ModeError(
            f"label colours colour a volume in {', '.join(core_labelled.MODES)}; found {mode!r} (clear the label "
            "colours to project the intensity)"
        )
    if engine == "OSL":
        raise ModeError(
            "the OSL ray-marcher does not draw label colours: render them with the Voxel Optics engine, Cycles or EEVEE"
        )
    if classification != "POST":
        raise ModeError(
            f"label colours are post-classified (each sample's nearest label); found classification {classification!r}"
        )
    check_pair(obj, label_obj)
    count = len(core_labelled.indicator_pairs(label_rows.table(label_obj)))
    if engine in ("CYCLES", "EEVEE") and count > core_labels.MAX_INDICATOR_LABELS:
        raise ModeError(
            f"Cycles and EEVEE draw label colours from indicator grids, at most {core_labels.MAX_INDICATOR_LABELS} "
            f"labels; {label_obj.name!r} has {count} (the Voxel Optics engine draws them all)"
        )


def engine_tf(obj, tf, label_data):
    """The LabelledTransferFunction the engine renders ``obj`` with (its TF ``tf``, the label map's values)."""
    found, label_obj = colouring(obj), source(obj)
    return core_labelled.LabelledTransferFunction.from_table(
        tf, label_data, label_rows.table(label_obj), found["strength"], found["unlabelled"]
    )


def indicator_request(obj):
    """(the labels' (value, index) pairs, the label map's values file) Cycles and EEVEE prepare indicator grids
    from, or None."""
    label_obj = source(obj)
    if label_obj is None:
        return None
    from .volume_object import grid_path

    return core_labelled.indicator_pairs(label_rows.table(label_obj)), grid_path(label_obj)


def material_inputs(obj, tf, prepared_report):
    """(intensity TF, index TF, indicator groups, strength, keep of the unlabelled) for
    nodes.transfer.build_labelled_group."""
    found, label_obj = colouring(obj), source(obj)
    groups = sum(1 for name in prepared_report.get("grids", ()) if name.startswith("vo_labels_"))
    table = label_rows.table(label_obj)
    unlabelled = 1.0 if found["unlabelled"] == "SHOW" else 0.0
    return tf, core_labelled.index_tf(table, tf.unit_distance_voxels), groups, found["strength"], unlabelled


def describe(obj):
    """'coloured by nuclei_labels (31 labels), strength 1, unlabelled shown', or ''."""
    found = colouring(obj)
    if found is None:
        return ""
    try:
        table = label_rows.table(source(obj))
    except LabelColourError as error:
        return str(error)
    shown = "shown" if found["unlabelled"] == "SHOW" else "hidden"
    return f"coloured by {found['source']} ({len(table)} labels), strength {found['strength']:.2g}, unlabelled {shown}"
