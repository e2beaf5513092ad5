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


def main():
    os.makedirs(OUT, exist_ok=True)
    for old in glob.glob(os.path.join(OUT, "*.png")):
        os.remove(old)
    zips = sorted(glob.glob(os.path.join(ROOT, "dist", "voxel_optics-*.zip")), key=os.path.getmtime)
    blender_session.install(zips[-1])
    written = []
    print("Voxel Optics demo: rendering into", OUT, flush=True)

    reset_scene()
    bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=96, size_mm=200.0)
    bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=25.0)
    written.append(render("head_phantom_cycles", "EMISSION_ABSORPTION", "CYCLES", samples=32))
    written.append(render("head_phantom_eevee", "EMISSION_ABSORPTION", "EEVEE"))

    print("\nWrote:")
    for path in written:
        print("  " + path)


if __name__ == "__main__":
    main()
