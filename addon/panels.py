"""Panels: the "Voxel Optics" sidebar tab of the 3D View and the Volume's data properties, in the order of the work.

1 Import → 2 Classify (preset, window, stops, histogram under the TF) → 3 Mode (engine, quality) →
4 Cut (planes, sweep) → 5 Render (camera, lights, background, overlays, animation, output, specs).
Panels only draw properties and operator buttons; every action is an operator.
"""

import json
import os

import bpy
import numpy as np

from .. import compat
from ..adapter import grid_files, ome_zarr
from ..adapter.backends import applied_key
from ..adapter.backends import get as get_backend
from ..adapter.classification import LIVE_ENGINES
from ..adapter.volume_object import active_volume
from ..core import overlay as core_overlay
from ..core import transfer as core_transfer
from ..core import transfer2d as core_2d
from ..engine.blender import viewport_frame_rate

HISTOGRAM_SIZE = (128, 128)  # square: Blender draws an icon square, so a wide picture sat in an empty box
_previews = {}


def _cutting_planes(scene):
    return [ob for ob in scene.objects if ob.type == "EMPTY" and ob.voxel_optics_plane.is_cutting_plane]


def _preview_icon(prefix, contents, draw):
    """The icon id of a runtime preview picture (bpy.utils.previews, not datablocks) of ``draw()`` (an RGBA float
    image, row 0 on top), made on first draw and kept while ``contents`` (what it shows) stays; the older pictures
    under ``prefix`` are dropped."""
    collection = _previews.get("main")
    if collection is None:
        return None
    key = prefix + str(hash(contents))
    preview = collection.get(key)
    if preview is None:
        for stale in [k for k in collection if k.startswith(prefix)]:
            del collection[stale]
        image = draw()
        preview = collection.new(key)
        preview.image_size = HISTOGRAM_SIZE
        preview.image_pixels_float = np.ascontiguousarray(image[::-1]).ravel()  # Blender's rows go bottom-up
    return preview.icon_id


def histogram_icon(obj):
    """The icon id of a preview picture of the volume's stored histogram with its TF drawn over it (None if none),
    kept per (histogram, TF)."""
    classify, settings = obj.data.voxel_optics_classify, obj.data.voxel_optics
    if not classify.histogram_json:
        return None

    def draw():
        tf = core_transfer.TransferFunction.from_dict(json.loads(settings.transfer_function_json))
        return core_overlay.histogram_image(json.loads(classify.histogram_json), tf, *HISTOGRAM_SIZE)

    contents = (classify.histogram_json, settings.transfer_function_json)
    return _preview_icon(f"{obj.data.name_full}|", contents, draw)


SPARK = "▁▂▃▄▅▆▇█"
SPARK_BINS = 32


def sparklines(obj):
    """Two rows of block characters over the volume's value range: log voxel counts, and the TF's opacity."""
    hist = json.loads(obj.data.voxel_optics_classify.histogram_json)
    counts = np.asarray(hist["counts"], dtype=np.float64)
    groups = np.array_split(counts, min(SPARK_BINS, len(counts)))
    heights = np.log1p([g.sum() for g in groups])
    lo, hi = float(hist["lo"]), float(hist["hi"])
    tf = core_transfer.TransferFunction.from_dict(json.loads(obj.data.voxel_optics.transfer_function_json))
    alpha = tf.opacity(lo + (np.arange(len(groups)) + 0.5) / len(groups) * (hi - lo))

    def line(values):
        peak = values.max() if values.size and values.max() > 0 else 1.0
        return "".join(SPARK[int(round(v / peak * (len(SPARK) - 1)))] for v in values)

    return line(np.asarray(heights)), line(alpha)


class VOXEL_OPTICS_UL_color_stops(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "value", text="", emboss=False)
        row.prop(item, "color", text="")


class VOXEL_OPTICS_UL_opacity_stops(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "value", text="", emboss=False)
        row.prop(item, "alpha", text="", slider=True)


# -- the steps -------------------------------------------------------------------------------------


def wrapped(text, context, char_pixels=7.0):
    """``text`` in lines that fit the panel's width (Blender's labels do not wrap)."""
    import textwrap

    region = getattr(context, "region", None)
    width = region.width if region is not None and region.width > 1 else 300
    scale = getattr(getattr(context, "preferences", None), "system", None)
    scale = getattr(scale, "ui_scale", 1.0) or 1.0
    return textwrap.wrap(text, max(20, int((width - 30) / (char_pixels * scale))))


def draw_import(layout, context):
    col = layout.column(align=True)
    col.operator("voxel_optics.import_volume", icon="FILE_VOLUME")
    col.operator("voxel_optics.add_sample_volume", icon="MESH_ICOSPHERE")
    col.operator("voxel_optics.load_spec", icon="FILEBROWSER")
    obj = active_volume(context)
    if obj is None:
        layout.label(text="Select a Voxel Optics volume", icon="INFO")
        return
    settings = obj.data.voxel_optics
    layout.label(text=f"{obj.name}: {settings.value_min:.4g} … {settings.value_max:.4g} {settings.units}")
    draw_notes(layout, context, obj)
    draw_pyramid(layout, obj)


def draw_pyramid(layout, obj):
    """An OME-Zarr volume: the level it holds, the chunks read, and Match Level to Camera (adapter.ome_zarr)."""
    lines = ome_zarr.describe(obj)
    if not lines:
        return
    col = layout.column(align=True)
    for n, line in enumerate(lines):
        col.label(text=line, icon="MOD_MULTIRES" if n == 0 else "BLANK1")
    col.operator("voxel_optics.match_pyramid_level", icon="CAMERA_DATA")


def draw_notes(layout, context, obj):
    """What the user must know of the volume's files: the reader's warnings (NaN voxels, no spacing), a grid file
    gone or damaged (with Rebuild Grids where the source is at hand), a source file that is gone."""
    settings = obj.data.voxel_optics
    notes = json.loads(settings.import_warnings_json or "[]")
    problems = grid_files.problems(obj)
    if problems:
        notes.append(grid_files.describe(obj, problems))
    for note in notes:
        box = layout.column(align=True)
        box.alert = True
        for n, line in enumerate(wrapped(note, context)):
            box.label(text=line, icon="ERROR" if n == 0 else "BLANK1")
    if problems and grid_files.source_available(settings.source_path):
        layout.operator("voxel_optics.rebuild_grids", icon="FILE_REFRESH")
    elif not problems and not grid_files.source_available(settings.source_path):
        for n, line in enumerate(wrapped(grid_files.source_gone(obj), context)):
            layout.label(text=line, icon="INFO" if n == 0 else "BLANK1")


def draw_source(layout, context):
    """The volume's facts: its file, grid and values, what the import found; where the scene's steps are."""
    settings = context.volume.voxel_optics
    if not settings.is_voxel_optics:
        layout.label(text="Not imported by Voxel Optics", icon="INFO")
        return
    layout.use_property_split = True
    source = settings.source_path
    col = layout.column(align=True)
    col.label(text=os.path.basename(source) if source and not source.startswith("sample:") else source or "—")
    shape = " × ".join(str(n) for n in settings.grid_shape)
    col.label(text=f"{shape} voxels of {settings.voxel_size:.3g} scene units")
    col.label(text=f"{settings.value_min:.4g} … {settings.value_max:.4g} {settings.units} ({settings.modality})")
    if context.object is not None and context.object.data == context.volume:
        draw_notes(layout, context, context.object)
        draw_pyramid(layout, context.object)
    for n, line in enumerate(
        wrapped("Import, cutting planes and rendering: the 3D View's sidebar (N) › Voxel Optics", context)
    ):
        layout.label(text=line, icon="INFO" if n == 0 else "BLANK1")


def _icon_scale(context, low=6.0, high=12.0):
    """The histogram picture's size in UI units (20 px at scale 1): the panel's width, within low…high."""
    region = getattr(context, "region", None)
    width = region.width if region is not None and region.width > 1 else 300
    ui_scale = getattr(getattr(getattr(context, "preferences", None), "system", None), "ui_scale", 1.0) or 1.0
    return float(min(high, max(low, (width - 50) / (20.0 * ui_scale))))


MAX_LABEL_ROWS = 32
"""A label map shows every row up to this many labels; more scroll in the list."""


class VOXEL_OPTICS_UL_labels(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "visible", text="", icon="HIDE_OFF" if item.visible else "HIDE_ON", emboss=False)
        sub = row.row(align=True)
        sub.ui_units_x = 1.5
        sub.prop(item, "colour", text="")
        row.label(text=str(item.value))
        row.prop(item, "name", text="", emboss=False)
        sub = row.row(align=True)
        sub.ui_units_x = 3.5
        sub.prop(item, "opacity", text="", slider=True)


def draw_labels(layout, context, obj):
    """A label map's Classify panel: one row per label (visible, colour, value, name, opacity), the table file."""
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    layout.label(text=classify.automatic_choice or "Label map", icon="GROUP_VCOL")
    rows = min(max(3, len(classify.labels)), MAX_LABEL_ROWS)  # all shown up to that: a list that scrolls takes
    layout.template_list(  # the mouse wheel from the panel
        "VOXEL_OPTICS_UL_labels", "", classify, "labels", classify, "active_label", rows=rows, maxrows=rows
    )
    row = layout.row(align=True)
    row.operator("voxel_optics.show_all_labels", icon="HIDE_OFF")
    row.operator("voxel_optics.load_label_table", text="Colours File", icon="IMPORT")
    _apply_box(layout, context, settings, "voxel_optics.apply_labels", "Apply Labels")
    layout.prop(settings, "opacity_scale")


def _apply_box(layout, context, settings, operator, label):
    """A box with the rows' Apply button and how edits reach the image: at once in the engine's viewport, else at
    Apply."""
    box = layout.box()
    box.operator(operator, icon="CHECKMARK")
    note = (
        f"Edits show at once in the Voxel Optics viewport; {label} for the other renderers"
        if settings.engine in LIVE_ENGINES
        else f"{label} to see edits"
    )
    for n, line in enumerate(wrapped(note, context)):
        box.label(text=line, icon="INFO" if n == 0 else "BLANK1")


class VOXEL_OPTICS_UL_channels(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "visible", text="", icon="HIDE_OFF" if item.visible else "HIDE_ON", emboss=False)
        sub = row.row(align=True)
        sub.ui_units_x = 6.0  # ("Magenta" whole at the default UI scale)
        sub.prop(item, "colour", text="")
        row.prop(item, "name", text="", emboss=False)


def draw_channels(layout, context, obj):
    """A multichannel volume's Classify panel: one row per channel (visible, colour map, name), the active
    channel's window and opacity below, the blend, Apply Channels."""
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    layout.label(text=classify.automatic_choice or "Channels", icon="NODE_COMPOSITING")
    rows = max(2, len(classify.channels))
    layout.template_list(
        "VOXEL_OPTICS_UL_channels", "", classify, "channels", classify, "active_channel", rows=rows, maxrows=rows
    )
    if 0 <= classify.active_channel < len(classify.channels):
        row_settings = classify.channels[classify.active_channel]
        col = layout.column(align=True)
        col.label(text=f"{row_settings.name}: window and opacity")
        col.prop(row_settings, "low")
        col.prop(row_settings, "high")
        col.prop(row_settings, "opacity", slider=True)
    row = layout.row(align=True)
    row.prop(classify, "channel_blend", expand=True)
    layout.operator("voxel_optics.auto_channel_windows", icon="SEQ_HISTOGRAM")
    _apply_box(layout, context, settings, "voxel_optics.apply_channels", "Apply Channels")
    layout.prop(settings, "opacity_scale")


def draw_classify(layout, context):
    obj = active_volume(context)
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    if settings.label_table_json:  # a label map: its labels, not a transfer function over values
        return draw_labels(layout, context, obj)
    if settings.channels_json:  # a multichannel volume: one row per channel
        return draw_channels(layout, context, obj)
    row = layout.row(align=True)
    row.prop(classify, "preset", text="")
    row.operator("voxel_optics.apply_preset", text="Apply")  # (it applies the panel's settings)
    if classify.preset == "AUTOMATIC" and classify.automatic_rule:  # how the automatic choice was made
        col = layout.column(align=True)
        col.scale_y = 0.8
        for line in wrapped(classify.automatic_rule, context):
            col.label(text=line)
    row = layout.row(align=True)
    row.prop(classify, "use_window", text="Window")
    sub = row.row(align=True)
    sub.active = classify.use_window
    sub.prop(classify, "window_min", text="Min")
    sub.prop(classify, "window_max", text="Max")
    layout.operator("voxel_optics.window_from_data", icon="SEQ_HISTOGRAM")
    box = layout.box()
    icon = None
    try:
        icon = histogram_icon(obj)
    except (ValueError, KeyError, TypeError, AttributeError):
        icon = None
    if not classify.histogram_json:
        box.operator("voxel_optics.compute_histogram", icon="SEQ_HISTOGRAM")
    else:
        if icon:  # 0 where Blender makes no icons (background mode)
            box.template_icon(icon_value=icon, scale=_icon_scale(context))
        else:  # no picture: the same as text (it may be cut off in a narrow panel)
            counts, opacity = sparklines(obj)
            col = box.column(align=True)
            col.label(text=f"Voxels   {counts}")
            col.label(text=f"Opacity {opacity}")
        box.label(text=f"{settings.value_min:.4g} … {settings.value_max:.4g} {settings.units}")
        box.operator("voxel_optics.compute_histogram", text="Recount", icon="FILE_REFRESH")
    box = layout.box()
    box.label(text="Stops")
    if not classify.color_stops or not classify.opacity_stops:
        box.operator("voxel_optics.load_stops", text="Edit Stops", icon="GREASEPENCIL")
    else:
        for kind, prop, active, ul in (
            ("COLOR", "color_stops", "active_color_stop", "VOXEL_OPTICS_UL_color_stops"),
            ("OPACITY", "opacity_stops", "active_opacity_stop", "VOXEL_OPTICS_UL_opacity_stops"),
        ):
            box.label(text="Value → colour" if kind == "COLOR" else "Value → α (opacity)")
            row = box.row()
            rows = max(3, len(getattr(classify, prop)))  # all shown: a list that scrolls takes the wheel from the panel
            row.template_list(ul, "", classify, prop, classify, active, rows=rows, maxrows=rows)
            col = row.column(align=True)
            col.operator("voxel_optics.add_stop", text="", icon="ADD").kind = kind
            col.operator("voxel_optics.remove_stop", text="", icon="REMOVE").kind = kind
        row = box.row(align=True)
        row.operator("voxel_optics.apply_stops", icon="CHECKMARK")
        row.operator("voxel_optics.load_stops", icon="LOOP_BACK")
        for n, line in enumerate(wrapped(_stops_note(settings), context)):
            box.label(text=line, icon="INFO" if n == 0 else "BLANK1")
    draw_boundaries(layout, context, obj)
    draw_label_colours(layout, context, obj)
    box = layout.box()
    box.prop(classify, "tf_file")
    box.prop(classify, "tf_file_name")
    op = box.operator("voxel_optics.load_transfer_function", icon="IMPORT")
    op.filepath, op.name = classify.tf_file, classify.tf_file_name
    op.use_window, op.window_min, op.window_max = classify.use_window, classify.window_min, classify.window_max
    layout.prop(settings, "opacity_scale")


def histogram2d_icon(obj):
    """The icon id of the joint histogram (value × gradient magnitude) with the 2D function drawn over it, as
    :func:`histogram_icon` makes the 1D one (None without a histogram)."""
    classify, settings = obj.data.voxel_optics_classify, obj.data.voxel_optics
    if not classify.histogram2d_json:
        return None

    def draw():
        record = json.loads(classify.histogram2d_json)
        text = settings.transfer_2d_json
        tf2d = core_2d.TransferFunction2D.from_dict(json.loads(text)) if text else None
        counts = np.asarray(record["counts"], float)
        return core_2d.picture(counts, record["value_range"], record["gradient_max"], tf2d, *HISTOGRAM_SIZE)

    contents = (classify.histogram2d_json, settings.transfer_2d_json)
    return _preview_icon(f"2d|{obj.data.name_full}|", contents, draw)


def draw_boundaries(layout, context, obj):
    """The 2D box: the joint histogram (value along, gradient magnitude up: boundaries are its arcs) with the 2D
    function over it, the iso values, Show Boundaries and Clear 2D."""
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    box = layout.box()
    box.label(text="Boundaries: value × gradient (2D)", icon="IPO_EASE_IN_OUT")
    if not classify.histogram2d_json:
        box.operator("voxel_optics.histogram_2d", icon="SEQ_HISTOGRAM")
        return
    icon = None
    try:
        icon = histogram2d_icon(obj)
    except (ValueError, KeyError, TypeError, AttributeError):
        icon = None
    if icon:
        box.template_icon(icon_value=icon, scale=_icon_scale(context))
    record = json.loads(classify.histogram2d_json)
    box.label(text=f"gradient 0 … {record['gradient_max']:.4g} {settings.units} per voxel")
    col = box.column(align=True)
    col.prop(classify, "boundary_count")
    for n in range(classify.boundary_count):
        col.prop(classify, "boundary_values", index=n, text=f"Iso {n + 1}")
    col.prop(classify, "boundary_opacity", slider=True)
    col.prop(classify, "boundary_thickness")
    row = box.row(align=True)
    row.operator("voxel_optics.apply_boundaries", icon="CHECKMARK")
    row.operator("voxel_optics.clear_2d", text="", icon="X")
    note = (
        f"In use: {json.loads(settings.transfer_2d_json)['metadata'].get('rule', '2D')} (the engine and OSL)"
        if settings.transfer_2d_json
        else "Not in use: classified by value alone"
    )
    for n, line in enumerate(wrapped(note, context)):
        box.label(text=line, icon="INFO" if n == 0 else "BLANK1")


def draw_label_colours(layout, context, obj):
    """The Label Colours box: a label map on this volume's voxels colours it (core.labelled), its strength, what
    becomes of the unlabelled voxels; Colour by Labels and ×, and what is in use."""
    from ..adapter import labelled

    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    box = layout.box()
    box.label(text="Label Colours", icon="GROUP_VCOL")
    box.prop(classify, "label_source", text="")
    col = box.column(align=True)
    col.active = classify.label_source is not None
    col.prop(classify, "label_strength", slider=True)
    row = col.row(align=True)
    row.label(text="Unlabelled")
    row.prop(classify, "label_unlabelled", expand=True)
    row = box.row(align=True)
    row.enabled = classify.label_source is not None
    row.operator("voxel_optics.colour_by_labels", icon="CHECKMARK")
    row.operator("voxel_optics.clear_label_colours", text="", icon="X")
    note = labelled.describe(obj) if settings.label_colouring_json else "Not in use: the volume's own colours"
    for n, line in enumerate(wrapped(note[:1].upper() + note[1:], context)):
        box.label(text=line, icon="INFO" if n == 0 else "BLANK1")


def _stops_note(settings):
    """How edits reach the image: live in the engine's viewport (at its measured frame rate), else at Apply Stops."""
    if settings.engine in LIVE_ENGINES:
        rate = viewport_frame_rate()
        speed = f" ({rate:.1f} frames/s in the viewport)" if rate else ""
        return f"Edits show at once in the Voxel Optics viewport{speed}; Apply Stops keeps them for every renderer"
    return f"Apply Stops to see edits ({get_backend(settings.engine).noun} is set up for one function at a time)"


def draw_mode(layout, context):
    obj = active_volume(context)
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    layout.prop(settings, "mode")
    layout.prop(settings, "engine")
    layout.prop(settings, "quality")
    layout.prop(settings, "classification")
    layout.prop(settings, "method")
    if settings.mode == "LIT":
        layout.prop(classify, "phase")
        if classify.phase in ("HENYEY_GREENSTEIN", "SCHLICK", "DRAINE"):  # (the ones with a g)
            layout.prop(classify, "anisotropy")
    layout.operator("voxel_optics.set_mode", text="Apply Mode", icon="SHADING_RENDERED")  # (the settings above)
    current = applied_key(settings.mode, settings.engine, settings.quality, settings.classification, settings.method)
    if settings.applied != current:
        layout.label(text="Apply Mode to use these settings", icon="INFO")
    scene_engine = context.scene.render.engine
    label = bpy.types.UILayout.enum_item_name(context.scene.render, "engine", scene_engine) or scene_engine
    row = layout.row()
    row.alert = compat.engine_name(scene_engine) != ("CYCLES" if settings.engine == "OSL" else settings.engine)
    row.label(text=f"The scene renders with {label}", icon="SCENE")
    if obj.data.is_sequence:
        draw_series(layout, obj.data)


def draw_series(layout, volume):
    """A time series: how its frames play against the scene's (Blender's own sequence settings, which every
    renderer follows: core.sequence)."""
    box = layout.box()
    box.label(text=f"Time Series: {volume.frame_duration} frames", icon="SEQUENCE")
    col = box.column(align=True)
    col.use_property_split, col.use_property_decorate = True, False
    col.prop(volume, "frame_start", text="Starts at Frame")
    col.prop(volume, "frame_offset", text="Offset")
    col.prop(volume, "sequence_mode", text="Past the Ends")


def draw_cut(layout, context):
    scene = context.scene
    row = layout.row(align=True)
    row.operator("voxel_optics.add_cutting_plane", text="Plane", icon="MESH_PLANE").kind = "PLANE"
    row.operator("voxel_optics.add_cutting_plane", text="Crop Box", icon="MESH_CUBE").kind = "BOX"
    for empty in _cutting_planes(scene):
        row = layout.row(align=True)
        row.label(text=empty.name, icon="EMPTY_SINGLE_ARROW" if empty.empty_display_type != "CUBE" else "CUBE")
        if empty.empty_display_type != "CUBE":
            row.prop(empty.voxel_optics_plane, "inverted", text="Flip", toggle=True)
    s = scene.voxel_optics
    box = layout.box()
    box.label(text="Sweep", icon="ANIM")
    col = box.column(align=True)
    col.use_property_split, col.use_property_decorate = True, False
    col.prop(s, "sweep_plane", text="Plane")
    col.prop(s, "sweep_frames", text="Frames")
    col.prop(s, "sweep_start", text="From")
    col.prop(s, "sweep_end", text="To")
    op = box.operator("voxel_optics.add_sweep", icon="KEYFRAME")
    op.frames, op.start, op.end = s.sweep_frames, s.sweep_start, s.sweep_end


def draw_render(layout, context):
    scene = context.scene
    s = scene.voxel_optics
    box = layout.box()
    box.label(text="Camera", icon="CAMERA_DATA")
    col = box.column(align=True)  # one setting a row, label beside it: nothing cut to "Azim…" in a narrow panel
    col.use_property_split, col.use_property_decorate = True, False
    col.prop(s, "camera_azimuth", text="Azimuth")
    col.prop(s, "camera_elevation", text="Elevation")
    col.prop(s, "camera_distance_factor", text="Distance")
    col = box.column()
    col.use_property_split, col.use_property_decorate = True, False
    col.prop(s, "camera_type", text="Type")
    if s.camera_type == "PERSP":
        col.prop(s, "camera_lens")
    op = box.operator("voxel_optics.orbit_camera", icon="ORIENTATION_GIMBAL")
    op.azimuth, op.elevation, op.distance_factor = s.camera_azimuth, s.camera_elevation, s.camera_distance_factor
    op.camera_type, op.lens = s.camera_type, s.camera_lens
    col = box.column(align=True)
    col.use_property_split, col.use_property_decorate = True, False
    col.prop(scene.render, "resolution_x", text="Resolution X")
    col.prop(scene.render, "resolution_y", text="Y")
    col.prop(s, "samples")
    box = layout.box()
    box.label(text="Lights and Background", icon="LIGHT_AREA")
    row = box.row(align=True)
    row.prop(s, "light_rig", text="")
    row.operator("voxel_optics.add_light_rig", text="Set").rig = s.light_rig
    box.prop(s, "transparent")
    row = box.row(align=True)
    row.prop(s, "use_background_color", text="Background")
    sub = row.row()
    sub.active = s.use_background_color
    sub.prop(s, "background_color", text="")
    box = layout.box()
    box.label(text="Overlays", icon="IMAGE_DATA")
    box.prop(s, "legend")
    if s.legend:  # only what applies
        col = box.column(align=True)
        col.use_property_split, col.use_property_decorate = True, False
        col.prop(s, "legend_labels", text="Labels")
        col.prop(s, "legend_position", text="Position")
        col.prop(s, "legend_units")
    box.prop(s, "scale_bar")
    if s.scale_bar:
        col = box.column(align=True)
        col.use_property_split, col.use_property_decorate = True, False
        col.prop(s, "scale_bar_length_mm", text="Length (mm)")
        col.prop(s, "scale_bar_position", text="Position")
    box.prop(s, "font_path")
    box = layout.box()
    box.label(text="Animation", icon="RENDER_ANIMATION")
    box.prop(s, "animation", text="")
    if s.animation == "TURNTABLE":
        row = box.row(align=True)
        row.prop(s, "turntable_frames")
        row.prop(s, "turntable_degrees")
    row = box.row(align=True)
    op = row.operator("voxel_optics.add_turntable", icon="KEYFRAME")
    op.frames, op.degrees = s.turntable_frames, s.turntable_degrees
    row.operator("voxel_optics.clear_animation", icon="X")
    box = layout.box()
    box.label(text="Output", icon="OUTPUT")
    box.prop(s, "output_path", text="")
    box.operator("voxel_optics.render", icon="RENDER_STILL" if s.animation == "STILL" else "RENDER_ANIMATION")
    row = box.row(align=True)
    row.operator("voxel_optics.render", text="Draft").quality = "DRAFT"
    row.operator("voxel_optics.render", text="Final").quality = "FINAL"
    row = box.row(align=True)
    row.operator("voxel_optics.save_spec", icon="EXPORT")
    row.operator("voxel_optics.load_spec", icon="IMPORT")
    box.operator("voxel_optics.render_spec", icon="CONSOLE")


STEPS = (
    ("import", "1  Import", "IMPORT", draw_import, False),
    ("classify", "2  Classify", "COLOR", draw_classify, True),
    ("mode", "3  Mode", "SHADING_RENDERED", draw_mode, True),
    ("cut", "4  Cut", "MOD_BOOLEAN", draw_cut, True),
    ("render", "5  Render", "RENDER_STILL", draw_render, True),
)
VOLUME_STEPS = ("classify", "mode")
"""The steps that belong to one volume: the Properties editor's Volume tab shows these (the others are the scene's)."""


# -- panel classes ---------------------------------------------------------------------------------


class VIEW3D_PT_voxel_optics(bpy.types.Panel):
    bl_label = "Voxel Optics"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Voxel Optics"

    def draw(self, context):
        col = self.layout.column(align=True)
        for line in wrapped("Import → Classify → Mode → Cut → Render", context):  # the sidebar may be narrow
            col.label(text=line)


class DATA_PT_voxel_optics(bpy.types.Panel):
    """The Properties editor's Volume tab: what belongs to this volume (its source, classification and mode); the
    scene's steps (import, cutting planes, camera, render job) stay in the 3D View's sidebar."""

    bl_label = "Voxel Optics"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "data"

    @classmethod
    def poll(cls, context):
        return context.volume is not None

    def draw(self, context):
        draw_source(self.layout, context)


def _step_panel(parent, key, label, icon, draw, needs_volume):
    def poll(cls, context):
        if not (parent is VIEW3D_PT_voxel_optics or context.volume is not None):
            return False
        return not needs_volume or active_volume(context) is not None  # (Import says once what to select)

    def draw_header(self, context):
        self.layout.label(text="", icon=icon)

    def draw_panel(self, context):
        draw(self.layout, context)

    prefix = "VIEW3D_PT" if parent is VIEW3D_PT_voxel_optics else "DATA_PT"
    attributes = {
        "bl_label": label,
        "bl_space_type": parent.bl_space_type,
        "bl_region_type": parent.bl_region_type,
        "bl_parent_id": parent.__name__,
        "poll": classmethod(poll),
        "draw_header": draw_header,
        "draw": draw_panel,
    }
    if parent is VIEW3D_PT_voxel_optics:
        attributes["bl_category"] = parent.bl_category
    else:
        attributes["bl_context"] = parent.bl_context
    if key == "cut":
        attributes["bl_options"] = {"DEFAULT_CLOSED"}
    return type(f"{prefix}_voxel_optics_{key}", (bpy.types.Panel,), attributes)


class OBJECT_PT_voxel_optics_plane(bpy.types.Panel):
    bl_label = "Voxel Optics Cutting Plane"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == "EMPTY"

    def draw(self, context):
        plane = context.object.voxel_optics_plane
        self.layout.prop(plane, "is_cutting_plane")
        self.layout.prop(plane, "inverted")


STEP_PANELS = tuple(_step_panel(VIEW3D_PT_voxel_optics, *step) for step in STEPS) + tuple(
    _step_panel(DATA_PT_voxel_optics, *step) for step in STEPS if step[0] in VOLUME_STEPS
)
_CLASSES = (
    VOXEL_OPTICS_UL_color_stops,
    VOXEL_OPTICS_UL_opacity_stops,
    VOXEL_OPTICS_UL_labels,
    VOXEL_OPTICS_UL_channels,
    VIEW3D_PT_voxel_optics,
    DATA_PT_voxel_optics,
    *STEP_PANELS,
    OBJECT_PT_voxel_optics_plane,
)
_register, _unregister = bpy.utils.register_classes_factory(_CLASSES)


def register():
    import bpy.utils.previews

    _previews["main"] = bpy.utils.previews.new()
    _register()


def unregister():
    _unregister()
    collection = _previews.pop("main", None)
    if collection is not None:
        bpy.utils.previews.remove(collection)
