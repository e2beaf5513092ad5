"""The engine's methods side by side (core.modes.METHODS): ray casting, shear-warp and splatting on the MRI head, the
chest CT and an analytic blob, at an axis-aligned view, 30° and 45° (where slices are most oblique), time and error
against a truth rendered in the same run.

Truth: the engine's ray casting at a quarter-voxel step with early termination at 0.9999 (the kernel renders what
core.reference renders, to ~1e-6 RMSE; tests/core/test_kernel.py), for every method of the same mode and view.
Ray casting at one voxel is the baseline: each row's ``speed_vs_ray_casting`` is its time over ray casting's in the
same run (these machines are shared)."""

import os
import statistics
import time

import numpy as np

from ..runner import VOLUMES

NAME = "methods"
ORDER = 42
SUMMARY = False  # its own table
BASELINE = "RAY_CASTING"
METHODS = ("RAY_CASTING", "SHEAR_WARP", "SPLATTING")
MODES = ("EMISSION_ABSORPTION", "MIP")
VIEWS = (("aligned", 0.0, 0.0), ("30°", 30.0, 20.0), ("45°", 45.0, 0.0))
DATASETS = (("mri_head", "mri_head_colin27.nii.gz", None), ("ct_chest", "ct_chest_lung1.nrrd", "ct_bone"))
RESOLUTION = 512
"""Pixels a side (quick: the bench's own): shear-warp's and splatting's work grows with the voxels, ray casting's with
the pixels, so the comparison is made at the size of a real image."""
TRUTH_STEP = 0.25
REPEATS = 3


def _blob(ctx):
    analytic = ctx.vo("core.analytic")
    data, affine = analytic.gaussian_volume(n=96, spacing_mm=1.0, width_mm=12.0, peak=1.0, center_mm=(6.0, -4.0, 3.0))
    return ctx.import_array("blob", data, affine)


def _timed(function, repeats):
    walls, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        walls.append(time.perf_counter() - started)
    return statistics.median(walls), result


def run(ctx):
    kernel = ctx.vo("engine.kernel")
    repeats = 1 if ctx.quick else REPEATS
    rows, pictures = [], {}
    for label, file_name, preset in DATASETS + (("blob", None, "blob"),):
        ctx.clean_scene()
        if file_name is None:
            obj = _blob(ctx)
        else:
            options = {"downsample": 4} if ctx.quick else {}
            obj = ctx.import_volume(os.path.join(VOLUMES, file_name), **options)
        if preset not in (None, "blob"):
            ctx.set_transfer_function(obj, ctx.vo("core.transfer_presets").preset(preset))
        inputs = ctx.reference_inputs(obj)
        scene = kernel.prepare(inputs.data, inputs.index_to_world, inputs.tf, voxel_size=inputs.voxel_size)
        size = ctx.resolution if ctx.quick else RESOLUTION
        ctx.note(f"{label}: grid {inputs.data.shape}, TF {inputs.tf.name!r}, {size}² px")
        for view, azimuth, elevation in VIEWS:
            ctx.frame_camera(azimuth=azimuth, elevation=elevation)
            if not ctx.quick:
                ctx.scene.render.resolution_x = ctx.scene.render.resolution_y = RESOLUTION
            camera = ctx.core_camera()
            for mode in MODES:
                truth = kernel.render(scene, camera, mode, step_voxels=TRUTH_STEP, early_termination=0.9999)[0]
                baseline = None
                for method in METHODS:
                    options = {"method": method}
                    if method == "RAY_CASTING":
                        options["step_voxels"] = 1.0
                    kernel.render(scene, camera, mode, **options)  # warm: tables, slices, spans
                    seconds, (image, _, stats) = _timed(lambda: kernel.render(scene, camera, mode, **options), repeats)
                    baseline = seconds if method == "RAY_CASTING" else baseline
                    errors = ctx.errors(image, truth)
                    rows.append(
                        dict(
                            case=NAME,
                            dataset=label,
                            view=view,
                            mode=mode,
                            renderer="engine",
                            curve=f"{label} {mode.lower()} {method.lower()}",
                            method=method,
                            setting=view,
                            seconds=seconds,
                            speed_vs_ray_casting=baseline / seconds,
                            samples=stats["samples"],
                            **errors,
                        )
                    )
                    ctx.log(f"{label} {view} {mode} {method}: {seconds:.3f} s, RMSE {errors['rmse']:.2e}")
                    if label == "mri_head" and view == "30°":
                        pictures[mode, method] = image
    strips = [
        np.concatenate([pictures[mode, m] for m in METHODS], axis=1) for mode in MODES if (mode, METHODS[0]) in pictures
    ]
    if strips:
        ctx.save_image("methods_mri_head", np.concatenate(strips, axis=0))
    return rows


def summary(rows):
    lines = [
        "| dataset | view | mode | method | s | × ray casting's speed | RMSE |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['view']} | {r['mode']} | {r['method']} | {r['seconds']:.3f} | "
            f"{r['speed_vs_ray_casting']:.2f} | {r['rmse']:.2e} |"
        )
    return "\n".join(lines)


COLOURS = {"RAY_CASTING": "#1f77b4", "SHEAR_WARP": "#ff7f0e", "SPLATTING": "#2ca02c"}
MARKERS = {"aligned": "o", "30°": "s", "45°": "^"}


def plot(ctx, rows):
    """Time against error, one panel per dataset and mode: colour the method, marker the view."""
    from ..plot import _matplotlib

    plt = _matplotlib()
    if plt is None:
        return None
    from matplotlib import ticker

    datasets = list(dict.fromkeys(r["dataset"] for r in rows))
    figure, axes = plt.subplots(len(MODES), len(datasets), figsize=(3.4 * len(datasets), 2.9 * len(MODES)), dpi=110)
    for i, mode in enumerate(MODES):
        for j, dataset in enumerate(datasets):
            axis = axes[i][j]
            for r in rows:
                if r["mode"] == mode and r["dataset"] == dataset:
                    axis.scatter(r["seconds"], r["rmse"], color=COLOURS[r["method"]], marker=MARKERS[r["view"]], s=30)
            axis.set_xscale("log")
            axis.set_yscale("log")
            axis.set_title(f"{dataset}, {mode.lower()}", fontsize=9)
            axis.tick_params(labelsize=7)
            for which in (axis.xaxis, axis.yaxis):
                which.set_minor_formatter(ticker.NullFormatter())
            axis.grid(True, which="both", alpha=0.3)
            if i == len(MODES) - 1:
                axis.set_xlabel("seconds per render", fontsize=8)
            if j == 0:
                axis.set_ylabel("RMSE against the truth", fontsize=8)
    handles = [plt.Line2D([], [], color=c, marker="o", linestyle="", label=m.lower()) for m, c in COLOURS.items()]
    handles += [plt.Line2D([], [], color="grey", marker=k, linestyle="", label=v) for v, k in MARKERS.items()]
    figure.legend(handles=handles, loc="lower center", ncol=6, fontsize=8, frameon=False)
    figure.tight_layout(rect=(0, 0.05, 1, 1))
    name = f"{NAME}.png"
    figure.savefig(os.path.join(ctx.results_dir, name))
    plt.close(figure)
    return name
