"""The compiled half of the Voxel Optics kernel: one numba ray loop for every optical mode, the light pass,
macrocells; engine/kernel.py is the Python half and the only importer (it chooses numba's cache folder first).

    layout    numba options, the mode and classification codes (core/modes.py), the named records every
              function reads (Settings, Shading, View, Grid, Cells, Tables; Ray, Dda, Lights)
    sampling  the trilinear stencil, values, gradients, TF tables, lighting
    rays      camera rays, clipping, the per-pixel phase, the macrocell DDA (a Dda state)
    segments  the classification of one segment (post, mean extinction, Ψ, pre-integration)
    trace     MIP/MINIP's walk, skipping, one function per event, the trace of one ray, the parallel entry
              points run, macrocells, camera_rays
    methods   shear-warp and splatting (engine/methods.py is their Python half)

Everything is plain data in, plain data out: float32 grids and tables in records of fixed field types
(layout.make), so that one compiled specialisation serves every mode and every scene (one signature per
grid storage type, cached on disk). The semantics are core.reference's (core.march walks, core.composite
composites); see engine/kernel.py for the formulas.

numba caches each function by its own file: a function that inlines helpers from another file is not
recompiled when only the helper's file changes, so engine/kernel.py keeps the cache in a folder named by
SOURCE_DIGEST, the digest of every file here.
"""

import os

from ..compile_ahead import source_digest

try:
    import numba  # noqa: F401  (imported first so that a missing numba says what to install)
except ImportError as error:  # pragma: no cover - exercised only without numba
    raise ImportError(
        "The Voxel Optics render engine needs numba (and llvmlite): install the pins in deps/engine.txt, "
        f"e.g. `pip install numba==0.61.2 llvmlite==0.44.0` ({error})"
    ) from error

FOLDER = os.path.dirname(os.path.abspath(__file__))


SOURCE_DIGEST = source_digest(FOLDER)
CACHE_DIR = os.path.join(
    numba.core.config.CACHE_DIR or os.path.join(FOLDER, "__pycache__"), f"voxel-optics-kernel-{SOURCE_DIGEST}"
)
"""Where the compiled functions are cached: numba's cache folder in force (engine/kernel.configure_cache_dir)
or this folder's __pycache__, then one folder per version of these sources."""

_previous, numba.core.config.CACHE_DIR = numba.core.config.CACHE_DIR, CACHE_DIR  # read when each @njit is made
try:
    from . import methods  # noqa: E402, F401  (shear-warp and splatting)
    from .layout import *  # noqa: E402, F403  (the parameter layout engine/kernel.py fills)
    from .trace import camera_rays, macrocells, run  # noqa: E402, F401
finally:
    numba.core.config.CACHE_DIR = _previous
