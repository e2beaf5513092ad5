"""The first five minutes: install → first engine image, cold (the zip's kernel; compiled by workers; compiled in
Blender's process) and warm."""

import os

from ..runner import run_probe

NAME = "first_image"
ORDER = 2
SUMMARY = False  # its table is summary.md's own section, not part of the speed-against-error headline

RUNS = (
    ("cold, compiled in Blender (no workers)", "fresh", ["--no-workers"]),
    ("cold, compiled by workers (no shipped kernel)", "fresh", ["--no-prebuilt"]),
    ("cold (the zip's kernel)", "fresh", []),
    ("warm", "again", []),
)


def run(ctx):
    rows = []
    user_dir = None
    for label, folder, extra in RUNS:
        if folder == "fresh":
            user_dir = os.path.join(ctx.work_dir, f"first-image-user-{len(rows)}")
        out = os.path.join(ctx.work_dir, f"first-image-{len(rows)}.png")
        timed = run_probe("bench.first_image_probe", user_dir, out, *extra, timeout=900)
        timed.update(kind="first_image", case=NAME, run=label)
        ctx.log(
            f"{label}: install {timed['install_seconds']:.1f} s, import {timed['import_seconds']:.1f} s, "
            f"render {timed['render_seconds']:.1f} s: install → image {timed['install_to_image_seconds']:.1f} s "
            f"(kernel {timed['kernel_seconds']})"
        )
        rows.append(timed)
    ctx.note(
        "one fresh bpy process per run (python -m bench.first_image_probe): install the zip into a new user folder, "
        "import the MRI head with the defaults, frame, engine EA, render 960×540; 'warm' reuses the cold run's "
        "user folder; 'no workers' turns compiling ahead off (VOXEL_OPTICS_COMPILE_AHEAD=0), 'no shipped kernel' "
        "makes the workers compile rather than install the zip's (VOXEL_OPTICS_PREBUILT=0, as on a platform whose zip "
        "carries none)"
    )
    return rows


def summary(rows):
    from ..metrics import markdown_table

    table = [
        [
            r["run"],
            f"{r['install_seconds']:.1f} s",
            f"{r['import_seconds']:.1f} s",
            f"{r['render_seconds']:.1f} s",
            f"{r['install_to_image_seconds']:.1f} s",
            ", ".join(f"{k} {v:.1f} s" for k, v in sorted(r["kernel_seconds"].items())),
            ", ".join(f"{k}: {v}" for k, v in sorted(r.get("kernel", {}).items())),
        ]
        for r in rows
    ]
    header = [
        "run",
        "install + enable",
        "import + mode",
        "F12 → image",
        "install → image",
        "kernel wait/load",
        "kernel",
    ]
    return markdown_table(header, table)
