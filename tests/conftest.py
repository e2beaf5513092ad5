"""Makes the repository importable as the package `voxel_optics` without running its __init__.py."""

import os
import sys

os.environ.setdefault("VOXEL_OPTICS_STRICT_READERS", "1")  # core.io.read: a TypeError in a reader is a bug, not a file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED_DATA = os.path.join(os.path.dirname(ROOT), "shared", "data")

sys.path.insert(0, os.path.join(ROOT, "tools"))
import source_package  # noqa: E402

source_package.install()
