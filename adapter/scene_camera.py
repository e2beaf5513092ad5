"""Reads a Blender camera into core.camera.Camera, so core renderers see exactly what Blender's camera sees."""

import numpy as np

from ..core.camera import Camera


def core_camera(scene, camera_obj=None):
    """The scene camera (or `camera_obj`) at the scene's render resolution, as a core Camera."""
    camera_obj = camera_obj or scene.camera
    if camera_obj is None:
        raise ValueError("the scene has no camera: add one, or use Voxel Optics › Camera to Volume")
    lens = camera_obj.data
    if lens.type not in ("PERSP", "ORTHO"):
        raise ValueError(f"camera type {lens.type!r} is not supported: use Perspective or Orthographic")
    render = scene.render
    scale = render.resolution_percentage / 100.0
    same_names = {name: getattr(lens, name) for name in _SAME_NAMES}  # (Blender's names are core.camera's)
    return Camera(
        matrix_world=np.array(camera_obj.matrix_world, dtype=np.float64),
        lens_mm=lens.lens,
        sensor_width_mm=lens.sensor_width,
        sensor_height_mm=lens.sensor_height,
        resolution_x=max(1, int(render.resolution_x * scale)),
        resolution_y=max(1, int(render.resolution_y * scale)),
        **same_names,
    )


_SAME_NAMES = ("type", "sensor_fit", "ortho_scale", "shift_x", "shift_y", "clip_start", "clip_end")
