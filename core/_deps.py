"""Finds the optional compiled libraries core/ uses (OpenVDB, OpenImageIO) without importing bpy."""
import glob
import importlib
import os
import sys


def _bundled_site_packages():
    """Blender's own site-packages inside an installed bpy wheel, or beside a blender binary."""
    found = []
    for entry in list(sys.path):
        found += glob.glob(os.path.join(entry, "bpy", "*", "python", "lib", "python3*", "site-packages"))
    here = os.path.dirname(sys.executable)
    found += glob.glob(os.path.join(here, "..", "lib", "python3*", "site-packages"))
    return [p for p in found if os.path.isdir(p)]


def _import_first(names):
    errors = []
    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError as exc:
            errors.append(f"{name}: {exc}")
    return errors


def _load(names, what):
    result = _import_first(names)
    if not isinstance(result, list):
        return result
    for path in _bundled_site_packages():
        if path not in sys.path:
            sys.path.append(path)
    result = _import_first(names)
    if not isinstance(result, list):
        return result
    raise ImportError(
        f"{what} is not importable (tried {', '.join(names)}): {'; '.join(result)}. "
        "Inside Blender call bpy.utils.expose_bundled_modules() first; outside Blender install "
        "the bpy wheel (pip install bpy==5.0.1), whose bundled modules are found automatically."
    )


def openvdb():
    """The OpenVDB Python module: `openvdb` (Blender 4.4+) or `pyopenvdb` (Blender 4.2/4.3)."""
    return _load(["openvdb", "pyopenvdb"], "OpenVDB")


def oiio():
    """Blender's OpenImageIO Python module."""
    return _load(["OpenImageIO"], "OpenImageIO")
