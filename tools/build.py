"""Fetches the manifest's wheels and builds (or validates) the extension zip with Blender's own extension tool.

python tools/build.py build      → dist/voxel_optics-<version>-<platform>.zip, this platform's with the engine's
                                   kernel compiled for it (tools/prebuilt_kernel.py)
python tools/build.py validate   → validates that zip
python tools/build.py repo [DIR] → a static extension repository of the built zips in DIR (default dist/repo):
                                   the zips and Blender's index.json (+ index.html), from `server-generate`
python tools/build.py resolve    → downloads every pinned wheel for each Python and platform Blender ships
                                   and rewrites the manifest's wheels list (after a change in deps/)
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
        found = glob.glob(
            os.path.join(os.path.dirname(spec.origin), "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")
        )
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


PYTHONS = ("3.11", "3.13")
"""The Pythons Blender ships: 3.11 (Blender 4.2 LTS – 5.0), 3.13 (5.1 – 5.3, and Debian 13's 4.3.2)."""

PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "macos-x64": ["macosx_11_0_x86_64"],
    "macos-arm64": ["macosx_14_0_arm64"],
    "windows-x64": ["win_amd64"],
}
"""pip --platform tags per Blender platform (pip widens macOS tags to older releases, not manylinux ones)."""


def pins(python):
    """{name: 'name==version'} of deps/wheels.txt + deps/engine.txt whose markers hold for ``python``."""
    from packaging.markers import Marker

    found = {}
    for name in ("wheels.txt", "engine.txt"):
        for line in open(os.path.join(ROOT, "deps", name)):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            requirement, _, marker = line.partition(";")
            if marker and not Marker(marker).evaluate({"python_version": python}):
                continue
            found[requirement.split("==")[0].strip().lower()] = requirement.strip()
    return found


def _pip_download(pin, python, abi, platforms, target):
    command = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--quiet",
        "--no-deps",
        "--only-binary=:all:",
        "--python-version",
        python,
        "--dest",
        target,
    ]
    if platforms:
        command += ["--implementation", "cp", "--abi", abi]
        for tag in platforms:
            command += ["--platform", tag]
    return subprocess.run(command + [pin], capture_output=True, text=True)


def _pure_wheel(pin, target):
    """The file name of the pin's py3-none-any wheel (moved into target), or None for platform wheels (pip, asked
    without a platform, fetches this machine's wheel then: into a scratch folder, so it never reaches a zip)."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        result = _pip_download(pin, "3.11", None, None, scratch)
        found = [w for w in os.listdir(scratch) if pin_from_wheel(w).lower() == pin.lower() and w.endswith("-any.whl")]
        if result.returncode != 0 or not found:
            return None
        shutil.move(os.path.join(scratch, found[0]), os.path.join(target, found[0]))
        return found[0]


def resolve_wheels():
    """Download every pinned wheel for every (Python, platform) Blender ships and rewrite the manifest's
    `wheels = [...]` (run after changing deps/; `build` then fetches exactly those files)."""
    target = os.path.join(ROOT, "wheels")
    os.makedirs(target, exist_ok=True)
    wanted = set()
    platforms = manifest()["platforms"]
    for python in PYTHONS:
        abi = "cp" + python.replace(".", "")
        for pin in pins(python).values():
            pure = _pure_wheel(pin, target)
            if pure:
                wanted.add(pure)
                continue
            for platform in platforms:
                result = _pip_download(pin, python, abi, PLATFORM_TAGS[platform], target)
                matching = [
                    w
                    for w in os.listdir(target)
                    if pin_from_wheel(w).lower() == pin.lower() and f"-{abi}-" in w and _wheel_platform(w) == platform
                ]
                if result.returncode != 0 or not matching:
                    print(
                        f"no {pin} wheel for Python {python} on {platform}: that platform's zip will not "
                        f"offer Python {python}",
                        file=sys.stderr,
                    )
                    continue
                wanted |= set(matching)
    lines = "".join(f'  "./wheels/{w}",\n' for w in sorted(wanted))
    path = os.path.join(ROOT, "blender_manifest.toml")
    text = open(path).read()
    text = re.sub(r"wheels = \[\n(.*?)\]", lambda m: "wheels = [\n" + lines + "]", text, count=1, flags=re.S)
    open(path, "w").write(text)
    print(f"{len(wanted)} wheels written to blender_manifest.toml")


def _wheel_platform(filename):
    """The Blender platform of a wheel file name ('any' for pure wheels)."""
    tag = filename[:-4].split("-")[-1]
    for platform, (system, arch) in {
        "linux-x64": ("manylinux", "x86_64"),
        "macos-x64": ("macosx", "x86_64"),
        "macos-arm64": ("macosx", "arm64"),
        "windows-x64": ("win", "amd64"),
    }.items():
        if any(part.startswith(system) and part.endswith(arch) for part in tag.split(".")):
            return platform
    return tag


def _download(wheel, target):
    """pip-download exactly this wheel file (its Python and platform tags passed on for platform wheels)."""
    name, version, python, abi, platform = os.path.basename(wheel)[:-4].split("-")[:5]
    version_of_tag = f"{python[2]}.{python[3:]}" if python.startswith("cp") else "3.11"
    platforms = None if platform == "any" else platform.split(".")
    result = _pip_download(pin_from_wheel(wheel), version_of_tag, abi, platforms, target)
    if result.returncode != 0:
        sys.exit(f"pip could not download {os.path.basename(wheel)}:\n{result.stderr}")


def fetch_wheels():
    """Download the manifest's wheels into wheels/ and remove any other file there: Blender's extension tool packs
    the whole folder into every zip, so a stray wheel would ship."""
    wanted = [os.path.normpath(os.path.join(ROOT, w)) for w in manifest().get("wheels", [])]
    folder = os.path.join(ROOT, "wheels")
    os.makedirs(folder, exist_ok=True)
    for name in os.listdir(folder):
        if os.path.join(folder, name) not in wanted:
            os.remove(os.path.join(folder, name))
    for wheel in wanted:
        if not os.path.exists(wheel):
            _download(wheel, os.path.join(ROOT, "wheels"))
    still = [w for w in wanted if not os.path.exists(w)]
    if still:
        sys.exit(f"pip did not produce the wheels the manifest names: {still}")
    listed = {}
    for wheel in wanted:
        python = os.path.basename(wheel)[:-4].split("-")[2]
        for version in PYTHONS:
            if python.startswith("py") or python == "cp" + version.replace(".", ""):
                listed.setdefault(version, set()).add(pin_from_wheel(wheel).lower())
    for version in PYTHONS:
        pinned = {p.lower() for p in pins(version).values()}
        if pinned != listed.get(version, set()):
            sys.exit(
                f"deps/wheels.txt + deps/engine.txt (Python {version}) and blender_manifest.toml disagree:\n"
                f"  deps:     {sorted(pinned)}\n  manifest: {sorted(listed.get(version, set()))}\n"
                "run `python tools/build.py resolve` after changing deps/"
            )


def zip_paths():
    """One zip per platform (`--split-platforms`): dist/voxel_optics-<version>-<platform>.zip."""
    m = manifest()
    return {
        p: os.path.join(ROOT, "dist", f"{m['id']}-{m['version']}-{p.replace('-', '_')}.zip") for p in m["platforms"]
    }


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
    subprocess.run(
        extension_tool()
        + ["build", "--split-platforms", "--source-dir", ROOT, "--output-dir", os.path.join(ROOT, "dist")],
        check=True,
    )
    missing = [p for p in zip_paths().values() if not os.path.exists(p)]
    if missing:
        sys.exit(f"the extension tool did not write {missing}; dist/ holds {os.listdir(os.path.join(ROOT, 'dist'))}")
    import prebuilt_kernel  # the engine's kernel, compiled for the zip of this platform (engine/prebuilt.py)

    prebuilt_kernel.add_to_zip(zip_path(), PYTHONS)
    print(zip_path())


def validate():
    if not os.path.exists(zip_path()):
        build()
    for path in zip_paths().values():
        subprocess.run(extension_tool() + ["validate", path], check=True)


def repo(folder=None, zips=None):
    """A static extension repository in ``folder`` (default dist/repo): ``zips`` (default every built zip) and the
    listing Blender's own `server-generate` writes over them (index.json, index.html). Serve the folder over
    HTTP(S), or give Blender its file:// URL (Preferences › Get Extensions › Repositories › Add Remote
    Repository); Blender then offers each newer version as an update. Returns the folder."""
    folder = os.path.abspath(folder or os.path.join(ROOT, "dist", "repo"))
    zips = list(zips) if zips is not None else list(zip_paths().values())
    missing = [z for z in zips if not os.path.exists(z)]
    if missing:
        sys.exit(f"no built zip {missing}: run `make build` first")
    os.makedirs(folder, exist_ok=True)
    for old in glob.glob(os.path.join(folder, "*.zip")):
        os.remove(old)
    for path in zips:
        target = os.path.join(folder, os.path.basename(path))
        try:
            os.link(path, target)  # the same bytes, no copy, where dist/ and the folder share a file system
        except OSError:
            import shutil

            shutil.copyfile(path, target)
    subprocess.run(extension_tool() + ["server-generate", "--repo-dir", folder, "--html"], check=True)
    print(os.path.join(folder, "index.json"))
    return folder


if __name__ == "__main__":
    command = sys.argv[1] if len(sys.argv) > 1 else "build"
    if command == "repo":
        repo(sys.argv[2] if len(sys.argv) > 2 else None)
    else:
        {"build": build, "validate": validate, "resolve": resolve_wheels}[command]()
