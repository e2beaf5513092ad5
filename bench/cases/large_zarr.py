"""Data larger than memory: a synthetic OME-Zarr of 33.6 GiB raw voxels (bench/large_zarr_store.py) on this 24 GiB
machine, rendered through the Import operator with the level the camera needs, a crop box at full resolution and
a cutting plane, each in a fresh process whose peak memory is measured (opt-in: `make bench-large`)."""

import os
import shutil
import time

from .. import large_zarr_store
from ..runner import run_probe

NAME = "large_zarr"
ORDER = 90
OPT_IN = True  # runs only when named: `make bench-large` (= python -m bench --only large_zarr)
SUMMARY = False
PEAK_LIMIT_MIB = 4096
FREE_SPACE_MARGIN = 1.5
"""The store takes about half its raw size on disk (measured 2× blosc-zstd, the cell's corners unwritten): the
bench starts only with this many times that free."""

RUNS = (
    ("whole cell, level from the camera (budget 128 M voxels)", {"resolution": 512}),
    ("whole cell, budget 300 M voxels, 1024²", {"resolution": 1024, "max_voxels": 300_000_000}),
    ("crop 384³ at level 0 (full resolution)", {"resolution": 512, "crop": (0.427, 0.573)}),
    ("whole cell cut in half by a plane", {"resolution": 512, "plane": True}),
)


def _arguments(options, size):
    args = ["--resolution", str(options["resolution"])]
    if options.get("max_voxels"):
        args += ["--max-voxels", str(options["max_voxels"])]
    if options.get("crop"):  # fractions of the cell's width, the same box on every axis
        lo, hi = (round(f * size) for f in options["crop"])
        args += ["--crop", *map(str, (lo, hi) * 3)]
    if options.get("plane"):
        args.append("--plane")
    return args


def run(ctx):
    store = os.path.join(ctx.work_dir, "large.ome.zarr")
    size = large_zarr_store.QUICK_SIZE if ctx.quick else large_zarr_store.SIZE  # (--quick: a small cell, to try)
    raw = large_zarr_store.raw_bytes(size)
    needed = raw / 2 * FREE_SPACE_MARGIN
    free = shutil.disk_usage(ctx.work_dir).free
    if free < needed:
        raise RuntimeError(
            f"the large OME-Zarr needs about {needed / 2**30:.0f} GiB free in {ctx.work_dir}, found "
            f"{free / 2**30:.0f} GiB: free some space (or set TMPDIR to a larger disk)"
        )
    started = time.perf_counter()
    try:
        made = large_zarr_store.write(
            store,
            size,
            workers=os.cpu_count() or 2,
            progress=lambda done, total: ctx.log(f"writing chunk {done} of {total}"),
        )
        written = time.perf_counter() - started
        ctx.log(
            f"store: {raw / 2**30:.1f} GiB raw at level 0 in {large_zarr_store.LEVELS} "
            f"levels, {made['chunks_written']} of {made['chunks']} chunks written, {made['disk_bytes'] / 2**30:.1f} "
            f"GiB on disk, in {written:.0f} s"
        )
        rows = []
        for n, (label, options) in enumerate(RUNS):
            out = os.path.join(ctx.results_dir, f"large_zarr_{n}.png")
            user_dir = os.path.join(ctx.work_dir, "large-user")
            timed = run_probe("bench.large_zarr_probe", user_dir, store, out, *_arguments(options, size), timeout=1800)
            timed.update(
                kind="large_zarr",
                case=NAME,
                run=label,
                raw_gib=round(raw / 2**30, 2),
                disk_gib=round(made["disk_bytes"] / 2**30, 2),
                store_chunks_written=made["chunks_written"],
                store_chunks=made["chunks"],
                store_write_seconds=round(written, 1),
                peak_within_limit=timed["peak_rss_mib"] <= PEAK_LIMIT_MIB,
                image_path=os.path.relpath(out, ctx.results_dir),
            )
            ctx.log(
                f"{label}: level {timed['level']} {timed['shape']}, {timed['chunks_read']} of "
                f"{timed['chunks_in_level']} chunks read ({timed['bytes_read'] / 2**20:.0f} MiB), "
                f"{timed['chunks_skipped']} cut away; import {timed['import_seconds']} s, render "
                f"{timed['render_seconds']} s; peak {timed['peak_rss_mib']:.0f} MiB"
            )
            rows.append(timed)
    finally:
        large_zarr_store.remove(store)
    ctx.note(
        "one fresh bpy process per row (python -m bench.large_zarr_probe): install the zip, set the resolution, "
        "import the store with the Import operator (it frames the camera and reads the level the camera needs, at "
        "most the voxel budget), engine EA at Standard; peak = the process's peak resident memory (VmHWM of "
        "/proc/self/status), Blender included; the store is made first (its chunks in worker processes) and "
        "deleted afterwards"
    )
    return rows


def summary(rows):
    lines = [
        "| run | level | voxels read | chunks read | MiB read | import s | render s | peak MiB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        region = row["region"]
        shape = " × ".join(str(hi - lo) for lo, hi in region)
        lines.append(
            f"| {row['run']} | {row['level']} | {shape} | {row['chunks_read']} / {row['chunks_in_level']} "
            f"| {row['bytes_read'] / 2**20:.0f} | {row['import_seconds']} | {row['render_seconds']} "
            f"| {row['peak_rss_mib']:.0f} |"
        )
    return "\n".join(lines)


def plot(ctx, rows):
    return None
