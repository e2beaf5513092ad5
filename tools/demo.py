"""`make demo`: installs the built extension in an isolated Blender user folder and renders sample volumes into out/demo/.

Each image is rendered through the extension's own operators, exactly as a user would.
"""
import glob
import os
import shutil
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "out", "demo")
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
sys.path.insert(0, os.path.join(ROOT, "tools"))
import blender_session  # noqa: E402

USER_DIR = os.path.join(ROOT, "out", "blender-user")
shutil.rmtree(USER_DIR, ignore_errors=True)
bpy = blender_session.start(USER_DIR)


def reset_scene():
    for collection in (bpy.data.objects, bpy.data.volumes, bpy.data.materials, bpy.data.cameras, bpy.data.lights):
        for item in list(collection):
            collection.remove(item)


def render(name, mode, engine, resolution=384, samples=None):
    scene = bpy.context.scene
    result = bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, quality="STANDARD")
    scene.render.film_transparent = False
    assert result == {"FINISHED"}, result
    if samples:
        scene.cycles.samples = samples
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = os.path.join(OUT, f"{name}.png")
    start = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(f"  {scene.render.filepath}  ({engine}, {mode}, {time.perf_counter() - start:.1f} s)", flush=True)
    return scene.render.filepath


def top_cut(obj, fraction):
    """A cutting plane that removes the top of `obj` above `fraction` of its height (keeps the side below)."""
    import math

    from mathutils import Vector

    bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE")
    plane = [o for o in bpy.data.objects if o.voxel_optics_plane.is_cutting_plane][-1]
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    low, high = min(c.z for c in corners), max(c.z for c in corners)
    plane.location.z = low + fraction * (high - low)
    plane.rotation_euler = (math.pi, 0.0, 0.0)  # local +Z points down: the part below is kept


def use_preset(obj, name):
    """Classify `obj` with one of core.transfer's presets, windowed to the data's 1–99.5 percentile range."""
    import importlib
    import json

    transfer = importlib.import_module(blender_session.MODULE + ".core.transfer")
    settings = obj.data.voxel_optics
    current = transfer.TransferFunction.from_dict(json.loads(settings.transfer_function_json))
    tf = transfer.preset(name).windowed(*current.value_range)
    settings.transfer_function_json = json.dumps(tf.to_dict())


def use_colormap(obj, name, value_range):
    """Classify `obj` with a named colour map over `value_range` (data units)."""
    import importlib
    import json

    transfer = importlib.import_module(blender_session.MODULE + ".core.transfer")
    tf = transfer.named_colormap(name, value_range)
    obj.data.voxel_optics.transfer_function_json = json.dumps(tf.to_dict())


def use_slicer_preset(obj, name):
    """Classify `obj` with a preset from 3D Slicer's presets.xml (the real file in ../shared/data/presets)."""
    import importlib
    import json

    transfer = importlib.import_module(blender_session.MODULE + ".core.transfer")
    presets = transfer.load_slicer_presets(os.path.join(os.path.dirname(SHARED), "presets", "slicer_presets.xml"))
    obj.data.voxel_optics.transfer_function_json = json.dumps(presets[name].to_dict())


def main():
    os.makedirs(OUT, exist_ok=True)
    for old in glob.glob(os.path.join(OUT, "*.png")):
        os.remove(old)
    import build

    blender_session.install(build.zip_path())
    written = []
    print("Voxel Optics demo: rendering into", OUT, flush=True)

    reset_scene()
    bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=96, size_mm=200.0)
    bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=25.0)
    written.append(render("head_phantom_cycles", "EMISSION_ABSORPTION", "CYCLES", samples=16))

    reset_scene()
    bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, "mri_head_colin27.nii.gz"))
    head = bpy.context.active_object
    bpy.ops.voxel_optics.frame_camera(azimuth=35.0, elevation=20.0)
    tf_json = head.data.voxel_optics.transfer_function_json
    use_preset(head, "xray")
    written.append(render("mri_head_cycles_xray", "XRAY", "CYCLES", samples=16))
    head.data.voxel_optics.transfer_function_json = tf_json
    top_cut(head, fraction=0.72)
    bpy.context.view_layer.objects.active = head
    written.append(render("mri_head_cycles_cut", "EMISSION_ABSORPTION", "CYCLES", samples=32))
    written.append(render("mri_head_eevee_cut", "EMISSION_ABSORPTION", "EEVEE"))

    reset_scene()
    bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, "ct_chest_lung1.nrrd"), max_voxels=4_000_000)
    chest = bpy.context.active_object
    use_slicer_preset(chest, "CT-Bone")
    bpy.ops.voxel_optics.frame_camera(azimuth=0.0, elevation=10.0)
    written.append(render("ct_chest_slicer_bone_cycles", "EMISSION_ABSORPTION", "CYCLES", samples=16))
    use_colormap(chest, "gray", (-300.0, 1300.0))  # MIP shows c(v_max): a grey ramp over a bone window
    written.append(render("ct_chest_mip_osl", "MIP", "OSL"))

    print("\nWrote:")
    for path in written:
        print("  " + path)


if __name__ == "__main__":
    main()
