"""Fetches the manifest's wheels and builds (or validates) the extension zip with Blender's own extension tool.

    python tools/build.py build      → dist/voxel_optics-<version>.zip
    python tools/build.py validate   → validates that zip
"""
import glob
import os
import re
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def manifest():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        return tomllib.load(f)


def extension_tool():
    """blender_ext.py from the bpy wheel, or `blender --command extension` where a blender binary exists."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec and spec.origin:
        found = glob.glob(os.path.join(os.path.dirname(spec.origin), "*", "scripts", "addons_core", "bl_pkg", "cli",
                                       "blender_ext.py"))
        if found:
            return [sys.executable, found[0]]
    for blender in ("blender",):
        if subprocess.run(["which", blender], capture_output=True).returncode == 0:
            return [blender, "--factory-startup", "--command", "extension"]
    sys.exit("Neither the bpy wheel nor a blender binary was found: run `make venv` first.")


def pin_from_wheel(filename):
    """'nibabel-5.4.2-py3-none-any.whl' → 'nibabel==5.4.2'."""
    name, version = os.path.basename(filename).split("-")[:2]
    return f"{name.replace('_', '-')}=={version}"


def fetch_wheels():
    wanted = [os.path.normpath(os.path.join(ROOT, w)) for w in manifest().get("wheels", [])]
    missing = [w for w in wanted if not os.path.exists(w)]
    if missing:
        target = os.path.join(ROOT, "wheels")
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
                        "--python-version", "3.11", "--dest", target] + [pin_from_wheel(w) for w in missing],
                       check=True)
    still = [w for w in wanted if not os.path.exists(w)]
    if still:
        sys.exit(f"pip did not produce the wheels the manifest names: {still}")
    pins = open(os.path.join(ROOT, "deps", "wheels.txt")).read().split()
    listed = sorted(pin_from_wheel(w).lower() for w in wanted)
    if sorted(p.lower() for p in pins) != listed:
        sys.exit(f"deps/wheels.txt and blender_manifest.toml disagree:\n  {sorted(pins)}\n  {listed}")


def zip_path():
    m = manifest()
    return os.path.join(ROOT, "dist", f"{m['id']}-{m['version']}.zip")


def build():
    fetch_wheels()
    os.makedirs(os.path.join(ROOT, "dist"), exist_ok=True)
    subprocess.run(extension_tool() + ["build", "--source-dir", ROOT, "--output-filepath", zip_path()], check=True)
    print(zip_path())


def validate():
    if not os.path.exists(zip_path()):
        build()
    subprocess.run(extension_tool() + ["validate", zip_path()], check=True)


if __name__ == "__main__":
    {"build": build, "validate": validate}[sys.argv[1] if len(sys.argv) > 1 else "build"]()
