"""Builds a volume's material for one optical model and sets only the render settings that model needs.

Every model starts from the same classification chain: Volume Info density + the volume's value
offset (= the data's own values) → `VO TF <volume>` (colour, optical thickness per reference length) →
`VO Extinction` (σ per scene unit) → cutting-plane masks. Then, per model (docs/CONVENTIONS.md):

  EMISSION_ABSORPTION  Volume Absorption (black, σ) + Emission (colour, strength σ)
  XRAY                 Volume Absorption (black, σ) in front of a white world: the image is T
  EMISSION             Emission (colour, strength σ) alone: additive, no absorption
  LIT                  Volume Scatter (colour, σ, phase) + Volume Absorption (colour, σ): albedo = colour

MIP, MinIP, average, shaded and isosurface cannot be written as Blender's additive volume
integrals; they need the OSL ray-marcher or the Voxel Optics engine.
"""

import bpy

from .. import compat
from ..core import modes as registry
from . import clip, transfer

NATIVE_MODES = registry.RENDERER_BY_NAME["CYCLES"].modes  # EEVEE's are the same (core/modes.py)
PHASE_FUNCTIONS = registry.BLENDER_PHASES
QUALITY = {
    # Cycles samples and step rate (multiplier of the voxel-size step); EEVEE slices and tile size.
    "DRAFT": {"samples": 16, "step_rate": 2.0, "eevee_slices": 64, "eevee_tile": "8"},
    "STANDARD": {"samples": 64, "step_rate": 1.0, "eevee_slices": 128, "eevee_tile": "4"},
    "FINAL": {"samples": 256, "step_rate": 0.5, "eevee_slices": 256, "eevee_tile": "2"},
}


class ModeError(ValueError):
    """A mode/engine combination or setting that cannot be built."""


def material_name(obj):
    return f"VO {obj.name}"


def _shader(tree, kind, location):
    node = tree.nodes.new(kind)
    node.location = location
    return node


def build_material(
    obj,
    tf,
    mode,
    planes=(),
    engine="CYCLES",
    phase="HENYEY_GREENSTEIN",
    anisotropy=0.0,
    preclassified=False,
    labels=None,
    channels=None,
    labelled=None,
):
    """Create or rebuild the object's material for `mode` on `engine`; `planes` are (empty, kind, inverted).

    preclassified: read σ and c·σ from the grids `vo_extinction` and `vo_emission` (classified per
    voxel, then interpolated) instead of classifying the interpolated value.
    labels: (TF over a label map's indices, number of indicator groups): classify from the indicator grids
    (transfer.build_label_group) instead of ``tf``'s table over the values (whose reference length they share).
    channels: (core.channels.Channels, grid offsets, grid names) of a multichannel volume: every channel's grid
    classified by its own TF and summed (transfer.build_channels_group); ``tf`` is the first channel's.
    labelled: (intensity TF, TF over the label indices, indicator groups, strength, keep of the unlabelled): an
    intensity coloured by another label map's indicator grids (transfer.build_labelled_group, core.labelled).
    """
    if mode not in NATIVE_MODES:
        raise ModeError(
            f"mode {mode!r} needs the OSL ray-marcher or the Voxel Optics engine; "
            f"Cycles and EEVEE volumes offer {', '.join(NATIVE_MODES)}"
        )
    settings = obj.data.voxel_optics
    material = bpy.data.materials.get(material_name(obj)) or bpy.data.materials.new(material_name(obj))
    tree = compat.node_tree(material)
    tree.nodes.clear()
    sigma, colour = (
        _preclassified_chain(tree, settings, planes)
        if preclassified
        else _classification_chain(tree, settings, tf, engine, planes, labels, channels, labelled)
    )
    _optical_model(tree, mode, sigma, colour, phase, anisotropy)
    if obj.data.materials:
        obj.data.materials[0] = material
    else:
        obj.data.materials.append(material)
    return material


def _preclassified_chain(tree, settings, planes):
    """(σ socket, colour socket) read from the pre-classified grids vo_extinction and vo_emission, masked."""
    links = tree.links
    sigma_attr = _shader(tree, "ShaderNodeAttribute", (-700, -150))
    sigma_attr.attribute_name = "vo_extinction"
    emission_attr = _shader(tree, "ShaderNodeAttribute", (-700, 100))
    emission_attr.attribute_name = "vo_emission"
    scale = _shader(tree, "ShaderNodeMath", (-500, -150))
    scale.operation = "MULTIPLY"
    scale.inputs[1].default_value = settings.opacity_scale
    links.new(sigma_attr.outputs["Fac"], scale.inputs[0])
    sigma = clip.apply_masks(tree, scale.outputs[0], planes)
    # colour = (c·σ)/σ where σ > 0: emission strength σ then gives back c·σ, masked like σ
    colour_node = _shader(tree, "ShaderNodeVectorMath", (-300, 100))
    colour_node.operation = "DIVIDE"
    links.new(emission_attr.outputs["Vector"], colour_node.inputs[0])
    guard = _shader(tree, "ShaderNodeMath", (-500, 0))
    guard.operation = "MAXIMUM"
    guard.inputs[1].default_value = 1e-12
    links.new(sigma_attr.outputs["Fac"], guard.inputs[0])
    links.new(guard.outputs[0], colour_node.inputs[1])
    colour = colour_node.outputs["Vector"]
    return sigma, colour


def _classification_chain(tree, settings, tf, engine, planes, labels=None, channels=None, labelled=None):
    """(σ socket, colour socket): the grid's value + offset through the TF group (or a label map's indicator
    group) and VO Extinction, masked."""
    links = tree.links
    info = _shader(tree, "ShaderNodeVolumeInfo", (-900, 0))
    tf_node = _shader(tree, "ShaderNodeGroup", (-700, 0))
    owner = settings.id_data.name
    if channels is not None:
        tf_node.node_tree = transfer.build_channels_group(*channels, engine, owner)
    elif labelled is not None:
        tf_node.node_tree = transfer.build_labelled_group(*labelled, engine, owner)
    elif labels is not None:
        tf_node.node_tree = transfer.build_label_group(*labels, engine, owner)
    else:
        tf_node.node_tree = transfer.build_transfer_group(tf, engine, owner=owner)
    to_data_units = _shader(tree, "ShaderNodeMath", (-800, 0))  # grid value + offset = the data's own value
    to_data_units.operation = "ADD"
    to_data_units.inputs[1].default_value = settings.grid_offset
    links.new(info.outputs["Density"], to_data_units.inputs[0])
    links.new(to_data_units.outputs[0], tf_node.inputs["Value"])
    ext_node = _shader(tree, "ShaderNodeGroup", (-500, -150))
    ext_node.node_tree = transfer.build_extinction_group()
    ext_node.inputs["Reference Length"].default_value = tf.unit_distance_voxels * settings.voxel_size
    ext_node.inputs["Scale"].default_value = settings.opacity_scale
    links.new(tf_node.outputs["Thickness"], ext_node.inputs["Thickness"])
    sigma = clip.apply_masks(tree, ext_node.outputs["Extinction"], planes)
    colour = tf_node.outputs["Color"]
    return sigma, colour


def _optical_model(tree, mode, sigma, colour, phase, anisotropy):
    """The volume shaders of ``mode`` over σ and colour, into a new Material Output."""
    links = tree.links
    output = _shader(tree, "ShaderNodeOutputMaterial", (300, 0))
    if mode in ("EMISSION_ABSORPTION", "XRAY", "LIT"):
        absorb = _shader(tree, "ShaderNodeVolumeAbsorption", (-100, -150))
        links.new(sigma, absorb.inputs["Density"])
        if mode == "LIT":
            links.new(colour, absorb.inputs["Color"])
        else:
            absorb.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    if mode in ("EMISSION_ABSORPTION", "EMISSION"):
        emit = _shader(tree, "ShaderNodeEmission", (-100, 100))
        links.new(colour, emit.inputs["Color"])
        links.new(sigma, emit.inputs["Strength"])
    if mode == "LIT":
        scatter = _shader(tree, "ShaderNodeVolumeScatter", (-100, 100))
        if phase not in PHASE_FUNCTIONS:
            raise ModeError(f"phase function must be one of {', '.join(PHASE_FUNCTIONS)}, found {phase!r}")
        try:
            compat.set_scatter_phase(scatter, phase)
        except ValueError as error:
            raise ModeError(str(error)) from error
        links.new(colour, scatter.inputs["Color"])
        links.new(sigma, scatter.inputs["Density"])
        anisotropy_socket = scatter.inputs.get("Anisotropy")
        if anisotropy_socket is not None and anisotropy_socket.enabled:  # Henyey–Greenstein and Draine have g
            anisotropy_socket.default_value = anisotropy
        emit = scatter
    if mode == "XRAY":
        links.new(absorb.outputs[0], output.inputs["Volume"])
    elif mode == "EMISSION":
        links.new(emit.outputs[0], output.inputs["Volume"])
    else:
        add = _shader(tree, "ShaderNodeAddShader", (100, 0))
        links.new(emit.outputs[0], add.inputs[0])
        links.new(absorb.outputs[0], add.inputs[1])
        links.new(add.outputs[0], output.inputs["Volume"])


def _world(scene, colour):
    world = bpy.data.worlds.get("VO World") or bpy.data.worlds.new("VO World")
    compat.node_tree(world)
    background = world.node_tree.nodes.get("Background")
    if background is None:
        world.node_tree.nodes.clear()
        background = world.node_tree.nodes.new("ShaderNodeBackground")
        out = world.node_tree.nodes.new("ShaderNodeOutputWorld")
        world.node_tree.links.new(background.outputs[0], out.inputs["Surface"])
    background.inputs["Color"].default_value = (*colour, 1.0)
    background.inputs["Strength"].default_value = 1.0
    scene.world = world
    return world


def scene_depth_range(scene, obj, camera_obj):
    """(nearest, farthest) view depth over ``obj`` and every other Voxel Optics volume the scene renders: EEVEE
    draws volumes only inside its one volumetric range (set to one volume's, a second one behind it vanished)."""
    others = [
        ob
        for ob in scene.objects
        if ob.type == "VOLUME" and ob.data.voxel_optics.is_voxel_optics and not ob.hide_render and ob is not obj
    ]
    ranges = [volume_depth_range(ob, camera_obj) for ob in [obj, *others]]
    return min(near for near, _ in ranges), max(far for _, far in ranges)


def volume_depth_range(obj, camera_obj):
    """(nearest, farthest) view depth of the object's bounding box from the camera, clamped in front of it."""
    from mathutils import Vector

    to_camera = camera_obj.matrix_world.inverted()
    depths = [-(to_camera @ Vector(corner)).z for corner in compat.volume_world_corners(obj)]
    near = max(min(depths), camera_obj.data.clip_start)
    far = max(max(depths), near + 1e-6)
    return near, far


def apply_render_settings(scene, obj, mode, engine, quality, eevee_shadows=False):
    """Set exactly the settings `mode` needs on `engine`; returns them as a dict for the render report."""
    q = QUALITY[quality]
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    _world(scene, (1.0, 1.0, 1.0) if mode == "XRAY" else (0.0, 0.0, 0.0))
    if mode == "XRAY":
        scene.render.film_transparent = False  # the white back-light is the picture
    report = {"mode": mode, "engine": engine, "quality": quality, "view_transform": "Standard"}
    if engine == "CYCLES":
        scene.render.engine = "CYCLES"
        cycles = scene.cycles
        cycles.device = "CPU"
        cycles.samples = q["samples"]
        cycles.use_denoising = False
        compat.set_cycles_ray_marching(cycles)
        cycles.volume_step_rate = q["step_rate"]
        cycles.volume_bounces = 4 if mode == "LIT" else 0
        cycles.max_bounces = max(cycles.volume_bounces, 0)
        report.update(
            samples=cycles.samples,
            volume_step_rate=cycles.volume_step_rate,
            volume_bounces=cycles.volume_bounces,
            volume_biased=True,
        )
    elif engine == "EEVEE":
        compat.set_render_engine(scene, "EEVEE")
        eevee = scene.eevee
        eevee.volumetric_samples = q["eevee_slices"]
        eevee.volumetric_tile_size = q["eevee_tile"]
        # EEVEE's volumetric self-shadowing turns dense scans (a head under an MRI preset) into a dark
        # rim with a sun (seen here, Blender 5.0 on Mesa): off unless asked for.
        eevee.use_volumetric_shadows = mode == "LIT" and eevee_shadows
        eevee.use_volume_custom_range = True
        if scene.camera is not None:
            near, far = scene_depth_range(scene, obj, scene.camera)
            eevee.volumetric_start, eevee.volumetric_end = near, far
        report.update(
            volumetric_samples=eevee.volumetric_samples,
            volumetric_tile_size=eevee.volumetric_tile_size,
            volumetric_start=eevee.volumetric_start,
            volumetric_end=eevee.volumetric_end,
            volumetric_shadows=eevee.use_volumetric_shadows,
        )
        note = compat.eevee_volume_note()
        if note:
            report["eevee_note"] = note
    else:
        raise ModeError(f"engine must be CYCLES or EEVEE here, found {engine!r}")
    return report
