"""Times the kernel on the MRI head (181×217×181 uint8) and the chest CT (512×512×48 int16) at 512×512, 1-voxel step.

Not a test (see _timing_notes.md); the benchmark harness in bench/ supersedes it.

Run: .venv/bin/python -m voxel_optics.engine._kernel_timing   (with the repo registered as voxel_optics,
e.g. `cd tests && ../.venv/bin/python -c "import conftest, runpy; runpy.run_module('voxel_optics.engine._kernel_timing', run_name='__main__')"`).
"""
import os
import sys
import time

import numpy as np

from ..core import io
from ..core.camera import Camera
from ..core.transfer import percentile_window, preset
from . import kernel

VOLUMES = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                       "shared", "data", "volumes")
HEAD = os.path.join(VOLUMES, "mri_head_colin27.nii.gz")
CHEST = os.path.join(VOLUMES, "ct_chest_lung1.nrrd")


def head_scene(path=HEAD, step_voxels=1.0):
    volume = io.read(path)
    if volume.modality == "CT" or path.endswith(".nrrd"):
        tf = preset("ct_skin_bone")
    else:
        tf = preset("mri_t1_head", percentile_window(volume.data))
    scene = kernel.prepare(volume.data, volume.affine, tf, step_voxels=step_voxels)
    centre = volume.affine[:3, :3] @ ((np.array(volume.shape) - 1) / 2) + volume.affine[:3, 3]
    return volume, tf, scene, centre


def head_camera(volume, centre, resolution=512, azimuth=30.0, elevation=15.0):
    """VTK's ResetCamera framing: 30° view angle, the bounding sphere of the cell box just fits."""
    radius = 0.5 * np.linalg.norm(volume.extent_mm())
    distance = radius / np.sin(np.radians(15.0))
    lens = 18.0 / np.tan(np.radians(15.0))  # 36 mm sensor fitted to the width: 30° across
    return Camera.orbit(centre, distance, azimuth, elevation, lens_mm=lens, resolution_x=resolution,
                        resolution_y=resolution, clip_start=1.0, clip_end=5000.0)


def best_of(function, repeats=7):
    best, result = np.inf, None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - started)
    return best, result


def main(argv=None):
    started = time.perf_counter()
    jit_seconds = kernel.warm_up()
    print(f"warm_up (JIT or cache load): {jit_seconds:.2f} s (process start to here {time.perf_counter() - started:.2f} s)")
    print("| volume | mode | skipping + termination | plain loop | samples (accelerated / plain) |")
    print("|---|---|---|---|---|")
    for path in (HEAD, CHEST):
        prepared = time.perf_counter()
        volume, tf, scene, centre = head_scene(path)
        prepared = time.perf_counter() - prepared
        camera = head_camera(volume, centre)
        name = f"{os.path.basename(path).split('.')[0]} {volume.shape} {volume.data.dtype} (read+prepare {prepared:.2f} s)"
        for mode in ("MIP", "EMISSION_ABSORPTION", "SHADED"):
            fast, (_, _, fast_stats) = best_of(lambda: kernel.render(scene, camera, mode))
            plain, (_, _, plain_stats) = best_of(lambda: kernel.render(scene, camera, mode, empty_space_skipping=False,
                                                                      early_termination=None))
            print(f"| {name} | {mode} | {fast:.3f} s | {plain:.3f} s | {fast_stats['samples'] / 1e6:.1f} M / "
                  f"{plain_stats['samples'] / 1e6:.1f} M |")
    print(f"threads {kernel.kernel_threads()}, image {camera.resolution_x}x{camera.resolution_y}")


if __name__ == "__main__":
    main(sys.argv[1:])
