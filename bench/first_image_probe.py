"""Install → first engine image, as a new user meets it, in one fresh process (bench/cases/first_image.py).

`python -m bench.first_image_probe USER_DIR OUT.png [--no-workers] [--no-prebuilt]` installs the built zip into
the user folder USER_DIR with Blender's extension machinery (bpy), imports the shared MRI head with the import's
defaults, frames the camera, switches to the Voxel Optics engine and renders one image (F12's path: render.render). It
prints one JSON object: seconds to install (and enable: the kernel's compile workers start there), to import,
and from the render's start to its image, and install → image in all. A second run on the same USER_DIR is the
warm case (the kernel loads from the cache). By default the zip's kernel, compiled when it was built, is installed
by a worker (engine/prebuilt.py); --no-prebuilt sets VOXEL_OPTICS_PREBUILT=0: the workers compile it, as on a
platform whose zip carries none; --no-workers sets VOXEL_OPTICS_COMPILE_AHEAD=0: the render compiles the kernel in
its own process, as before there were workers.
"""

import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MRI = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes", "mri_head_colin27.nii.gz")


def main(argv):
    user_dir, out = argv[0], argv[1]
    if "--no-workers" in argv:
        os.environ["VOXEL_OPTICS_COMPILE_AHEAD"] = "0"
    if "--no-prebuilt" in argv:
        os.environ["VOXEL_OPTICS_PREBUILT"] = "0"
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import build

    import blender_session

    started = time.perf_counter()
    bpy = blender_session.start(user_dir)
    blender_session.install(build.zip_path())
    installed = time.perf_counter()
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI) == {"FINISHED"}
    assert bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=15.0) == {"FINISHED"}
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 960, 540, 100
    scene.render.filepath = out
    scene.render.image_settings.file_format = "PNG"
    imported = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    rendered = time.perf_counter()
    report = json.loads(scene["voxel_optics_last_render"])
    import importlib

    extension = next(name for name in sys.modules if name.endswith(".voxel_optics") and name.startswith("bl_ext."))
    ahead = importlib.import_module(extension + ".engine.compile_ahead")
    cache = importlib.import_module(extension + ".engine.kernel").configure_cache_dir()
    kernels = {}
    for storage in report["jit_seconds_first_render"]:
        try:
            with open(ahead._marker(cache, storage)) as handle:
                kernels[storage] = json.load(handle).get("prebuilt") or "compiled by a worker"
        except OSError:
            kernels[storage] = "compiled in Blender's process"
    print(
        json.dumps(
            {
                "install_seconds": round(installed - started, 2),
                "import_seconds": round(imported - installed, 2),
                "render_seconds": round(rendered - imported, 2),
                "install_to_image_seconds": round(rendered - started, 2),
                "kernel_seconds": report["jit_seconds_first_render"],
                "kernel": kernels,
                "image": os.path.exists(out),
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1:])
