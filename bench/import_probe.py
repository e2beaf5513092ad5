"""Measures one file's import in a fresh process: core.io.read + core.vdb.write_vdb at full resolution.

`python -m bench.import_probe FILE OUT.vdb [--tracemalloc]` prints one JSON object: seconds of each step, voxels,
peak resident memory above the process's resident size before reading (VmHWM − VmRSS of /proc/self/status, so
every allocation counts, OpenVDB's C++ included; getrusage's ru_maxrss is not used because after fork + exec
it still holds the parent's — Blender's — resident size), and with --tracemalloc the peak of memory traced
by tracemalloc (Python and numpy allocations only; slower, so its times are not the ones reported).
No Blender: the repository is imported as the package `voxel_optics` (as tests/conftest.py does).
"""

import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _package(*names):
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import source_package

    return source_package.modules(*(names or ("core.io", "core.vdb")))


def _status_kb(field):
    """A VmRSS / VmHWM line of /proc/self/status, in kB."""
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def main(argv):
    path, out_path = argv[0], argv[1]
    use_tracemalloc = "--tracemalloc" in argv
    core_io, core_vdb = _package()
    core_vdb._deps.openvdb()
    import numpy as np

    if use_tracemalloc:
        import tracemalloc

        tracemalloc.start()
    rss_before = _status_kb("VmRSS")
    started = time.perf_counter()
    volume = core_io.read(path)
    read_seconds = time.perf_counter() - started
    scale = scene_units_per_mm(volume.mean_spacing)
    started = time.perf_counter()
    report = core_vdb.write_vdb(volume, out_path, scene_units_per_mm=scale)
    write_seconds = time.perf_counter() - started
    peak_kb = _status_kb("VmHWM")
    result = {
        "file": os.path.basename(path),
        "shape": list(volume.shape),
        "dtype": volume.data.dtype.name,
        "voxels": int(np.prod(volume.shape)),
        "read_seconds": read_seconds,
        "write_seconds": write_seconds,
        "scene_units_per_mm": scale,
        "active_voxels": report.get("active_voxel_count"),
        "vdb_mb": os.path.getsize(out_path) / 2**20,
        "data_mb": volume.data.nbytes / 2**20,
        "peak_rss_delta_mb": max(peak_kb - rss_before, 0) / 1024.0,
        "rss_before_mb": rss_before / 1024.0,
    }
    if use_tracemalloc:
        import tracemalloc

        result["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    os.remove(out_path)
    print(json.dumps(result))
    return 0


def scene_units_per_mm(mean_spacing_mm):
    """The import operator's automatic scale (core.spec.automatic_scale)."""
    return _package("core.spec")[0].automatic_scale(mean_spacing_mm)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
