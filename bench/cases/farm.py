"""Batch renders on a Dask LocalCluster (tools/farm.py): a 24-frame turntable of the MRI head on 1 and 2 workers of
these cores, beside one batch process (tools/render_spec.py) in the same run; the speed-up is over that process."""

import json
import os
import subprocess
import sys
import time

from ..runner import ROOT

NAME = "farm"
ORDER = 3
SUMMARY = False  # a table of its own, not part of the speed-against-error headline

SPEC = os.path.join(ROOT, "sample_data", "specs", "mri_head_turntable.json")
QUICK_LOOK = ["--resolution", "256", "256", "--samples", "16"]


def _cores():
    return os.cpu_count() or 1


def runs():
    """(label, command, workers, threads per worker); one process first: the baseline of the speed-up. One worker
    of one thread is the baseline of the scaling with workers."""
    cores = _cores()
    return (
        ("one process", [sys.executable, os.path.join(ROOT, "tools", "render_spec.py")], None, cores),
        (f"farm, 1 worker × {cores} threads", "farm", 1, cores),
        ("farm, 1 worker × 1 thread", "farm", 1, 1),
        (f"farm, {cores} workers × 1 thread", "farm", cores, 1),
    )


def run(ctx):
    rows = []
    frames = ["--frames", "6"] if ctx.quick else []
    user_dir = os.path.join(ctx.work_dir, "farm-user")
    for label, command, workers, threads in runs():
        out = os.path.join(ctx.work_dir, f"farm-{len(rows)}")
        if command == "farm":
            report = os.path.join(out, "report.json")
            argv = [sys.executable, os.path.join(ROOT, "tools", "farm.py"), SPEC, "--workers", str(workers)]
            argv += ["--threads-per-worker", str(threads), "--frames-per-task", "2", "--report", report]
        else:
            argv, report = [*command, SPEC], None
        argv += [*QUICK_LOOK, *frames, "--output-dir", os.path.join(out, "images"), "--user-dir", user_dir]
        started = time.perf_counter()
        env = dict(os.environ, VOXEL_OPTICS_COMPILE_AHEAD="0")  # Cycles only: no kernel compiling beside it
        done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
        seconds = time.perf_counter() - started
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
        row = {"kind": "farm", "case": NAME, "run": label, "workers": workers, "threads": threads}
        row.update(seconds=seconds, frames=len(os.listdir(os.path.join(out, "images"))) // 2)
        if report:
            job = json.load(open(report))
            attempts = [task["attempts"][-1] for task in job["tasks"]]
            row.update(
                job_seconds=job["seconds"],
                tasks=len(attempts),
                scenes_built=sum(a["scene"] == "built" for a in attempts),
                input_mib_read=sum(a["input_bytes_read"] for a in attempts) / 2**20,
            )
        rows.append(row)
        ctx.log(f"{label}: {row['frames']} frames in {seconds:.1f} s")
    single = next(row for row in rows if row["workers"] == 1 and row["threads"] == 1)
    for row in rows:
        row["speedup"] = rows[0]["seconds"] / row["seconds"]
        row["scaling"] = single["seconds"] / row["seconds"]
    ctx.note(
        f"{rows[0]['frames']} frames of sample_data/specs/mri_head_turntable.json at 256² px, 16 samples (Cycles), "
        f"on {_cores()} cores; each run a fresh command from start to exit (the farm's: the LocalCluster, each "
        "worker's Blender, 2 frames a task); the user folder is shared, so the extension is installed once"
    )
    return rows


def summary(rows):
    from ..metrics import markdown_table

    table = [
        [
            r["run"],
            f"{r['workers'] or '–'} × {r['threads']}",
            f"{r['seconds']:.1f} s",
            f"{r['seconds'] / r['frames']:.2f} s",
            f"{r['speedup']:.2f}×",
            f"{r['scaling']:.2f}×",
            f"{r.get('scenes_built', 1)} ({r.get('input_mib_read', 0):.1f} MiB)" if "tasks" in r else "1",
        ]
        for r in rows
    ]
    header = ["run", "workers × threads", "wall", "per frame", "vs one process", "vs 1 worker × 1 thread"]
    header.append("scenes built (input read)")
    return markdown_table(header, table)


def plot(ctx, rows):
    from ..plot import _matplotlib

    plt = _matplotlib()
    if plt is None:
        return None
    figure, axis = plt.subplots(figsize=(6.0, 2.8), dpi=120)
    labels = [r["run"] for r in rows]
    axis.barh(labels, [r["seconds"] for r in rows], color=["#7f7f7f", "#1f77b4", "#aec7e8", "#ff7f0e"][: len(rows)])
    for y, r in enumerate(rows):
        axis.text(r["seconds"], y, f" {r['seconds']:.0f} s ({r['speedup']:.2f}×)", va="center", fontsize=8)
    axis.invert_yaxis()
    axis.set_xlabel("wall seconds, start to exit")
    axis.set_title(f"{rows[0]['frames']}-frame turntable, {_cores()} cores", fontsize=9)
    axis.set_xlim(0, max(r["seconds"] for r in rows) * 1.35)
    figure.tight_layout()
    name = f"{NAME}.png"
    figure.savefig(os.path.join(ctx.results_dir, name))
    plt.close(figure)
    return name
