"""A time series (core.io.series, core.sequence): six frames of the MRI head (4 mm) as one file per frame, played by
each renderer — seconds per frame after the first, the first frame's, and the error of a later frame against the
reference of that frame's own values (so a renderer showing a stale frame is caught)."""

import os
import statistics

import numpy as np

from ..runner import VOLUMES

NAME = "time_series"
ORDER = 9
SUMMARY = False  # a feature's own table, not part of the speed-against-error headline
FRAMES = 6
CHECKED_FRAME = 4
STRIP_FRAMES = (1, 3, 6)
"""The engine's renders of these frames make results/time_series_frames.png."""
RENDERERS = {"VOXEL_OPTICS": {}, "CYCLES": {"samples": 16}, "EEVEE": {}, "OSL": {}}


def _frames(ctx):
    """The series' files (frame f: the head's values × (0.5 + 0.15 f)) and their arrays."""
    head = ctx.vo("core.io").read(os.path.join(VOLUMES, "mri_head_colin27.nii.gz"), downsample=4)
    folder = os.path.join(ctx.work_dir, "series")
    os.makedirs(folder, exist_ok=True)
    arrays = []
    for f in range(1, FRAMES + 1):
        values = (head.data.astype(np.float32) * (0.5 + 0.15 * f)).astype(np.float32)
        np.savez(os.path.join(folder, f"head_{f}.npz"), volume=values, affine=head.affine)
        arrays.append(values)
    return os.path.join(folder, "head_*.npz"), arrays


def run(ctx):
    pattern, arrays = _frames(ctx)
    obj = ctx.import_volume(pattern)
    ctx.frame_camera(azimuth=30.0, elevation=20.0)
    scene = ctx.scene
    rows, strip = [], []
    for renderer, extra in RENDERERS.items():
        ctx.set_mode(obj, "EMISSION_ABSORPTION", renderer, "STANDARD")
        ctx.pixel_centres()
        if "samples" in extra:
            scene.cycles.samples = extra["samples"]
        if renderer == "OSL":
            ctx.vo("nodes.osl_material").apply_osl_render_settings(scene, samples=1, pixel_centres=True)
        seconds, checked = [], None
        for frame in range(1, FRAMES + 1):
            scene.frame_set(frame)
            image, took = ctx.render_blender(name=f"{renderer}-{frame}")
            seconds.append(took)
            if frame == CHECKED_FRAME:
                checked = image
            if renderer == "VOXEL_OPTICS" and frame in STRIP_FRAMES:
                strip.append((f"frame {frame}", image, f"frame {frame} (values × {0.5 + 0.15 * frame:.2f})"))
        inputs = ctx.reference_inputs(obj)
        frame_inputs = type(inputs)(arrays[CHECKED_FRAME - 1], inputs.index_to_world, inputs.tf, inputs.voxel_size)
        truth, info = ctx.converged(frame_inputs, ctx.core_camera(), "EMISSION_ABSORPTION")
        errors = ctx.errors(checked, truth)
        stale = ctx.errors(
            checked,
            ctx.converged(
                type(inputs)(arrays[0], inputs.index_to_world, inputs.tf, inputs.voxel_size),
                ctx.core_camera(),
                "EMISSION_ABSORPTION",
            )[0],
        )
        row = dict(
            case=NAME,
            kind="time_series",
            renderer=renderer.lower(),
            first_frame_seconds=seconds[0],
            seconds_per_frame=statistics.median(seconds[1:]),
            rmse_at_frame=errors["rmse"],
            rmse_against_frame_1=stale["rmse"],
            frame=CHECKED_FRAME,
        )
        ctx.log(
            f"{renderer}: first frame {seconds[0]:.2f} s, then {row['seconds_per_frame']:.2f} s per frame; frame "
            f"{CHECKED_FRAME} RMSE {errors['rmse']:.4f} (against frame 1's values {stale['rmse']:.4f})"
        )
        rows.append(row)
    if strip:
        ctx.save_strip("time_series_frames", strip)
    ctx.note(
        f"{FRAMES} frames of the MRI head at 4 mm {arrays[0].shape}, one .npz per frame (a pattern); "
        f"truth: {info['how']}"
    )
    return rows


def summary(rows):
    lines = [
        f"| renderer | first frame s | s per frame | RMSE at frame {CHECKED_FRAME} | RMSE against frame 1 |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['renderer']} | {r['first_frame_seconds']:.2f} | {r['seconds_per_frame']:.2f} "
            f"| {r['rmse_at_frame']:.4f} | {r['rmse_against_frame_1']:.4f} |"
        )
    return "\n".join(lines)


def plot(ctx, rows):
    return None
