"""Import speed and memory: core.io.read + core.vdb.write_vdb of each shared volume at full resolution."""

import os

from ..runner import VOLUMES, run_probe

NAME = "import_io"
ORDER = 1
SUMMARY = False  # its table is summary.md's "Import" section, not part of the speed-against-error headline


def _probe(ctx, path, use_tracemalloc):
    out = os.path.join(ctx.work_dir, "probe.vdb")
    return run_probe("bench.import_probe", path, out, *(["--tracemalloc"] if use_tracemalloc else []))


def run(ctx):
    rows = []
    for name in sorted(os.listdir(VOLUMES)):
        path = os.path.join(VOLUMES, name)
        timed = _probe(ctx, path, use_tracemalloc=False)
        if not ctx.quick:
            timed["tracemalloc_peak_mb"] = _probe(ctx, path, use_tracemalloc=True)["tracemalloc_peak_mb"]
        total = timed["read_seconds"] + timed["write_seconds"]
        timed.update(
            kind="import", case=NAME, voxels_per_second=timed["voxels"] / total, file_mb=os.path.getsize(path) / 2**20
        )
        ctx.log(
            f"{name}: {timed['shape']} {timed['dtype']}, read {timed['read_seconds']:.2f} s + write "
            f"{timed['write_seconds']:.2f} s = {timed['voxels_per_second'] / 1e6:.1f} Mvoxel/s, peak RSS +"
            f"{timed['peak_rss_delta_mb']:.0f} MB"
        )
        rows.append(timed)
    ctx.note(
        "one fresh process per file and measurement (python -m bench.import_probe); time and peak RSS from a "
        "run without tracemalloc, the tracemalloc peak (numpy/Python allocations only) from a second run"
    )
    return rows
