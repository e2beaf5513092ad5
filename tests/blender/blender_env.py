"""Shared by the real-Blender tests: bpy started with an isolated user folder, the built zip, and a render reader."""

import atexit
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import blender_session  # noqa: E402

if "bpy" in sys.modules and os.environ.get("BLENDER_USER_RESOURCES"):
    USER_DIR = os.environ["BLENDER_USER_RESOURCES"]  # inside a Blender binary (tests/binary): its own user folder
else:
    USER_DIR = tempfile.mkdtemp(prefix="voxel-optics-user-")
    atexit.register(shutil.rmtree, USER_DIR, ignore_errors=True)  # (38 were left in /tmp before this)
# Compiling the engine's kernel ahead (engine/compile_ahead.py) starts two worker processes per fresh install; the
# tests' many short-lived Blender processes (fresh user folders, ten installs in a row) would each start them.
# They compile in-process if they render with the engine, as before; the session's own install compiles ahead
# (conftest.py's `extension` fixture turns it on while it installs).
os.environ.setdefault("VOXEL_OPTICS_COMPILE_AHEAD", "0")
bpy = blender_session.start(USER_DIR)


def built_zip():
    """This platform's extension zip from dist/ (built first if missing)."""
    import build

    if not os.path.exists(build.zip_path()):
        subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build.py"), "build"], check=True)
    return build.zip_path()


def read_image(path):
    """An image file as float (H, W, C), row 0 at the top, as stored: OpenImageIO where Blender has it, else
    Blender's own image API (the compatibility module's reader: the 4.2 bpy wheel has no OpenImageIO)."""
    from voxel_optics import compat

    return compat.read_image(str(path))[0]


def render_to_array(scene, path):
    """Render the scene's camera to an OpenEXR file and read it back as float (H, W, 4), row 0 at the top."""
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return read_image(path)


def scene_state(cache):
    """What a refused operation must leave as it was: the objects, volumes, materials and the cache folder's files."""
    return (
        sorted(o.name for o in bpy.data.objects),
        len(bpy.data.volumes),
        len(bpy.data.materials),
        sorted(os.listdir(cache)) if os.path.isdir(cache) else [],
    )
