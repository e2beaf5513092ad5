"""Starts bpy with an isolated user folder and installs the built extension zip with Blender's own extension machinery.

Call `start(user_dir)` before anything imports bpy: BLENDER_USER_RESOURCES is read when bpy loads.
"""

import os
import sys

EXTENSION_ID = "voxel_optics"
MODULE = f"bl_ext.user_default.{EXTENSION_ID}"


def start(user_dir):
    if "bpy" in sys.modules and os.environ.get("BLENDER_USER_RESOURCES") != user_dir:
        raise RuntimeError("bpy was imported before the isolated user folder was set")
    os.makedirs(user_dir, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = user_dir
    import bpy

    getattr(bpy.utils, "expose_bundled_modules", lambda: None)()  # 4.4+; the 4.2 wheel bundles no modules
    return bpy


def install(zip_path):
    """Install and enable the zip into the 'user_default' repository; returns the add-on's module name."""
    import bpy

    result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    if result != {"FINISHED"} or MODULE not in bpy.context.preferences.addons:
        raise RuntimeError(
            f"installing {zip_path} failed: {result}, add-ons enabled: {list(bpy.context.preferences.addons.keys())}"
        )
    return MODULE


def install_once(zip_path):
    """Install the zip unless this user folder already holds that very zip's install (a stamp of its path, size and
    time), then enable it: processes sharing a user folder (a farm's workers) install it once, one at a time."""
    import bpy

    user_dir = os.environ["BLENDER_USER_RESOURCES"]
    stat = os.stat(zip_path)
    stamp = f"{os.path.abspath(zip_path)} {stat.st_size} {stat.st_mtime_ns} {bpy.app.version_string}\n"
    stamp_path = os.path.join(user_dir, f".{EXTENSION_ID}-installed")
    with _locked(os.path.join(user_dir, f".{EXTENSION_ID}-install.lock")):
        installed = os.path.isfile(stamp_path) and open(stamp_path, encoding="utf-8").read() == stamp
        if installed:
            bpy.ops.preferences.addon_enable(module=MODULE)
            installed = MODULE in bpy.context.preferences.addons
        if not installed:
            install(zip_path)
            with open(stamp_path, "w", encoding="utf-8") as handle:
                handle.write(stamp)
    return MODULE


class _locked:
    """An exclusive lock on a file for the duration of a with block (POSIX flock; no lock where there is none)."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        self.handle = open(self.path, "a+")
        try:
            import fcntl

            fcntl.flock(self.handle, fcntl.LOCK_EX)
        except ImportError:  # Windows: processes sharing a user folder should install first, one at a time
            pass
        return self

    def __exit__(self, *exc):
        self.handle.close()  # closing releases the lock


def uninstall():
    import bpy

    bpy.ops.preferences.addon_disable(module=MODULE)
    result = bpy.ops.extensions.package_uninstall(repo_index=_repo_index("user_default"), pkg_id=EXTENSION_ID)
    if result != {"FINISHED"}:
        raise RuntimeError(f"uninstalling {EXTENSION_ID} failed: {result}")


def _repo_index(module):
    import bpy

    for index, repo in enumerate(bpy.context.preferences.extensions.repos):
        if repo.module == module:
            return index
    raise RuntimeError(f"no extension repository {module!r}")
