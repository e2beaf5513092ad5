"""Property groups: one per concern (a volume's classification and mode, a cutting plane, the scene's render job)."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, PointerProperty, StringProperty

MODE_ITEMS = [
    ("EMISSION_ABSORPTION", "Emission–Absorption", "Standard DVR: emission = colour × extinction, absorption, no scattering"),
    ("XRAY", "X-Ray", "Absorption only against a white back-light, like film"),
    ("EMISSION", "Emission", "Emission only, additive"),
    ("LIT", "Lit", "Emission–absorption plus scattering with a phase function and a light rig"),
    ("MIP", "Maximum Intensity", "Maximum intensity projection"),
    ("MINIP", "Minimum Intensity", "Minimum intensity projection"),
    ("AVERAGE", "Average Intensity", "Average intensity projection"),
    ("SHADED", "Shaded", "Emission–absorption with gradient shading"),
    ("ISOSURFACE", "Isosurface", "First hit of an iso value, gradient shaded"),
]
ENGINE_ITEMS = [
    ("CYCLES", "Cycles", "Cycles' own volume ray marching"),
    ("EEVEE", "EEVEE", "EEVEE's view-aligned volume slicing"),
]
QUALITY_ITEMS = [
    ("DRAFT", "Draft", "Fast preview"),
    ("STANDARD", "Standard", "Balanced"),
    ("FINAL", "Final", "Slow, low error"),
]
CLASSIFICATION_ITEMS = [
    ("POST", "Post-classification", "Interpolate the value, then classify (default)"),
    ("PRE", "Pre-classification", "Classify voxels, then interpolate colour and opacity"),
]


class VolumeSettings(bpy.types.PropertyGroup):
    """What Voxel Optics knows of one Volume datablock: its source, values, classification and mode."""

    is_voxel_optics: BoolProperty(name="Voxel Optics Volume", default=False)
    source_path: StringProperty(name="Source", subtype="FILE_PATH")
    units: StringProperty(name="Units")
    modality: StringProperty(name="Modality")
    value_min: FloatProperty(name="Minimum Value")
    value_max: FloatProperty(name="Maximum Value")
    voxel_size: FloatProperty(name="Voxel Size", description="Mean voxel spacing in scene units", min=0.0, precision=6)
    affine_json: StringProperty(name="Index to Scene Matrix", description="4×4 matrix, JSON")
    transfer_function_json: StringProperty(name="Transfer Function", description="core.transfer.TransferFunction as JSON")
    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="EMISSION_ABSORPTION")
    engine: EnumProperty(name="Engine", items=ENGINE_ITEMS, default="CYCLES")
    quality: EnumProperty(name="Quality", items=QUALITY_ITEMS, default="STANDARD")
    classification: EnumProperty(name="Classification", items=CLASSIFICATION_ITEMS, default="POST")
    density_scale: FloatProperty(
        name="Opacity Scale", description="Multiplies the transfer function's extinction", default=1.0, min=0.0, soft_max=10.0
    )


class PlaneSettings(bpy.types.PropertyGroup):
    """Marks an Empty as a cutting plane: it keeps the side its local +Z points to."""

    is_cutting_plane: BoolProperty(name="Cutting Plane", default=False)
    inverted: BoolProperty(name="Inverted", description="Keep the other side", default=False)


_CLASSES = (VolumeSettings, PlaneSettings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_CLASSES)


def register():
    _register_classes()
    bpy.types.Volume.voxel_optics = PointerProperty(type=VolumeSettings)
    bpy.types.Object.voxel_optics_plane = PointerProperty(type=PlaneSettings)


def unregister():
    del bpy.types.Object.voxel_optics_plane
    del bpy.types.Volume.voxel_optics
    _unregister_classes()
