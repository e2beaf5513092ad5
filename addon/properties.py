"""Property groups: one per concern (a volume's classification and mode, a cutting plane, the scene's render job)."""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)

from .. import compat
from ..core import modes as registry
from ..core import spec as core_spec
from ..core import transfer_presets
from ..core.channels import CHANNEL_COLORS

MODE_ITEMS = registry.enum_items(registry.MODES)  # core/modes.py
ENGINE_ITEMS = registry.enum_items(registry.RENDERERS)
QUALITY_ITEMS = [
    ("DRAFT", "Draft", "Fast preview"),
    ("STANDARD", "Standard", "Balanced"),
    ("FINAL", "Final", "Slow, low error"),
]
CLASSIFICATION_ITEMS = registry.enum_items(registry.CLASSIFICATIONS)
METHOD_ITEMS = registry.enum_items(registry.METHODS)


class VolumeSettings(bpy.types.PropertyGroup):
    """What Voxel Optics knows of one Volume datablock: its source, values, classification and mode."""

    is_voxel_optics: BoolProperty(name="Voxel Optics Volume", default=False)
    source_path: StringProperty(name="Source", subtype="FILE_PATH", options=compat.path_options())
    import_options_json: StringProperty(
        name="Import Options",
        description="The options the volume was imported with (core.spec.InputSpec's "
        "fields but path, JSON; empty for a sample volume): what Save Spec writes into the spec's input",
    )
    pyramid_json: StringProperty(
        name="Pyramid Level",
        description="An OME-Zarr volume: the pyramid level read, why, the region, the chunks read and the cutting "
        "planes whose cut-away chunks were left unread (JSON; adapter/ome_zarr.py); empty for other files",
    )
    import_warnings_json: StringProperty(
        name="Import Warnings",
        description="What the reader found and worked around (NaN or infinite voxels, a missing spacing), JSON list",
    )
    units: StringProperty(name="Units")
    modality: StringProperty(name="Modality")
    value_min: FloatProperty(name="Minimum Value")
    value_max: FloatProperty(name="Maximum Value")
    value_offset: FloatProperty(
        name="Value Offset",
        description="Data value = value-file grid value + offset (the values file stores "
        "values relative to the scan's outside value, so that every renderer reads empty space as 0)",
        precision=4,
    )
    grid_offset: FloatProperty(
        name="Grid Offset",
        description="Data value = grid value + offset, for the file in use (the prepared "
        "grids store values relative to their zero-opacity background)",
        precision=4,
    )
    prepare_report_json: StringProperty(name="Prepared Grids", description="core.prepare's report, JSON")
    voxel_size: FloatProperty(name="Voxel Size", description="Mean voxel spacing in scene units", min=0.0, precision=6)
    values_path: StringProperty(
        name="Values File",
        subtype="FILE_PATH",
        options=compat.path_options(),
        description="The .vdb of the values alone, while a pre-classified one is in use",
    )
    prune_tolerance: FloatProperty(
        name="Prune Tolerance",
        description="The import's prune tolerance (data units), with which its values file is written again",
        min=0.0,
        options={"HIDDEN"},
    )
    affine_json: StringProperty(name="Index to Scene Matrix", description="4×4 matrix, JSON")
    grid_shape: IntVectorProperty(
        name="Grid Shape", size=3, default=(0, 0, 0), description="Voxels along i, j, k of the imported values grid"
    )
    transfer_function_json: StringProperty(
        name="Transfer Function", description="core.transfer.TransferFunction as JSON"
    )
    label_table_json: StringProperty(
        name="Label Table",
        description="A label map's labels (core.labels.LabelTable as JSON); empty for an intensity volume",
    )
    label_colouring_json: StringProperty(
        name="Label Colours",
        description="The label map that colours this intensity volume (adapter.labelled, JSON: source, strength, "
        "unlabelled); empty: its own colours",
    )
    transfer_2d_json: StringProperty(
        name="2D Transfer Function",
        description="Opacity over value × gradient magnitude (core.transfer2d as JSON); empty: the 1D function alone",
    )
    channels_json: StringProperty(
        name="Channels",
        description="A multichannel volume's channels and their grid offsets (adapter.channels); empty for one field",
    )
    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="EMISSION_ABSORPTION")
    engine: EnumProperty(name="Engine", items=ENGINE_ITEMS, default="CYCLES")
    quality: EnumProperty(name="Quality", items=QUALITY_ITEMS, default="STANDARD")
    classification: EnumProperty(name="Classification", items=CLASSIFICATION_ITEMS, default="POST")
    method: EnumProperty(
        name="Method",
        items=METHOD_ITEMS,
        default="AUTO",
        description="How the renderer goes through the grid (Automatic: ray casting, EEVEE's froxel volumes; the "
        "Voxel Optics engine also renders by shear-warp and splatting)",
    )
    applied: StringProperty(
        name="Applied",
        description="mode|engine|quality|classification[|method] as Apply Mode last set them",
        options={"HIDDEN"},
    )
    jitter: BoolProperty(
        name="Jitter", description="Random start per pixel against wood-grain (OSL, engine)", default=True
    )
    use_iso_value: BoolProperty(name="Set Iso Value", description="Else the middle of the TF's range", default=False)
    iso_value: FloatProperty(name="Iso Value", description="Data value of the isosurface")
    opacity_scale: FloatProperty(
        name="Opacity Scale",
        description="Multiplies the transfer function's extinction",
        default=1.0,
        min=0.0,
        soft_max=10.0,
    )


class PlaneSettings(bpy.types.PropertyGroup):
    """Marks an Empty as a cutting plane: it keeps the side its local +Z points to."""

    is_cutting_plane: BoolProperty(name="Cutting Plane", default=False)
    inverted: BoolProperty(name="Inverted", description="Keep the other side", default=False)


# -- classification, presentation and batch (operators/classify.py, presentation.py, render.py) ------------

_ACRONYMS = {"ct": "CT", "mri": "MRI", "t1": "T1", "xray": "X-Ray"}


def preset_label(name):
    """'ct_bone' → 'CT Bone', 'mri_t1_head' → 'MRI T1 Head', 'xray' → 'X-Ray': a preset's name as the UI shows it."""
    return " ".join(_ACRONYMS.get(word, word.title()) for word in name.split("_"))


PRESET_ITEMS = [
    (name, preset_label(name), transfer_presets.preset(name).metadata["description"], number)
    for number, name in enumerate(transfer_presets.PRESETS)
]
"""The presets, numbered (a saved file stores the number: new presets go at the end of core's list)."""
AUTOMATIC, CUSTOM = "AUTOMATIC", "CUSTOM"
TF_CHOICE_ITEMS = [
    (AUTOMATIC, "Automatic", "What the import chose for the data's modality from its values", 1000),
    (CUSTOM, "Custom", "Edited stops, a transfer-function file or a spec's own control points", 1001),
    *PRESET_ITEMS,
]
"""What the Classify menu can name: the import's automatic choice, a custom function, or a preset."""
_CHOICE_ITEMS = {}


def _tf_choice_items(self, context):
    """TF_CHOICE_ITEMS with the automatic entry naming what the import chose (``automatic_choice``)."""
    label = f"Automatic: {self.automatic_choice}" if self.automatic_choice else "Automatic"
    if label not in _CHOICE_ITEMS:  # Blender keeps no reference to the strings of dynamic items: keep them here
        if len(_CHOICE_ITEMS) > 256:
            _CHOICE_ITEMS.clear()
        _CHOICE_ITEMS[label] = [(AUTOMATIC, label, *TF_CHOICE_ITEMS[0][2:]), *TF_CHOICE_ITEMS[1:]]
    return _CHOICE_ITEMS[label]


PHASE_ITEMS = [
    (p, p.replace("_", " ").title(), "Lit mode in " + ", ".join(r.label for r in registry.RENDERERS if p in r.phases))
    for p in core_spec.PHASE_FUNCTIONS
]
LIGHT_RIG_ITEMS = [
    ("NONE", "None", "No lights (emission–absorption, X-ray and emission need none)"),
    ("KEY", "Key", "One area light above and to the right of the camera"),
    ("THREE_POINT", "Key, Fill, Back", "Key, a weaker fill on the other side, and a back light behind the volume"),
]
ANIMATION_ITEMS = [
    ("STILL", "Still", "One image of the current frame"),
    ("TURNTABLE", "Turntable", "The camera turns about the volume's vertical axis, one view per frame"),
    ("SWEEP", "Plane Sweep", "A cutting plane moves through the volume, one position per frame"),
    ("FRAMES", "Frame Range", "The scene's frame range as it is (a 4D series, your own animation)"),
]
CAMERA_TYPE_ITEMS = [("PERSP", "Perspective", ""), ("ORTHO", "Orthographic", "")]
LEGEND_POSITION_ITEMS = [(p, p.title(), "") for p in core_spec.LEGEND_POSITIONS]
CORNER_ITEMS = [(p, p.replace("_", " ").title(), "") for p in core_spec.CORNERS]


def _stop_edited(self, context):
    """A stop changed: the Voxel Optics engine's viewport follows at once (adapter.classification.follow_stops);
    the other renderers at Apply Stops."""
    from ..adapter.classification import follow_stops

    volume = self.id_data
    obj = next((o for o in context.scene.objects if o.data == volume), None) if context.scene else None
    if obj is not None:
        follow_stops(obj)


class ColorStop(bpy.types.PropertyGroup):
    """One colour control point of the active volume's transfer function (linear RGB)."""

    value: FloatProperty(
        name="Value", description="Data value, in the volume's units", precision=4, update=_stop_edited
    )
    color: FloatVectorProperty(
        name="Colour", subtype="COLOR", size=3, min=0.0, max=1.0, default=(1.0, 1.0, 1.0), update=_stop_edited
    )


class OpacityStop(bpy.types.PropertyGroup):
    """One opacity control point of the active volume's transfer function (α per reference length)."""

    value: FloatProperty(
        name="Value", description="Data value, in the volume's units", precision=4, update=_stop_edited
    )
    alpha: FloatProperty(name="Opacity", min=0.0, max=1.0, default=0.5, update=_stop_edited)


def _label_edited(self, context):
    """A label row changed: the volume's table follows (adapter.labels.store_rows), and the engine's viewport."""
    from ..adapter import labels

    volume = self.id_data
    obj = next((o for o in context.scene.objects if o.data == volume), None) if context.scene else None
    if obj is not None:
        labels.store_rows(obj)


class LabelRow(bpy.types.PropertyGroup):
    """One label of a label map (core.labels.Label): its name, colour, opacity and visibility."""

    value: IntProperty(name="Value", description="The label's value in the volume")
    name: StringProperty(name="Name", update=_label_edited)
    colour: FloatVectorProperty(
        name="Colour", subtype="COLOR", size=3, min=0.0, max=1.0, default=(1.0, 1.0, 1.0), update=_label_edited
    )
    opacity: FloatProperty(
        name="Opacity", description="α per reference length", min=0.0, max=1.0, default=0.8, update=_label_edited
    )
    visible: BoolProperty(name="Visible", default=True, update=_label_edited)


def _channel_edited(self, context):
    """A channel row (or the blend) changed: the volume's channels follow (adapter.channels.store_rows)."""
    from ..adapter import channels

    volume = self.id_data
    obj = next((o for o in context.scene.objects if o.data == volume), None) if context.scene else None
    if obj is not None:
        channels.store_rows(obj)


CHANNEL_COLOR_ITEMS = [(name, name.title(), f"A ramp from black to {name.lower()}") for name in CHANNEL_COLORS]
CHANNEL_BLEND_ITEMS = [
    ("ADDITIVE", "Additive", "One medium: the channels' extinctions and emissions add (each dims the others)"),
    ("INDEPENDENT", "Independent", "Each channel drawn as if alone, the images added (no channel hides another)"),
]


class ChannelRow(bpy.types.PropertyGroup):
    """One channel of a multichannel volume (core.channels): its colour map, window, opacity and visibility."""

    name: StringProperty(name="Name", update=_channel_edited)
    visible: BoolProperty(name="Visible", default=True, update=_channel_edited)
    colour: EnumProperty(name="Colour", items=CHANNEL_COLOR_ITEMS, default="GREEN", update=_channel_edited)
    low: FloatProperty(name="Low", description="Black and clear at this value", precision=4, update=_channel_edited)
    high: FloatProperty(
        name="High",
        description="Full colour and opacity at this value",
        default=1.0,
        precision=4,
        update=_channel_edited,
    )
    opacity: FloatProperty(
        name="Opacity",
        description="α per reference length at High",
        min=0.0,
        max=1.0,
        default=0.5,
        update=_channel_edited,
    )


def _is_label_map(self, obj):
    """A label map volume other than the one whose settings these are (the Classify panel's Colour by Labels)."""
    return (
        obj.type == "VOLUME"
        and obj.data != self.id_data
        and obj.data.voxel_optics.is_voxel_optics
        and bool(obj.data.voxel_optics.label_table_json)
    )


UNLABELLED_ITEMS = [
    ("SHOW", "Show", "Voxels no label claims keep the volume's own colours"),
    ("HIDE", "Hide", "Only the labelled voxels are drawn"),
]


class ClassifySettings(bpy.types.PropertyGroup):
    """Editing state of a volume's transfer function: preset and window, editable stops, histogram, LIT phase."""

    preset: EnumProperty(
        name="Transfer Function",
        description="The transfer function in use (Apply re-applies the one chosen here)",
        items=_tf_choice_items,
        default=1000,
    )
    automatic_choice: StringProperty(
        name="Automatic Choice", description="The preset and window the import chose for the data's modality"
    )
    automatic_rule: StringProperty(
        name="Automatic Rule", description="How the automatic choice was made, with the numbers it chose"
    )
    use_window: BoolProperty(
        name="Window",
        description="Map the preset onto Minimum…Maximum (off: automatic, as a spec with no window)",
        default=False,
    )
    window_min: FloatProperty(name="Minimum", precision=4)
    window_max: FloatProperty(name="Maximum", default=1.0, precision=4)
    color_stops: CollectionProperty(type=ColorStop)
    opacity_stops: CollectionProperty(type=OpacityStop)
    active_color_stop: IntProperty(name="Active Colour Stop", default=0)
    active_opacity_stop: IntProperty(name="Active Opacity Stop", default=0)
    tf_file: StringProperty(
        name="File",
        description="3D Slicer .xml/.vp, ParaView .json or .lut",
        subtype="FILE_PATH",
        options=compat.path_options(),
    )
    tf_file_name: StringProperty(name="Name", description="Preset or colour map in the file (empty: the first)")
    histogram_json: StringProperty(name="Histogram", description="core.overlay.histogram() as JSON")
    phase: EnumProperty(name="Phase Function", items=PHASE_ITEMS, default="HENYEY_GREENSTEIN")
    anisotropy: FloatProperty(name="Anisotropy", default=0.0, min=-1.0, max=1.0)
    labels: CollectionProperty(type=LabelRow)
    active_label: IntProperty(name="Active Label", default=0)
    histogram2d_json: StringProperty(name="2D Histogram", description="Counts over value × gradient magnitude")
    boundary_count: IntProperty(name="Boundaries", description="How many iso values", default=1, min=1, max=3)
    boundary_values: FloatVectorProperty(
        name="Iso Values", description="The values whose surfaces the 2D function shows", size=3, precision=4
    )
    boundary_opacity: FloatProperty(
        name="Opacity", description="α per reference length on the surfaces", min=0.0, max=1.0, default=0.6
    )
    boundary_thickness: FloatProperty(
        name="Thickness", description="Voxels each side of a surface (Levoy's r)", min=0.1, max=16.0, default=1.5
    )
    channels: CollectionProperty(type=ChannelRow)
    active_channel: IntProperty(name="Active Channel", default=0)
    channel_blend: EnumProperty(name="Blend", items=CHANNEL_BLEND_ITEMS, default="ADDITIVE", update=_channel_edited)
    label_source: PointerProperty(
        name="Label Map",
        type=bpy.types.Object,
        poll=_is_label_map,
        description="A label map on this volume's voxels whose labels colour it (the intensity keeps the opacity)",
    )
    label_strength: FloatProperty(
        name="Strength",
        description="1: the labels' colours alone; 0: the volume's own (the labels still cut hidden regions away)",
        min=0.0,
        max=1.0,
        default=1.0,
    )
    label_unlabelled: EnumProperty(name="Unlabelled", items=UNLABELLED_ITEMS, default="SHOW")


def _is_cutting_plane(self, obj):
    return obj.type == "EMPTY" and obj.voxel_optics_plane.is_cutting_plane


class SceneSettings(bpy.types.PropertyGroup):
    """The scene's render job: camera orbit, lights, background, overlays, animation and output (a RenderSpec's
    rest)."""

    output_path: StringProperty(
        name="Output",
        subtype="FILE_PATH",
        options=compat.path_options(),
        default="//voxel_optics/render.png",
        description="Image file (.png, .exr, .tif, .jpg); '#' marks the frame number",
    )
    samples: IntProperty(name="Samples", description="Render samples (0: the quality's)", default=0, min=0)
    camera_azimuth: FloatProperty(name="Azimuth", default=30.0, description="0°: from −Y (front), 90°: from +X")
    camera_elevation: FloatProperty(name="Elevation", default=20.0, min=-90.0, max=90.0)
    camera_distance_factor: FloatProperty(
        name="Distance", default=1.15, min=0.01, soft_max=5.0, description="1: the bounding sphere just fills the view"
    )
    camera_type: EnumProperty(name="Projection", items=CAMERA_TYPE_ITEMS, default="PERSP")
    camera_lens: FloatProperty(name="Focal Length", default=50.0, min=1.0, max=5000.0, subtype="DISTANCE_CAMERA")
    camera_orbit_json: StringProperty(
        name="Orbit Camera Matrix",
        options={"HIDDEN"},
        description="The camera matrix Orbit Camera made (a spec keeps the orbit while the camera has not moved since)",
    )
    light_rig: EnumProperty(name="Light Rig", items=LIGHT_RIG_ITEMS, default="NONE")
    transparent: BoolProperty(name="Transparent", description="Transparent background (film alpha)", default=False)
    use_background_color: BoolProperty(
        name="Background Colour", default=False, description="Off: the mode's own (black; white behind an X-ray)"
    )
    background_color: FloatVectorProperty(
        name="Colour", subtype="COLOR", size=3, min=0.0, max=1.0, default=(0.0, 0.0, 0.0)
    )
    legend: BoolProperty(name="Legend", description="Draw a colour bar of the transfer function into the image")
    legend_labels: IntProperty(name="Labels", default=5, min=2, max=20)
    legend_position: EnumProperty(name="Position", items=LEGEND_POSITION_ITEMS, default="RIGHT")
    legend_units: StringProperty(name="Units", description="Empty: the volume's units")
    scale_bar: BoolProperty(name="Scale Bar", description="Draw a scale bar into the image")
    scale_bar_length_mm: FloatProperty(name="Length (mm)", default=0.0, min=0.0, description="0: automatic")
    scale_bar_position: EnumProperty(name="Corner", items=CORNER_ITEMS, default="BOTTOM_LEFT")
    font_path: StringProperty(
        name="Font", subtype="FILE_PATH", options=compat.path_options(), description="Empty: Blender's Inter"
    )
    animation: EnumProperty(name="Animation", items=ANIMATION_ITEMS, default="STILL")
    turntable_frames: IntProperty(name="Frames", default=36, min=1, max=core_spec.MAX_FRAMES)
    turntable_degrees: FloatProperty(name="Degrees", default=360.0)
    sweep_plane: PointerProperty(name="Plane", type=bpy.types.Object, poll=_is_cutting_plane)
    sweep_frames: IntProperty(name="Frames", default=24, min=1, max=core_spec.MAX_FRAMES)
    sweep_start: FloatProperty(
        name="From",
        default=0.0,
        min=-1.0,
        max=2.0,
        description="Fraction of the volume's extent along the plane's normal",
    )
    sweep_end: FloatProperty(name="To", default=1.0, min=-1.0, max=2.0)
    spec_path: StringProperty(
        name="Spec", subtype="FILE_PATH", options=compat.path_options(), description="The last spec loaded or saved"
    )


_CLASSES = (
    VolumeSettings,
    PlaneSettings,
    ColorStop,
    OpacityStop,
    LabelRow,
    ChannelRow,
    ClassifySettings,
    SceneSettings,
)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_CLASSES)


def register():
    _register_classes()
    bpy.types.Volume.voxel_optics = PointerProperty(type=VolumeSettings)
    bpy.types.Object.voxel_optics_plane = PointerProperty(type=PlaneSettings)
    bpy.types.Volume.voxel_optics_classify = PointerProperty(type=ClassifySettings)
    bpy.types.Scene.voxel_optics = PointerProperty(type=SceneSettings)


def unregister():
    del bpy.types.Scene.voxel_optics
    del bpy.types.Volume.voxel_optics_classify
    del bpy.types.Object.voxel_optics_plane
    del bpy.types.Volume.voxel_optics
    _unregister_classes()
