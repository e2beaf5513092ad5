"""What a render needs around a volume: the camera framed on it or orbiting it, light rigs, keyframes."""

import json
import math

import bpy
import numpy as np
from mathutils import Matrix, Vector

from .. import compat
from ..core import spec as core_spec
from .volume_object import apply_material, grid_facts, index_to_world, voxel_optics_volumes

ROLE = "voxel_optics_role"  # custom property marking the objects a spec made: "camera", "light"


CAMERA_NAME = "VO Camera"


LIGHT_IRRADIANCE = 6.0  # W/m² of the key light at the volume's centre (Cycles: area light power = E·π·d²)


LIGHT_DISTANCE_RADII = 3.0


RIGS = {
    # name: [(light name, right, up, toward camera (−: behind the volume), share of the key's irradiance)]
    "NONE": [],
    "KEY": [("VO Key", 1.0, 0.8, 1.0, 1.0)],
    "THREE_POINT": [
        ("VO Key", 1.0, 0.8, 1.0, 1.0),
        ("VO Fill", -1.0, 0.2, 1.0, 0.35),
        ("VO Back", 0.3, 0.9, -1.0, 0.6),
    ],
}


def cell_box_corners(obj):
    """(8, 3) world corners of the volume's voxel-cell box (index −0.5 … n − 0.5)."""
    return compat.volume_world_corners(obj)


def bounds_centre_radius(obj):
    """Centre and radius of the object's bounding box as "Camera to Volume" uses them (world)."""
    corners = [Vector(c) for c in compat.volume_world_corners(obj)]
    centre = sum(corners, Vector()) / 8.0
    return centre, max((c - centre).length for c in corners)


def world_units_per_mm(obj):
    """Scene units per millimetre of the scan, object scale included."""
    facts = grid_facts(obj)
    index_to_scene = np.array(json.loads(obj.data.voxel_optics.affine_json), dtype=np.float64)
    stretch = (
        np.linalg.norm(index_to_world(obj)[:3, :3], axis=0).mean()
        / np.linalg.norm(index_to_scene[:3, :3], axis=0).mean()
    )
    return facts["scene_units_per_mm"] * stretch


def spec_camera(scene):
    """The camera a spec drives: the one it made before (marked), else a new "VO Camera"; made the scene camera."""
    camera = next((ob for ob in scene.objects if ob.get(ROLE) == "camera" and ob.type == "CAMERA"), None)
    if camera is None:
        camera = bpy.data.objects.new(CAMERA_NAME, bpy.data.cameras.new(CAMERA_NAME))
        camera[ROLE] = "camera"
        scene.collection.objects.link(camera)
    camera.animation_data_clear()
    scene.camera = camera
    return camera


def place_camera(scene, obj, camera_spec, camera=None):
    """Set the scene camera from a core.spec.CameraSpec (orbit about ``obj`` or an explicit matrix)."""
    camera = camera or spec_camera(scene)
    scene.camera = camera
    lens = camera.data
    lens.type = camera_spec.type
    lens.lens = camera_spec.lens_mm
    lens.sensor_width, lens.sensor_height, lens.sensor_fit = 36.0, 24.0, "AUTO"
    lens.shift_x = lens.shift_y = 0.0
    if camera_spec.kind == "ORBIT":  # as the Render panel holds the orbit (single precision): UI = spec = saved spec
        f32 = core_spec.float32_decimal
        frame_camera(
            scene,
            obj,
            f32(camera_spec.azimuth_deg),
            f32(camera_spec.elevation_deg),
            margin=f32(camera_spec.distance_factor),
            orthographic=camera_spec.type == "ORTHO",
        )
    else:
        camera.matrix_world = Matrix([list(row) for row in camera_spec.matrix_world])
        if camera_spec.type == "ORTHO":
            lens.ortho_scale = camera_spec.ortho_scale
        lens.clip_start, lens.clip_end = camera_spec.clip_start, camera_spec.clip_end
    return camera


def camera_matrix_json(camera):
    return json.dumps([list(row) for row in camera.matrix_world])


def remove_light_rig(scene):
    for ob in list(scene.objects):
        if ob.get(ROLE) == "light":
            data = ob.data
            bpy.data.objects.remove(ob)
            if data is not None and data.users == 0:
                bpy.data.lights.remove(data)


def build_light_rig(scene, obj, rig, camera=None):
    """Replace the rig's area lights with preset ``rig`` (core.spec.LIGHT_RIGS), placed from the camera's view and
    parented to the camera (so the lighting seen from the camera stays the same as it moves)."""
    remove_light_rig(scene)
    if rig == "NONE":
        return []
    camera = camera or scene.camera
    if camera is None:
        raise ValueError("a light rig is placed from the camera's view: add a camera first (Orbit Camera)")
    centre, radius = bounds_centre_radius(obj)
    basis = camera.matrix_world.to_3x3().normalized()
    right, up, back = basis.col[0], basis.col[1], basis.col[2]
    distance = LIGHT_DISTANCE_RADII * radius
    made = []
    for name, r, u, b, share in RIGS[rig]:
        direction = (right * r + up * u + back * b).normalized()
        light = bpy.data.lights.new(name, "AREA")
        light.shape, light.size = "SQUARE", radius
        light.energy = LIGHT_IRRADIANCE * share * math.pi * distance**2
        ob = bpy.data.objects.new(name, light)
        ob[ROLE] = "light"
        location = centre + direction * distance
        ob.matrix_world = (
            Matrix.Translation(location) @ (centre - location).to_track_quat("-Z", "Y").to_matrix().to_4x4()
        )
        ob.visible_camera = False
        scene.collection.objects.link(ob)
        ob.parent = camera  # the rig is camera-relative: it turns with a turntable and follows a new orbit
        ob.matrix_parent_inverse = camera.matrix_world.inverted()
        made.append(ob)
    return made


def keyframe_turntable(scene, camera, obj, frames, degrees, first_frame=1):
    """Keyframe ``camera`` turning about the vertical (scene Z) axis through the volume's centre, one view a frame."""
    centre, _ = bounds_centre_radius(obj)
    camera.animation_data_clear()
    base = camera.matrix_world.copy()
    previous = None
    degrees = core_spec.float32_decimal(degrees)  # as the Render panel holds it (see place_camera)
    for i, angle in enumerate(core_spec.turntable_angles_deg(frames, degrees)):
        turn = Matrix.Translation(centre) @ Matrix.Rotation(math.radians(angle), 4, "Z") @ Matrix.Translation(-centre)
        camera.matrix_world = turn @ base
        if previous is not None:
            euler = camera.rotation_euler.copy()
            euler.make_compatible(previous)
            camera.rotation_euler = euler
        previous = camera.rotation_euler.copy()
        camera.keyframe_insert("location", frame=first_frame + i)
        camera.keyframe_insert("rotation_euler", frame=first_frame + i)
    scene.frame_start, scene.frame_end = first_frame, first_frame + frames - 1
    scene.frame_set(first_frame)


def keyframe_sweep(scene, plane, obj, frames, start, end, first_frame=1):
    """Keyframe cutting-plane Empty ``plane`` moving along its normal from fraction ``start`` to ``end`` of the
    volume's extent along that normal (0: touching the box's first corner, 1: its last), one step a frame."""
    plane.animation_data_clear()
    normal = np.array(plane.matrix_world.to_3x3().col[2].normalized())
    distances = cell_box_corners(obj) @ normal
    low, high = float(distances.min()), float(distances.max())
    base = np.array(plane.matrix_world.translation)
    start, end = core_spec.float32_decimal(start), core_spec.float32_decimal(end)  # as the Render panel holds them
    for i, t in enumerate(core_spec.sweep_fractions(frames, start, end)):
        target = low + t * (high - low)
        location = base + (target - float(base @ normal)) * normal
        plane.matrix_world.translation = Vector(location)
        plane.keyframe_insert("location", frame=first_frame + i)
    scene.frame_start, scene.frame_end = first_frame, first_frame + frames - 1
    scene.frame_set(first_frame)


def _narrow_side(scene, lens):
    """The render frame's narrower side over the side its sensor (or ortho scale) spans (Blender's sensor fit:
    AUTO fits the larger side): 1 for a square frame, 9/16 for 1920×1080."""
    render = scene.render
    width = render.resolution_x * render.pixel_aspect_x
    height = render.resolution_y * render.pixel_aspect_y
    fitted = {"HORIZONTAL": width, "VERTICAL": height}.get(lens.sensor_fit, max(width, height))
    return min(1.0, min(width, height) / fitted)


def frame_camera(scene, obj, azimuth_deg=30.0, elevation_deg=20.0, margin=0.9, orthographic=False):
    """Point the scene camera (made if missing) at `obj`'s bounds from the given orbit angles, so that its bounding
    sphere (times ``margin``) fits the frame's narrower side at the scene's render resolution."""
    centre, radius = bounds_centre_radius(obj)
    camera = scene.camera
    if camera is None:
        camera = bpy.data.objects.new("VO Camera", bpy.data.cameras.new("VO Camera"))
        scene.collection.objects.link(camera)
        scene.camera = camera
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    direction = Vector((math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)))
    lens = camera.data
    narrow = _narrow_side(scene, lens)  # the frame's narrower side, as a fraction of the side the sensor fits
    if orthographic:
        lens.type = "ORTHO"
        lens.ortho_scale = 2.0 * radius * margin / narrow
        distance = 3.0 * radius
    else:
        lens.type = "PERSP"
        sensor = lens.sensor_height if lens.sensor_fit == "VERTICAL" else lens.sensor_width
        half_fov = math.atan(0.5 * sensor * narrow / lens.lens)
        distance = radius * margin / math.sin(half_fov)
    location = centre + direction * distance
    rotation = (centre - location).to_track_quat("-Z", "Y").to_matrix().to_4x4()
    camera.matrix_world = Matrix.Translation(location) @ rotation
    lens.clip_start = max(distance - radius * 2.0, distance * 1e-3)
    lens.clip_end = distance + radius * 2.0
    return camera


def add_cutting_plane(context, kind="PLANE", inverted=False):
    """A cutting-plane ('PLANE': the side its local +Z points to is kept) or crop-box ('BOX') Empty at the centre
    of the active Voxel Optics volume (else the first), sized to it; every volume's material masks by it."""
    volumes = voxel_optics_volumes(context.scene)
    if not volumes:
        raise ValueError("no Voxel Optics volume in the scene to cut: import one first")
    target = context.active_object if context.active_object in volumes else volumes[0]
    centre, size = bounds_centre_radius(target)
    empty = bpy.data.objects.new("VO Cutting Plane" if kind == "PLANE" else "VO Crop Box", None)
    empty.empty_display_type = "CUBE" if kind == "BOX" else "SINGLE_ARROW"
    empty.empty_display_size = size if kind == "BOX" else size * 0.5
    empty.location = centre
    if kind == "BOX":
        empty.scale = (size, size, size)
        empty.empty_display_size = 1.0
    empty.voxel_optics_plane.is_cutting_plane = True
    empty.voxel_optics_plane.inverted = inverted
    empty["voxel_optics_target"] = target.name  # the volume whose panels stay in the sidebar while it is active
    context.collection.objects.link(empty)
    for ob in context.view_layer.objects:  # the new plane selected and active: ready to move (G) or rotate (R)
        ob.select_set(False)
    empty.select_set(True)
    context.view_layer.objects.active = empty
    for obj in volumes:
        apply_material(obj, context.scene)
    return empty
