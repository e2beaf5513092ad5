"""Makes the repository importable as the package `voxel_optics` without running its __init__.py."""
import os
import sys
import types

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED_DATA = os.path.join(os.path.dirname(ROOT), "shared", "data")

if "voxel_optics" not in sys.modules:
    package = types.ModuleType("voxel_optics")
    package.__path__ = [ROOT]
    package.__file__ = os.path.join(ROOT, "__init__.py")
    sys.modules["voxel_optics"] = package
