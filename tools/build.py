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


def _download(wheel, target):
    """pip-download exactly this wheel file (its platform tags passed on for platform wheels)."""
    name, version, python, abi, platform = os.path.basename(wheel)[:-4].split("-")[:5]
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--python-version", "3.11", "--dest", target]
    if platform != "any":
        command += ["--implementation", "cp", "--abi", abi]
        for tag in platform.split("."):
            command += ["--platform", tag]
    subprocess.run(command + [pin_from_wheel(wheel)], check=True)


def fetch_wheels():
    wanted = [os.path.normpath(os.path.join(ROOT, w)) for w in manifest().get("wheels", [])]
    for wheel in wanted:
        if not os.path.exists(wheel):
            _download(wheel, os.path.join(ROOT, "wheels"))
    still = [w for w in wanted if not os.path.exists(w)]
    if still:
        sys.exit(f"pip did not produce the wheels the manifest names: {still}")
    pins = []
    for name in ("wheels.txt", "engine.txt"):
        pins += [line.strip() for line in open(os.path.join(ROOT, "deps", name))
                 if line.strip() and not line.startswith("#")]
    listed = sorted({pin_from_wheel(w).lower() for w in wanted})
    if sorted(p.lower() for p in pins) != listed:
        sys.exit(f"deps/wheels.txt + deps/engine.txt and blender_manifest.toml disagree:\n  {sorted(pins)}\n  {listed}")


def zip_paths():
    """One zip per platform (`--split-platforms`): dist/voxel_optics-<version>-<platform>.zip."""
    m = manifest()
    return {p: os.path.join(ROOT, "dist", f"{m['id']}-{m['version']}-{p.replace('-', '_')}.zip")
            for p in m["platforms"]}


def this_platform():
    import platform

    machine = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}[platform.machine().lower()]
    system = {"linux": "linux", "darwin": "macos", "windows": "windows"}[platform.system().lower()]
    return f"{system}-{machine}"


def zip_path():
    """The zip for the machine running this (what tests and the demo install)."""
    return zip_paths()[this_platform()]


def build():
    fetch_wheels()
    os.makedirs(os.path.join(ROOT, "dist"), exist_ok=True)
    for old in glob.glob(os.path.join(ROOT, "dist", "*.zip")):
        os.remove(old)
    subprocess.run(extension_tool() + ["build", "--split-platforms", "--source-dir", ROOT,
                                       "--output-dir", os.path.join(ROOT, "dist")], check=True)
    missing = [p for p in zip_paths().values() if not os.path.exists(p)]
    if missing:
        sys.exit(f"the extension tool did not write {missing}; dist/ holds {os.listdir(os.path.join(ROOT, 'dist'))}")
    print(zip_path())


def validate():
    if not os.path.exists(zip_path()):
        build()
    for path in zip_paths().values():
        subprocess.run(extension_tool() + ["validate", path], check=True)


if __name__ == "__main__":
    {"build": build, "validate": validate}[sys.argv[1] if len(sys.argv) > 1 else "build"]()
