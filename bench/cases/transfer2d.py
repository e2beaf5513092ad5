"""2D transfer functions (core.transfer2d): Levoy's boundaries on the MRI head, the engine and the OSL ray-marcher
against the reference's 2D classification (converged), and what the second dimension costs the engine."""

import json
import os

from ..runner import VOLUMES

NAME = "transfer2d"
ORDER = 8
SUMMARY = False  # a feature's own table, not part of the speed-against-error headline
SETTINGS = {"VOXEL_OPTICS": ("STANDARD", "FINAL"), "OSL": ("STANDARD", "FINAL")}


def _render(ctx, obj, renderer, quality):
    ctx.set_mode(obj, "EMISSION_ABSORPTION", renderer, quality)
    ctx.pixel_centres()
    if renderer == "OSL":
        ctx.vo("nodes.osl_material").apply_osl_render_settings(ctx.scene, samples=1, pixel_centres=True)
    return ctx.render_blender(name=f"{renderer}-{quality}")


def run(ctx):
    bpy = ctx.bpy
    obj = ctx.import_volume(os.path.join(VOLUMES, "mri_head_colin27.nii.gz"), downsample=4 if ctx.quick else 2)
    ctx.frame_camera(azimuth=-60.0, elevation=10.0)
    one_d = {q: _render(ctx, obj, "VOXEL_OPTICS", q)[1] for q in ("STANDARD", "FINAL")}  # the 1D function's cost
    for operator in (bpy.ops.voxel_optics.histogram_2d, bpy.ops.voxel_optics.apply_boundaries):
        if operator() != {"FINISHED"}:
            raise RuntimeError(f"{operator}: failed")
    tf2d = ctx.vo("core.transfer2d").TransferFunction2D.from_dict(json.loads(obj.data.voxel_optics.transfer_2d_json))
    inputs = ctx.reference_inputs(obj)
    inputs = type(inputs)(inputs.data, inputs.index_to_world, tf2d, inputs.voxel_size, inputs.value_offset)
    truth, info = ctx.converged(inputs, ctx.core_camera(), "EMISSION_ABSORPTION")
    ctx.note(f"the MRI head {inputs.data.shape}, {tf2d.metadata.get('rule', '')}; truth: {info['how']}")
    rows = []
    for renderer, qualities in SETTINGS.items():
        for quality in qualities:
            image, seconds = _render(ctx, obj, renderer, quality)
            errors = ctx.errors(image, truth)
            row = dict(
                case=NAME,
                mode="EMISSION_ABSORPTION",
                renderer={"VOXEL_OPTICS": "engine", "OSL": "osl"}[renderer],
                curve=renderer.lower(),
                setting=quality,
                seconds=seconds,
                cpu_seconds=ctx.last_cpu_seconds,
                **errors,
            )
            if renderer == "VOXEL_OPTICS":
                row["seconds_1d"] = one_d[quality]
                row["cost_vs_1d"] = seconds / one_d[quality]
            ctx.log(f"{renderer} {quality}: {seconds:.2f} s, RMSE {errors['rmse']:.2e}")
            rows.append(row)
    return rows


def summary(rows):
    lines = ["| renderer | setting | s | RMSE | s with the 1D function | 2D / 1D |", "|---|---|---|---|---|---|"]
    for r in rows:
        extra = f"{r['seconds_1d']:.2f} | {r['cost_vs_1d']:.2f}" if "seconds_1d" in r else "| "
        lines.append(f"| {r['renderer']} | {r['setting']} | {r['seconds']:.2f} | {r['rmse']:.2e} | {extra} |")
    return "\n".join(lines)
