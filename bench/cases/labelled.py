"""An intensity coloured by its label map (core.labelled): the shared nuclei coloured by their segmentation, each
renderer's time and error against the reference's labelled classifier (converged), emission–absorption."""

import json
import os

from ..runner import VOLUMES

NAME = "labelled"
ORDER = 7
SUMMARY = False  # a feature's own table, not part of the speed-against-error headline
SETTINGS = {
    "VOXEL_OPTICS": [("STANDARD", {}), ("FINAL", {})],
    "CYCLES": [("STANDARD", {"samples": 16}), ("FINAL", {"samples": 64})],
    "EEVEE": [("STANDARD", {}), ("FINAL", {})],
}


def run(ctx):
    bpy = ctx.bpy
    labels_obj = ctx.import_volume(os.path.join(VOLUMES, "microscopy_nuclei_labels.tif"))
    obj = ctx.import_volume(os.path.join(VOLUMES, "microscopy_nuclei.tif"))
    bpy.context.view_layer.objects.active = obj
    result = bpy.ops.voxel_optics.colour_by_labels(label_map=labels_obj.name)
    if result != {"FINISHED"}:
        raise RuntimeError(f"colour_by_labels: {result}")
    ctx.frame_camera(azimuth=30.0, elevation=35.0)
    inputs = ctx.reference_inputs(obj)
    label_values = ctx.vo("core.vdb").read_vdb(bpy.path.abspath(labels_obj.data.voxel_optics.values_path)).data
    table = ctx.vo("core.labels").LabelTable.from_json(json.loads(labels_obj.data.voxel_optics.label_table_json))
    labelled = ctx.vo("core.labelled").LabelledTransferFunction.from_table(inputs.tf, label_values, table)
    inputs = type(inputs)(inputs.data, inputs.index_to_world, labelled, inputs.voxel_size, inputs.value_offset)
    truth, info = ctx.converged(inputs, ctx.core_camera(), "EMISSION_ABSORPTION")
    ctx.note(f"the nuclei (256 × 256 × 60) coloured by their {len(table)}-label segmentation; truth: {info['how']}")
    rows = []
    for renderer, settings in SETTINGS.items():
        for quality, extra in settings:
            ctx.set_mode(obj, "EMISSION_ABSORPTION", renderer, quality)
            ctx.pixel_centres()
            if "samples" in extra:
                ctx.scene.cycles.samples = extra["samples"]
            if quality == settings[0][0]:  # (a renderer's first render compiles shaders or the kernel: not timed)
                ctx.render_blender(name="warm-up")
            image, seconds = ctx.render_blender(name=f"{renderer}-{quality}")
            errors = ctx.errors(image, truth)
            setting = quality + "".join(f" {k}={v}" for k, v in extra.items())
            ctx.log(f"{renderer} {setting}: {seconds:.2f} s, RMSE {errors['rmse']:.4f}")
            rows.append(
                dict(
                    case=NAME,
                    mode="EMISSION_ABSORPTION",
                    renderer={"VOXEL_OPTICS": "engine", "CYCLES": "cycles", "EEVEE": "eevee"}[renderer],
                    curve=renderer.lower(),
                    setting=setting,
                    seconds=seconds,
                    cpu_seconds=ctx.last_cpu_seconds,
                    **errors,
                )
            )
    return rows
