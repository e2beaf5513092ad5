"""Builds the Cycles OSL ray-marcher for a Voxel Optics volume: atlases in the cache, a box mesh, its material,
render settings.

Blender's volume integrators only add light along a ray; MIP, MinIP, average, isosurface,
gradient shading and pre-integrated classification need a shader that marches the ray itself.
``build_osl_material`` gives a Volume object such a shader: a box mesh over the volume's cell box
(object space = index space, a child of the Volume, named ``VO OSL box <name>``) whose surface
material is nodes/osl/voxel_optics_march.osl in a Script node, reading the grid and the
transfer-function tables from EXR files that core.atlas writes into the cache folder. The
Volume itself is hidden from render while the box stands in for it.

Files are named by a digest of what they hold, so rebuilding after a TF edit rewrites only the
TF's LUT and tables (and, for full pre-integration, the full table); the value atlas, the
macrocells and the Ψ table stay.

Units: ``step_voxels`` is the step in voxels (× the volume's ``voxel_size`` scene units), like
core.reference; the TF's opacity is per its reference length ``unit_distance_voxels`` × voxel_size.
Cutting planes are in scene space (docs/CONVENTIONS.md). OSL runs on the CPU (and OptiX):
``osl_supported`` says whether the scene's device can run it.
"""

import hashlib
import inspect
import json
import os

import bpy
import numpy as np
from mathutils import Matrix, Vector

from .. import compat
from ..core import atlas, atomic, geometry, modes, preintegrate, reference
from ..core.composite import ShadingParams
from ..core.transfer2d import is_2d

SHADER_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "osl", "voxel_optics_march.osl")
SHADER_TEXT = "voxel_optics_march.osl"
MODES = modes.codes("OSL")
"""Optical models of the OSL ray-marcher and the shader's Mode code for each (core/modes.py; the shader's
MODE_* and CLASSIFY_* defines are written from the same registry by :func:`shader_text`)."""
CLASSIFICATIONS = {name: modes.classification(name).code for name in modes.RENDERER_BY_NAME["OSL"].classifications}
"""'POST': classify the midpoint value; 'PREINTEGRATED': full table (core.reference's 'PREINTEGRATED');
'PARTIAL': Moreland–Angel with the TF-independent Ψ table (colour and extinction linear per segment)."""
MAX_PLANES = 8
MAX_OSL_CHANNELS = 4
"""Channels of a multichannel volume the shader marches together (its Channel1…3 slots beside the value grid)."""
DEFAULT_MACROCELL_VOXELS = 8
MAX_SAMPLES = 4
BOX_MARGIN_VOXELS = 1e-3
"""The box mesh overhangs the cell box by this much, so Cycles hits every ray the shader's exact box test keeps."""


class OSLBuildError(ValueError):
    """A mode, classification or setting the OSL ray-marcher cannot build."""


def box_name(name):
    """Name of the box object (and its mesh) standing in for the volume called ``name``."""
    return f"VO OSL box {name}"


def material_name(name):
    return f"VO OSL {name}"


# -- device support -------------------------------------------------------------------------------


def osl_supported(scene):
    """(True, message) when the scene's render device can run the OSL ray-marcher, else (False, what to change)."""
    if not compat.cycles_has_osl():
        return False, (
            f"this Blender ({bpy.app.version_string}) was built without OSL in Cycles (a distribution "
            "build): the OSL ray-marcher cannot run here; the Voxel Optics engine renders the same modes"
        )
    if scene.render.engine != "CYCLES":
        return False, f"the OSL ray-marcher needs Cycles; the render engine is {scene.render.engine}"
    if scene.cycles.device == "CPU":
        return True, "OSL runs on the CPU"
    addon = bpy.context.preferences.addons.get("cycles")
    backend = addon.preferences.compute_device_type if addon is not None else "NONE"
    if backend == "OPTIX":
        return True, "OSL runs on OptiX (Voxel Optics' atlases are tested on the CPU)"
    return False, (
        f"OSL runs on the CPU and OptiX only; this scene renders on the GPU with {backend}: "
        "set Render Properties ▸ Device to CPU (apply_osl_render_settings does)"
    )


def apply_osl_render_settings(scene, samples=MAX_SAMPLES, pixel_centres=False):
    """Cycles on the CPU with OSL, ``samples`` (1–4) samples, no denoising, Standard view; returns the settings.

    The ray-marcher is deterministic per ray, so a few samples only anti-alias (and average the
    jittered start). ``pixel_centres`` sets Cycles' narrowest pixel filter (a 0.01-pixel box: the
    first sample lands about 5e-4 pixel from the centre) so rays pass through pixel centres as
    core.reference's do, for comparisons. The world is left as it is (XRAY needs a white one, the
    other models show it as the background B).
    """
    samples = int(samples)
    if not 1 <= samples <= MAX_SAMPLES:
        raise OSLBuildError(f"the OSL ray-marcher renders 1 to {MAX_SAMPLES} samples, found {samples}")
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = "CPU"
    if not cycles.shading_system:
        scene[_OSL_SWITCHED_ON] = True  # (release_osl_shading switches it off again)
    cycles.shading_system = True
    cycles.samples = samples
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    cycles.transparent_max_bounces = max(cycles.transparent_max_bounces, 8)
    # Cycles' Russian roulette ends a path that passes a transparent surface by chance past its minimum bounces
    # (0 by default), and brightens the ones it keeps: through two boxes a 1-sample image was black or too bright
    # in 8 % of its pixels. The boxes' transparency is the volume's transmittance, exact: no roulette on it.
    cycles.min_transparent_bounces = cycles.transparent_max_bounces
    if pixel_centres:
        cycles.pixel_filter_type = "BOX"
        cycles.filter_width = 0.01
    view = scene.view_settings
    view.view_transform = "Standard"
    view.look = "None"
    view.exposure = 0.0
    view.gamma = 1.0
    return {
        "engine": "CYCLES",
        "device": "CPU",
        "shading_system": "OSL",
        "samples": samples,
        "denoising": False,
        "view_transform": "Standard",
        "transparent_max_bounces": cycles.transparent_max_bounces,
        "min_transparent_bounces": cycles.min_transparent_bounces,
        "pixel_filter": f"{cycles.pixel_filter_type} {cycles.filter_width:g} px",
    }


# -- planes ---------------------------------------------------------------------------------------


def scene_planes(planes):
    """Cutting planes as scene-space (point, unit normal) pairs, each keeping dot(x − point, normal) ≥ 0.

    Accepts (point, normal[, inverted]) tuples and dicts {"point", "normal"[, "inverted"]}, as
    core.reference does, and the (empty, kind, inverted) triples of the scene's Empties: a
    'PLANE' Empty keeps its local +Z side, a 'BOX' Empty keeps the inside of its local cube
    |x|, |y|, |z| ≤ 1 (six planes), as nodes/clip.py masks them.
    """
    found = []
    try:
        for plane in planes:
            if not isinstance(plane, dict) and isinstance(plane[0], bpy.types.Object):
                found.extend(_empty_planes(*plane))
            else:
                found.append(geometry.plane_point_normal(plane))
    except ValueError as error:  # a zero normal: an Empty scaled to nothing
        raise OSLBuildError(str(error)) from None
    if len(found) > MAX_PLANES:
        raise OSLBuildError(f"the OSL ray-marcher takes at most {MAX_PLANES} cutting planes, found {len(found)}")
    return found


def _empty_planes(empty, kind, inverted):
    """A 'PLANE' Empty: its local +Z side (or the other with ``inverted``); a 'BOX' Empty: the six planes of
    its local cube |x|, |y|, |z| ≤ 1, inside kept."""
    matrix = np.array(empty.matrix_world, dtype=np.float64)
    to_normal = np.linalg.inv(matrix[:3, :3]).T
    if kind == "BOX":
        faces = []
        for axis in range(3):
            for sign in (1.0, -1.0):
                local = np.zeros(3)
                local[axis] = sign
                faces.append(
                    (matrix[:3, :3] @ local + matrix[:3, 3], -geometry.unit_vector(to_normal @ local, "box face"))
                )
        return faces
    return [geometry.plane_point_normal((matrix[:3, 3], to_normal @ np.array([0.0, 0.0, 1.0]), inverted))]


# -- files ----------------------------------------------------------------------------------------


def _digest(*parts):
    """16 hex digits naming a cache file: buffers are hashed as they are, anything else as JSON."""
    h = hashlib.blake2b(digest_size=8)
    for part in parts:
        h.update(part if isinstance(part, memoryview) else json.dumps(part, sort_keys=True, default=float).encode())
    return h.hexdigest()


def _safe(name):
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)[:40] or "volume"


def _finite_range(data):
    finite = data[np.isfinite(data)] if data.dtype.kind == "f" else data
    return (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)


def _cached(cache_dir, stem, kind, key, write):
    """The image ``<stem>-<kind>-<key>.exr`` in ``cache_dir`` (its info beside it as JSON), ``write(path)`` making
    it when it is not there whole."""
    path = os.path.join(cache_dir, f"{stem}-{kind}-{key}.exr")
    info_path = path + ".json"
    if os.path.exists(info_path):
        with open(info_path) as handle:
            stored = json.load(handle)
        if os.path.exists(stored.get("path", "")):  # the .exr, or the .tif written without OpenImageIO
            return (atlas.AtlasInfo if "tiles_x" in stored else atlas.TableInfo)(**stored)
    info = write(path)
    atomic.write_text(info_path, json.dumps(info.to_dict()))
    return info


def write_tables(
    data, tf, voxel_size, step, cache_dir, stem, classification="POST", macrocell=DEFAULT_MACROCELL_VOXELS, half=False
):
    """Write (or find in ``cache_dir``) every image the shader reads; returns {name: AtlasInfo/TableInfo/value}.

    Keys: values, macrocells, macrocell_size, lut, emptiness, data_range, and for
    classification 'PREINTEGRATED' full and nodes (and an emptiness table of the TF as pre-integration
    samples it), for 'PREINTEGRATED'/'PARTIAL' psi.
    """
    data = np.asarray(data)
    data_key = _digest(data.shape, str(data.dtype), memoryview(np.ascontiguousarray(data)).cast("B"))
    tf_key = _digest(tf.to_dict())
    data_range = _finite_range(data)

    def cached(kind, key, write):
        return _cached(cache_dir, stem, kind, key, write)

    tables = {"data_range": data_range, "macrocell_size": int(macrocell)}
    tables["values"] = cached(
        "values", _digest(data_key, half, "void-sentinel"), lambda path: atlas.write_atlas(data, path, half=half)
    )
    tables["macrocells"] = cached(
        "macrocells", _digest(data_key, macrocell), lambda path: atlas.write_macrocell_atlas(data, path, macrocell)[0]
    )
    if is_2d(tf):  # a 2D transfer function: its thickness table; the LUT and emptiness of its envelope
        tables["thickness_2d"] = cached("thickness2d", tf_key, lambda path: atlas.write_thickness_2d(tf, path))
        tf = tf.envelope()
    tables["lut"] = cached("lut", tf_key, lambda path: atlas.write_lut(tf, path))
    if classification == "PREINTEGRATED":
        # one sampling of the TF for everything pre-integration reads: table, nodes and emptiness
        nodes = preintegrate.sampled_tf(tf, voxel_size, data_range, atlas.FULL_TABLE_SIZE)
        nodes_key = _digest(tf_key, voxel_size, data_range)
        tables["emptiness"] = cached(
            "preintegration-emptiness",
            nodes_key,
            lambda path: atlas.write_emptiness_table(tf, path, nodes=nodes),
        )
        tables["full"] = cached(
            "full", _digest(nodes_key, step), lambda path: atlas.write_full_table(nodes, path, step)
        )
        tables["nodes"] = cached("nodes", nodes_key, lambda path: atlas.write_preintegration_nodes(nodes, path))
    else:
        tables["emptiness"] = cached("emptiness", tf_key, lambda path: atlas.write_emptiness_table(tf, path))
    if classification in ("PREINTEGRATED", "PARTIAL"):
        tables["psi"] = cached("psi", atlas.PSI_TABLE_SIZE, lambda path: atlas.write_psi_table(path))
    return tables


# -- shader parameters ----------------------------------------------------------------------------


def termination_depth(early_termination, mode=None):
    """The shader's TerminationDepth: core.reference.termination_depth, 1e30 (never) for None or False."""
    try:
        depth = reference.termination_depth(early_termination, mode)
    except ValueError as error:
        raise OSLBuildError(str(error)) from error
    return 1e30 if depth is None else depth


def table_parameters(tables):
    """The shader inputs that name the images :func:`write_tables` wrote (and their sizes): what a new frame of a
    time series changes (:func:`update_osl_values`)."""
    values, cells, lut, emptiness = tables["values"], tables["macrocells"], tables["lut"], tables["emptiness"]
    params = {
        "ValueAtlas": values.path,
        "GridX": values.nx,
        "GridY": values.ny,
        "GridZ": values.nz,
        "AtlasTilesX": values.tiles_x,
        "AtlasBorder": values.border,
        "AtlasWidth": float(values.width),
        "AtlasHeight": float(values.height),
        "ValueOffset": values.value_offset,
        "ValueScale": values.value_scale,
        "ValueVoidBelow": values.void_below,
        "TransferLUT": lut.path,
        "LUTSize": lut.size,
        "LUTLow": lut.low,
        "LUTHigh": lut.high,
        "MacrocellAtlas": cells.path,
        "MacrocellSize": tables["macrocell_size"],
        "MacrocellsX": cells.nx,
        "MacrocellsY": cells.ny,
        "MacrocellsZ": cells.nz,
        "MacrocellTilesX": cells.tiles_x,
        "MacrocellAtlasWidth": float(cells.width),
        "MacrocellAtlasHeight": float(cells.height),
        "EmptinessTable": emptiness.path,
        "EmptinessLow": emptiness.low,
        "EmptinessHigh": emptiness.high,
        "EmptinessBins": emptiness.size,
    }
    if "full" in tables:
        full = tables["full"]
        params.update(
            {
                "FullTable": full.path,
                "FullTableSize": full.size,
                "TableLow": full.low,
                "TableHigh": full.high,
                "PreintegrationNodes": tables["nodes"].path,
            }
        )
    if "psi" in tables:
        params.update({"PsiTable": tables["psi"].path, "PsiTableSize": tables["psi"].size})
    if "thickness_2d" in tables:
        thickness = tables["thickness_2d"]
        params.update({"TF2D": 1, "Thickness2DTable": thickness.path, "Thickness2DValues": thickness.size})
        params.update({"Thickness2DLow": thickness.low, "Thickness2DHigh": thickness.high})
    return params


def channel_parameters(channel_tables, voxel_size, independent=False):
    """The shader inputs of a multichannel volume's slots 1…3: ``channel_tables`` [(atlas, lut, tf)] of the visible
    channels after the first (which the value grid's inputs hold); ``independent``: each channel drawn alone
    (Independent emission–absorption, core.channels)."""
    if len(channel_tables) + 1 > MAX_OSL_CHANNELS:
        raise OSLBuildError(
            f"the OSL ray-marcher marches at most {MAX_OSL_CHANNELS} channels together; found "
            f"{len(channel_tables) + 1} shown (hide some, or render with the Voxel Optics engine)"
        )
    params = {"Channels": 1 + len(channel_tables), "ChannelsIndependent": int(bool(independent))}
    for slot, (values, lut, tf) in enumerate(channel_tables, start=1):
        params.update(
            {
                f"Channel{slot}Atlas": values.path,
                f"Channel{slot}Offset": values.value_offset,
                f"Channel{slot}Scale": values.value_scale,
                f"Channel{slot}VoidBelow": values.void_below,
                f"Channel{slot}LUT": lut.path,
                f"Channel{slot}LUTSize": lut.size,
                f"Channel{slot}LUTLow": lut.low,
                f"Channel{slot}LUTHigh": lut.high,
                f"Channel{slot}ReferenceLength": tf.reference_length(voxel_size),
            }
        )
    return params


def write_channel_tables(channels, cache_dir, stem, half=False):
    """The value atlas and LUT of each (data, tf) in ``channels`` (slots 1…3), written or found in ``cache_dir``
    as :func:`write_tables` does: [(AtlasInfo, TableInfo, tf)]."""
    found = []
    for data, tf in channels:
        data = np.asarray(data)
        data_key = _digest(data.shape, str(data.dtype), memoryview(np.ascontiguousarray(data)).cast("B"))
        values = _cached(
            cache_dir,
            stem,
            "values",
            _digest(data_key, half, "void-sentinel"),
            lambda path, data=data: atlas.write_atlas(data, path, half=half),
        )
        lut = _cached(cache_dir, stem, "lut", _digest(tf.to_dict()), lambda path, tf=tf: atlas.write_lut(tf, path))
        found.append((values, lut, tf))
    return found


def shader_parameters(
    tables,
    tf,
    mode,
    voxel_size,
    step_voxels=1.0,
    planes=(),
    early_termination=0.99,
    empty_space_skipping=True,
    classification="POST",
    jitter=True,
    iso_value=None,
    shading=ShadingParams(),
    light_direction=None,
    nearest=False,
):
    """{Script-node input name: value} for the shader (see nodes/osl/voxel_optics_march.osl).

    ``tables`` comes from :func:`write_tables`; ``planes`` are scene-space (point, unit normal)
    pairs (:func:`scene_planes`); ``voxel_size`` is in scene units; ``light_direction`` is the
    direction the light travels (None: a headlight); ``nearest``: sample the nearest voxel (a label map's indices,
    core.labels), classified per sample only.
    """
    if mode not in MODES:
        raise OSLBuildError(f"the OSL ray-marcher renders {', '.join(MODES)}; found {mode!r}")
    if classification not in CLASSIFICATIONS:
        raise OSLBuildError(f"classification must be one of {', '.join(CLASSIFICATIONS)}, found {classification!r}")
    if mode == "EMISSION" and classification == "PREINTEGRATED":
        raise OSLBuildError("EMISSION has no pre-integrated form: use classification='POST' or 'PARTIAL'")
    if nearest and classification != "POST":
        raise OSLBuildError(
            f"a grid sampled nearest (a label map) is classified per sample: 'POST', found {classification!r}"
        )
    if not step_voxels > 0:
        raise OSLBuildError(f"step_voxels must be > 0, found {step_voxels}")
    if is_2d(tf) and classification != "POST":
        raise OSLBuildError(f"a 2D transfer function is post-classified: 'POST', found {classification!r}")
    lo_value, hi_value = tf.value_range
    params = {
        "Mode": MODES[mode],
        "Classification": CLASSIFICATIONS[classification],
        "ValueNearest": int(bool(nearest)),
        "ReferenceLength": tf.reference_length(voxel_size),
        "BoxMarginVoxels": BOX_MARGIN_VOXELS,
        "Step": float(step_voxels) * float(voxel_size),
        "TerminationDepth": termination_depth(early_termination if modes.mode(mode).terminates_early else None, mode),
        "Jitter": int(bool(jitter)),
        "EmptySpaceSkipping": int(bool(empty_space_skipping)),
        "IsoValue": float(0.5 * (lo_value + hi_value) if iso_value is None else iso_value),
        "Ambient": shading.ambient,
        "Diffuse": shading.diffuse,
        "Specular": shading.specular,
        "Shininess": shading.shininess,
        "GradientEpsilon": shading.gradient_threshold(tf.value_range, voxel_size),
        "LightDirection": (0.0, 0.0, 0.0)
        if light_direction is None
        else tuple(geometry.unit_vector(light_direction, "light_direction")),
        "PlaneCount": len(planes),
        "VoxelSize": float(voxel_size),
        **table_parameters(tables),
    }
    if is_2d(tf):
        params.update(Thickness2DGradients=tf.opacity_table.shape[1], Thickness2DGradientMax=tf.gradient_max)
    for index, (point, normal) in enumerate(planes):
        params[f"Plane{index}Point"] = tuple(float(x) for x in point)
        params[f"Plane{index}Normal"] = tuple(float(x) for x in normal)
    return params


_SHADER_DEFAULTS = {
    name: p.default for name, p in inspect.signature(shader_parameters).parameters.items() if p.default is not p.empty
}
"""shader_parameters' options at their defaults."""


def set_shader_inputs(node, params):
    """Copy ``params`` onto the Script node's input sockets (every name must exist)."""
    for name, value in params.items():
        socket = node.inputs.get(name)
        if socket is None:
            raise OSLBuildError(f"the OSL Script node has no input {name!r}: is {SHADER_PATH} the shader in use?")
        socket.default_value = value


# -- Blender data -----------------------------------------------------------------------------------


def shader_text():
    """The shader's text datablock, (re)loaded from nodes/osl/ so the .blend carries its own copy."""
    with open(SHADER_PATH, encoding="utf-8") as handle:
        source = modes.osl_defines() + handle.read()
    if compat.osl_texture_rows_up():
        source = "#define VO_TEXTURE_ROWS_UP 1\n" + source
    text = bpy.data.texts.get(SHADER_TEXT) or bpy.data.texts.new(SHADER_TEXT)
    if text.as_string() != source:
        text.clear()
        text.write(source)
    return text


def _box_mesh(name, shape):
    """A closed box over index −0.5 − m … n − 0.5 + m (m = BOX_MARGIN_VOXELS, outward faces), reused when it exists."""
    import bmesh

    mesh = bpy.data.meshes.get(name) or bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    size = Vector([float(n) for n in shape])
    for vertex in bm.verts:
        vertex.co = Vector(
            [(c + 0.5) * (s + 2 * BOX_MARGIN_VOXELS) - 0.5 - BOX_MARGIN_VOXELS for c, s in zip(vertex.co, size)]
        )
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _box_object(name, shape, index_to_scene, parent, collection):
    box_id = box_name(name)
    mesh = _box_mesh(box_id, shape)
    box = bpy.data.objects.get(box_id)
    if box is None:
        box = bpy.data.objects.new(box_id, mesh)
        for home in parent.users_collection if parent is not None else [collection]:
            home.objects.link(box)
    box.data = mesh
    box.parent = parent
    box.matrix_parent_inverse = Matrix.Identity(4)
    box.matrix_basis = Matrix([list(row) for row in index_to_scene])
    box.display_type = "WIRE"
    box.hide_select = True
    # a camera-only stand-in: no shadows, no light bounced off or through it
    box.visible_diffuse = box.visible_glossy = box.visible_transmission = False
    box.visible_volume_scatter = box.visible_shadow = False
    return box


def _compile(script):
    """Compile the Script node's shader and make its sockets (Cycles does so only while it is the render engine)."""
    if "Shader" in script.outputs:
        return
    from cycles import osl as cycles_osl

    problems = []

    def report(kind, message):
        if {"ERROR", "WARNING"} & set(kind):
            problems.append(message)

    cycles_osl.update_script_node(script, report)
    if "Shader" not in script.outputs:
        raise OSLBuildError(f"Cycles could not compile {SHADER_PATH}: {'; '.join(problems) or 'no sockets made'}")


def _material(name, params):
    material = bpy.data.materials.get(material_name(name)) or bpy.data.materials.new(material_name(name))
    material.cycles.emission_sampling = "NONE"
    tree = compat.node_tree(material)
    tree.nodes.clear()
    script = tree.nodes.new("ShaderNodeScript")
    script.mode = "INTERNAL"
    script.script = shader_text()
    _compile(script)
    script.location = (-300, 0)
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.location = (100, 0)
    tree.links.new(script.outputs["Shader"], output.inputs["Surface"])
    set_shader_inputs(script, params)
    return material


def build_osl_box(
    name,
    volume_data,
    index_to_scene,
    voxel_size,
    tf,
    mode,
    cache_dir,
    parent=None,
    collection=None,
    planes=(),
    macrocell=DEFAULT_MACROCELL_VOXELS,
    half=False,
    channels=(),
    channels_independent=False,
    **shader_options,
):
    """The ray-marcher for a grid: atlases in ``cache_dir``, the box object ``VO OSL box <name>`` and its material.

    volume_data     (nx, ny, nz) array; index_to_scene its 4×4 index → scene matrix (relative to
                    ``parent`` when one is given, else the box's world matrix); voxel_size in scene units.
    parent          the object the box follows (the Volume), or None; collection where an
                    unparented box is linked (default: the scene's collection).
    ``shader_options`` are :func:`shader_parameters`' (step_voxels, early_termination, empty_space_skipping,
    classification, jitter, iso_value, shading, light_direction); the others :func:`build_osl_material`'s.
    ``channels``: a multichannel volume's visible channels after the first ([(data, tf)], at most
    MAX_OSL_CHANNELS − 1), ``volume_data`` and ``tf`` being the first's; ``channels_independent``: each drawn alone.
    Returns (box, material); the shader's parameters are stored as JSON in ``material["voxel_optics_osl"]``
    for the render report.
    """
    options = {**_SHADER_DEFAULTS, **shader_options}
    step_voxels, classification = options["step_voxels"], options["classification"]
    volume_data = np.asarray(volume_data)
    if volume_data.ndim != 3:
        raise OSLBuildError(f"{name}: the OSL ray-marcher needs a 3D grid, found shape {volume_data.shape}")
    if not voxel_size > 0:
        raise OSLBuildError(f"{name}: voxel_size must be > 0 scene units, found {voxel_size}")
    os.makedirs(cache_dir, exist_ok=True)
    step = float(step_voxels) * float(voxel_size)
    tables = write_tables(volume_data, tf, voxel_size, step, cache_dir, _safe(name), classification, macrocell, half)
    params = shader_parameters(tables, tf, mode, voxel_size, planes=scene_planes(planes), **shader_options)
    if channels:  # a multichannel volume: its other visible channels in slots 1…3, marched together, no skipping
        extra = write_channel_tables(channels, cache_dir, _safe(name), half)
        params.update(channel_parameters(extra, voxel_size, channels_independent), EmptySpaceSkipping=0)
    material = _material(name, params)
    material["voxel_optics_osl"] = json.dumps(
        {
            "mode": mode,
            "classification": classification,
            "step_voxels": float(step_voxels),
            "macrocell": int(macrocell),
            "half": bool(half),
            "cache_dir": cache_dir,
            "parameters": params,
        }
    )
    box = _box_object(
        name,
        volume_data.shape,
        np.asarray(index_to_scene, dtype=np.float64),
        parent,
        collection or bpy.context.scene.collection,
    )
    if box.data.materials:
        box.data.materials[0] = material
    else:
        box.data.materials.append(material)
    box.hide_render = False
    return box, material


def build_osl_material(obj, tf, mode, planes=(), cache_dir=None, volume_data=None, **options):
    """Give the Voxel Optics Volume ``obj`` the OSL ray-marcher in ``mode``; returns the box's material.

    obj              a Volume object made by the extension (obj.data.voxel_optics: voxel_size in
                     scene units, affine_json = 4×4 index → scene, the .vdb at obj.data.filepath).
    tf               core.transfer.TransferFunction.
    mode             one of MODES; classification one of CLASSIFICATIONS.
    planes           cutting planes, see :func:`scene_planes` (at most MAX_PLANES after expansion).
    options          :func:`build_osl_box`'s (macrocell, half) and :func:`shader_parameters`' (below).
    step_voxels      step in voxels (1); early_termination an opacity threshold (0.99; None: off).
    empty_space_skipping  skip macrocells of ``macrocell`` voxels that cannot contribute.
    jitter           a per-pixel random start of the step grid (off for comparisons).
    iso_value        ISOSURFACE's data value (default: the middle of the TF's value range).
    cache_dir        where the atlases go (default: the folder of the .vdb, itself in the cache).
    volume_data      the (nx, ny, nz) grid, when the caller has it (else the .vdb is read).
    shading          core.composite.ShadingParams; light_direction the light's travel (None: headlight).
    half             write the value atlas as 16-bit floats (half the memory, ~5e-4 relative error).
    channels, channels_independent  a multichannel volume's other visible channels (:func:`build_osl_box`).

    The material (``VO OSL <name>``) goes on the box ``VO OSL box <name>``, a child of ``obj`` whose
    object space is index space; ``obj`` is hidden from render (:func:`remove_osl` shows it again).
    """
    settings = obj.data.voxel_optics
    index_to_scene = np.array(json.loads(settings.affine_json), dtype=np.float64)
    if volume_data is None:
        from ..core import vdb

        volume_data = vdb.read_vdb(bpy.path.abspath(obj.data.filepath)).data
    if cache_dir is None:
        if not obj.data.filepath:
            raise OSLBuildError(f"{obj.name}: give cache_dir (the volume has no .vdb file beside which to cache)")
        cache_dir = os.path.dirname(bpy.path.abspath(obj.data.filepath))
    voxel_size = float(settings.voxel_size)
    box_of = (obj.name, volume_data, index_to_scene, voxel_size, tf, mode, cache_dir)
    _, material = build_osl_box(*box_of, parent=obj, planes=planes, **options)
    obj.hide_render = True
    return material


def update_osl_values(name, volume_data, tf, voxel_size):
    """Point the OSL material of the volume ``name`` at the atlases of other values of the same shape (a time
    series' next frame), written or found in the cache as :func:`build_osl_box` does; the shader is not rebuilt."""
    material = bpy.data.materials.get(material_name(name))
    if material is None:
        raise OSLBuildError(f"{name} has no OSL material: call build_osl_material first")
    record = json.loads(material["voxel_optics_osl"])
    step = record["step_voxels"] * float(voxel_size)
    macrocell, half = record.get("macrocell", DEFAULT_MACROCELL_VOXELS), record.get("half", False)
    cache_dir = record.get("cache_dir") or os.path.dirname(record["parameters"]["ValueAtlas"])  # (older materials)
    tables = write_tables(
        volume_data, tf, voxel_size, step, cache_dir, _safe(name), record["classification"], macrocell, half
    )
    script = next(node for node in material.node_tree.nodes if node.bl_idname == "ShaderNodeScript")
    changed = table_parameters(tables)
    set_shader_inputs(script, changed)
    record["parameters"].update(changed)
    material["voxel_optics_osl"] = json.dumps(record)


def update_osl_planes(name, planes):
    """Re-set the cutting-plane inputs of the OSL material of the volume ``name`` (after moving an Empty)."""
    material = bpy.data.materials.get(material_name(name))
    if material is None:
        raise OSLBuildError(f"{name} has no OSL material: call build_osl_material first")
    script = next(node for node in material.node_tree.nodes if node.bl_idname == "ShaderNodeScript")
    found = scene_planes(planes)
    params = {"PlaneCount": len(found)}
    for index, (point, normal) in enumerate(found):
        params[f"Plane{index}Point"] = tuple(float(x) for x in point)
        params[f"Plane{index}Normal"] = tuple(float(x) for x in normal)
    set_shader_inputs(script, params)


def remove_osl(obj, scene=None):
    """Remove ``obj``'s OSL box and material and show the Volume in renders again; with ``scene``, see
    :func:`release_osl_shading`."""
    box = bpy.data.objects.get(box_name(obj.name))
    if box is not None:
        mesh = box.data
        bpy.data.objects.remove(box)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    material = bpy.data.materials.get(material_name(obj.name))
    if material is not None and material.users == 0:
        bpy.data.materials.remove(material)
    obj.hide_render = False
    if scene is not None:
        release_osl_shading(scene)


_OSL_SWITCHED_ON = "voxel_optics_osl_shading"
"""The scene's custom property that says apply_osl_render_settings switched Cycles' OSL shading on."""


def release_osl_shading(scene):
    """Switch Cycles' OSL shading off again where apply_osl_render_settings switched it on and no OSL box is left
    in ``scene`` (left on, Cycles' own volumes would render through OSL, on the CPU only)."""
    if scene.get(_OSL_SWITCHED_ON) and not any(ob.name.startswith(box_name("")) for ob in scene.objects):
        scene.cycles.shading_system = False
        del scene[_OSL_SWITCHED_ON]
