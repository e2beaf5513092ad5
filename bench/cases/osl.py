"""The Cycles OSL ray-marcher (nodes/osl_material.py): time against error over the step, with and without early ray
termination (ET) and empty-space skipping (ESS), MIP and emission–absorption, MRI head and chest CT.

Each volume is imported and framed as the standard real-volume cases do (bench.datasets: max_voxels, azimuth 30°,
elevation 20°, ctx.resolution px), its material set by the extension's Set Mode operator (engine OSL, jitter off),
then the shader's Step, TerminationDepth and EmptySpaceSkipping inputs are set for every setting. Cycles renders 1
sample through pixel centres (0.01-px box filter): the marcher is deterministic per ray, so more samples would only
repeat it. ``use_persistent_data`` keeps the compiled shader between renders: the first render of each setting (OSL
shader-group optimisation and JIT after an input changed, texture loading) is recorded as ``first_render_seconds``;
the row's time is the median of REPEATS renders after it.

Samples: the number of trilinear samples the marcher takes, counted by core.reference with the same step, early
termination and empty-space skipping (it walks the same segments and skips the same macrocells: the OSL shader is its
twin; ``osl_vs_reference_rmse`` checks that the two images agree). Samples per second = samples / the row's time.

Renderers: ``osl-ET+ESS``, ``osl-ET``, ``osl-ESS`` and ``osl-plain`` (both off, the BASELINE: each accelerated row's
``speedup`` is at equal error over the plain curve); one curve per volume.

Fixed cost: each volume also renders once with the box hidden (an empty scene: Cycles' sync, film and EXR writing
at this size), ``overhead_seconds``; ``march_seconds`` = seconds − that, and ``samples_per_march_second`` =
samples / march_seconds, the marcher's own rate (at 128² the fixed cost is a good part of a fast render).

ET does nothing in MIP (no opacity to saturate), so MIP is measured with ESS on and off only.

Full mode adds two rows: a 512×512 MIP of a 256³ volume (the MRI head padded to a cube and resampled to 256³),
1 voxel step, ESS on and off: the "renders in a few seconds on 2 CPU cores" figure.
"""

import json
import os
import statistics
import time

import numpy as np

from .. import datasets

NAME = "osl"
ORDER = 30
SUMMARY = False  # its speed-ups are over the OSL marcher without accelerations, not over the Blender baseline
BASELINE = "osl-plain"

DATASETS = (  # as bench/cases/mri_head.py and ct_chest.py
    ("mri_head", "mri_head_colin27.nii.gz", None),
    ("ct_chest", "ct_chest_lung1.nrrd", "ct_bone"),
)
MODES = ("MIP", "EMISSION_ABSORPTION")
STEPS = {"full": (2.0, 1.0, 0.5, 0.25), "quick": (2.0, 1.0)}
"""Steps in voxels: 0.5, 1, 2 and 4 samples per voxel."""
TERMINATION = 0.99
ACCELERATIONS = (  # (label, early termination opacity or None, empty-space skipping)
    ("ET+ESS", TERMINATION, True),
    ("ET", TERMINATION, False),
    ("ESS", None, True),
    ("none", None, False),
)
MIP_ACCELERATIONS = ("ESS", "none")
REPEATS = {"full": 3, "quick": 1}
"""Steady renders per setting (after the first): the row's time is their median."""
BIG = {"n": 256, "resolution": 512, "step_voxels": 1.0}


def _renderer(label):
    """``osl-plain`` without accelerations (the BASELINE), else ``osl-ET``, ``osl-ESS``, ``osl-ET+ESS``."""
    return "osl-plain" if label == "none" else f"osl-{label}"


class Marcher:
    """The OSL material of one volume in one mode, and the three inputs the sweep changes."""

    def __init__(self, ctx, obj, mode):
        self.ctx, self.obj, self.mode = ctx, obj, mode
        bpy = ctx.bpy
        osl = ctx.vo("nodes.osl_material")
        bpy.context.view_layer.objects.active = obj
        started = time.perf_counter()
        result = bpy.ops.voxel_optics.set_mode(mode=mode, engine="OSL", quality="STANDARD", jitter=False)
        if result != {"FINISHED"}:
            raise RuntimeError(f"set_mode({mode}, OSL) failed: {result}")
        self.build_seconds = time.perf_counter() - started
        scene = ctx.scene
        osl.apply_osl_render_settings(scene, samples=1, pixel_centres=True)
        ctx.pixel_centres()
        scene.render.use_persistent_data = True
        material = bpy.data.materials[osl.material_name(obj.name)]
        self.script = next(node for node in material.node_tree.nodes if node.bl_idname == "ShaderNodeScript")
        self.osl = osl
        self.parameters = json.loads(material["voxel_optics_osl"])["parameters"]

    def set(self, step_voxels, early_termination, empty_space_skipping):
        voxel_size = float(self.obj.data.voxel_optics.voxel_size)
        self.osl.set_shader_inputs(
            self.script,
            {
                "Step": float(step_voxels) * voxel_size,
                "TerminationDepth": self.osl.termination_depth(early_termination, self.mode),
                "EmptySpaceSkipping": int(bool(empty_space_skipping)),
                "Jitter": 0,
            },
        )

    def overhead(self):
        """Wall seconds of a render with the box (and the volume) hidden: Cycles' fixed cost at this size."""
        box = self.ctx.bpy.data.objects[self.osl.box_name(self.obj.name)]
        box.hide_render = True
        try:
            self.ctx.render_blender(name="osl-empty-first")
            return self.ctx.render_blender(name="osl-empty")[1]
        finally:
            box.hide_render = False

    def render(self, repeats=1):
        """(image, median steady wall seconds, median steady CPU seconds, first-render wall seconds)."""
        _, first = self.ctx.render_blender(name="osl-first")
        walls, cpus = [], []
        for _ in range(repeats):
            image, seconds = self.ctx.render_blender(name="osl")
            walls.append(seconds)
            cpus.append(self.ctx.last_cpu_seconds)
        return image, statistics.median(walls), statistics.median(cpus), first


def run(ctx):
    rows = []
    kind = "quick" if ctx.quick else "full"
    max_voxels = datasets.MAX_VOXELS[kind]
    presets = ctx.vo("core.transfer_presets")
    head_tf = None
    for label, file_name, preset in DATASETS:
        ctx.clean_scene()
        obj = ctx.import_volume(os.path.join(ctx.data_dir, file_name), max_voxels=max_voxels)
        if preset is not None:
            ctx.set_transfer_function(obj, presets.preset(preset))
        ctx.frame_camera()
        inputs = ctx.reference_inputs(obj)
        camera = ctx.core_camera()
        if label == "mri_head":
            head_tf = inputs.tf
        ctx.note(
            f"{label}: {file_name} imported with max_voxels={max_voxels}: grid {inputs.data.shape}, "
            f"TF {inputs.tf.name!r}, {camera.resolution_x}×{camera.resolution_y} px"
        )
        for mode in MODES:
            rows += _sweep(ctx, obj, inputs, camera, label, mode, STEPS[kind])
    if not ctx.quick:
        rows += _big_mip(ctx, head_tf)
    return rows


def _sweep(ctx, obj, inputs, camera, label, mode, steps):
    truth, info = ctx.converged(inputs, camera, mode)
    ctx.note(f"{label} {mode}: ground truth {info['how']}; {info['seconds']:.1f} s")
    marcher = Marcher(ctx, obj, mode)
    ctx.note(
        f"{label} {mode}: Set Mode (OSL: atlases, box, material, shader compile) took {marcher.build_seconds:.1f} s"
    )
    overhead = marcher.overhead()
    accelerations = [a for a in ACCELERATIONS if mode != "MIP" or a[0] in MIP_ACCELERATIONS]
    rows, best = [], {}
    rows_order = {a[0]: i for i, a in enumerate(ACCELERATIONS)}
    # the accelerations of one step are measured one after the other, so that their ratio sees the same load
    for step in steps:
        for accel, termination, skipping in accelerations:
            marcher.set(step, termination, skipping)
            image, seconds, cpu, first = marcher.render(REPEATS["quick" if ctx.quick else "full"])
            ref_image, samples = _reference(ctx, inputs, camera, mode, step, termination, skipping)
            err = ctx.errors(image, truth)
            renderer = _renderer(accel)
            row = {
                "case": f"{NAME}/{label}",
                "dataset": label,
                "mode": mode,
                "renderer": renderer,
                "curve": label,
                "setting": f"{label} step={step:g} voxel {accel}",
                "params": {
                    "step_voxels": step,
                    "samples_per_voxel": 1.0 / step,
                    "early_termination": termination,
                    "empty_space_skipping": skipping,
                    "acceleration": accel,
                    "cycles_samples": 1,
                    "jitter": False,
                },
                "seconds": seconds,
                "cpu_seconds": cpu,
                "first_render_seconds": first,
                **err,
                "samples": samples,
                "samples_per_second": samples / seconds,
                "overhead_seconds": overhead,
                "march_seconds": max(seconds - overhead, 1e-3),
                "samples_per_march_second": samples / max(seconds - overhead, 1e-3),
                "osl_vs_reference_rmse": ctx.errors(image, ref_image)["rmse"],
                "load_average": round(os.getloadavg()[0], 2),
            }
            rows.append(row)
            ctx.log(
                f"{label} {mode[:8]:8s} {accel:6s} step {step:<5g} {seconds:6.2f} s (first {first:5.2f}, "
                f"cpu {cpu:5.2f}) {samples / seconds / 1e6:6.2f} M samples/s  RMSE {err['rmse']:.2e}  "
                f"vs reference same settings {row['osl_vs_reference_rmse']:.1e}"
            )
            if accel == accelerations[0][0] and (label not in best or step == 1.0):
                best[label] = (image, err["rmse"], row["setting"])
    rows.sort(key=lambda r: (rows_order[r["params"]["acceleration"]], -r["params"]["step_voxels"]))  # curves
    image, rmse, setting = best[label]
    error = np.abs(np.clip(image, 0, 1) - np.clip(truth, 0, 1)).max(axis=2)
    picture = ctx.save_strip(
        f"{NAME}_{label}_{mode.lower()}_renders",
        [
            ("truth", truth, f"truth\nstep {info['step_voxels']:g} voxel"),
            ("osl", image, f"osl {setting}\nRMSE {rmse:.1e}"),
            ("error", np.repeat(np.clip(10 * error, 0, 1)[..., None], 3, axis=2), "|osl − truth| × 10"),
        ],
    )
    for row in rows:
        row["picture"] = picture
    return rows


def _reference(ctx, inputs, camera, mode, step, termination, skipping):
    """core.reference's image and sample count with these settings (the OSL marcher walks the same segments)."""
    result = ctx.vo("core.reference").render(
        inputs.data,
        inputs.index_to_world,
        inputs.tf,
        camera,
        mode,
        step_voxels=step,
        empty_space_skipping=skipping,
        early_termination=termination,
        voxel_size=inputs.voxel_size,
    )
    return result.image, int(result.stats["samples"])


def _resample_cube(data, n):
    """``data`` zero-padded to a cube (centred) and resampled to n³ by separable linear interpolation."""
    side = max(data.shape)
    pads = [((side - s) // 2, side - s - (side - s) // 2) for s in data.shape]
    cube = np.pad(np.asarray(data, dtype=np.float32), pads)
    positions = (np.arange(n) + 0.5) * side / n - 0.5  # cell-centred: the cube's extent is kept
    lo = np.clip(np.floor(positions).astype(np.int64), 0, side - 1)
    hi = np.clip(lo + 1, 0, side - 1)
    w = (positions - np.floor(positions)).astype(np.float32)
    for axis in range(3):
        shape = [1, 1, 1]
        shape[axis] = n
        weight = w.reshape(shape)
        cube = np.take(cube, lo, axis=axis) * (1 - weight) + np.take(cube, hi, axis=axis) * weight
    return np.ascontiguousarray(cube, dtype=np.float32), side / n


def _big_mip(ctx, tf):
    """512×512 MIPs of the MRI head resampled to 256³, OSL, step 1 voxel, ESS on and off: two rows."""
    from ..runner import VOLUMES

    io = ctx.vo("core.io")
    kernel = ctx.vo("engine.kernel")
    n, resolution, step = BIG["n"], BIG["resolution"], BIG["step_voxels"]
    ctx.clean_scene()
    volume = io.read(os.path.join(VOLUMES, "mri_head_colin27.nii.gz"))
    data, spacing_ratio = _resample_cube(volume.data, n)
    spacing = float(np.mean(volume.spacing)) * spacing_ratio
    affine = np.diag([spacing, spacing, spacing, 1.0])
    affine[:3, 3] = -spacing * (n - 1) / 2.0
    obj = ctx.import_array("mri_head_256", data, affine)
    ctx.set_transfer_function(obj, tf)
    ctx.frame_camera()
    ctx.scene.render.resolution_x = ctx.scene.render.resolution_y = resolution
    inputs = ctx.reference_inputs(obj)
    camera = ctx.core_camera()
    marcher = Marcher(ctx, obj, "MIP")
    # truth proxy: the engine's kernel at a quarter voxel (it renders what core.reference renders, to ~1e-6 RMSE at
    # equal settings); core.reference itself would take minutes at 512² of 256³
    kernel.warm_up()
    scene = kernel.prepare(inputs.data, inputs.index_to_world, inputs.tf, voxel_size=inputs.voxel_size)
    fine = kernel.render(scene, camera, "MIP", step_voxels=0.25)[0]
    rows, items = [], [("fine", fine, "engine kernel\nstep 0.25 voxel")]
    for skipping in (True, False):
        marcher.set(step, None, skipping)
        image, seconds, cpu, first = marcher.render()
        if skipping:  # core.reference skips the cells the shader skips
            _, samples = _reference(ctx, inputs, camera, "MIP", step, None, True)
        else:  # no skipping: every segment, which the kernel counts as well (and much faster)
            samples = kernel.render(scene, camera, "MIP", step_voxels=step, empty_space_skipping=False)[2]["samples"]
        err = ctx.errors(image, fine)
        accel = "ESS" if skipping else "none"
        items.append((accel, image, f"osl step {step:g} {accel}\n{seconds:.1f} s, RMSE {err['rmse']:.1e}"))
        rows.append(
            {
                "case": f"{NAME}/mri_head_256",
                "dataset": "mri_head_256",
                "kind": "big_mip",
                "mode": "MIP",
                "renderer": _renderer(accel),
                "setting": f"{n}³ {resolution}² step={step:g} voxel {accel}",
                "params": {
                    "step_voxels": step,
                    "empty_space_skipping": skipping,
                    "acceleration": accel,
                    "grid": [n, n, n],
                    "resolution": resolution,
                    "cycles_samples": 1,
                },
                "wall_seconds": seconds,
                "cpu_seconds": cpu,
                "first_render_seconds": first,
                "build_seconds": marcher.build_seconds,
                "samples": samples,
                "samples_per_second": samples / seconds,
                "rmse_vs_kernel_quarter_voxel": err["rmse"],
                "max_error_vs_kernel_quarter_voxel": err["max_error"],
                "load_average": round(os.getloadavg()[0], 2),
            }
        )
        ctx.log(f"256³ MIP {accel}: {seconds:.2f} s (first {first:.2f}, cpu {cpu:.1f}) {samples / 1e6:.1f} M samples")
    picture = ctx.save_strip(f"{NAME}_mri_head_256_mip", items)
    for row in rows:
        row["picture"] = picture
    on, off = rows
    ctx.note(
        f"256³ MIP: the MRI head ({volume.shape}) zero-padded to a {max(volume.shape)}³ cube and resampled "
        f"(linear) to {n}³ ({spacing:.3g} mm voxels), {resolution}×{resolution} px, OSL step {step:g} voxel: "
        f"{on['wall_seconds']:.2f} s with ESS ({on['cpu_seconds']:.1f} CPU s), {off['wall_seconds']:.2f} s "
        f"without ({off['cpu_seconds']:.1f} CPU s); the first render after a change "
        f"{on['first_render_seconds']:.2f} s (OSL shader JIT, the {n}³ atlas read); Set Mode (writing the "
        f"atlases) {marcher.build_seconds:.1f} s. "
        "Error against the engine kernel at 0.25 voxel (core.reference's twin), not the converged reference"
    )
    return rows


def summary(rows):
    from ..metrics import markdown_table

    sweep = [r for r in rows if r.get("kind") != "big_mip" and r.get("seconds") is not None]
    lines = [
        "OSL ray-marcher, 1 Cycles sample through pixel centres, jitter off. Time: wall seconds of a render "
        "with the compiled shader (the first render after a change adds the OSL shader JIT: "
        "`first_render_seconds` in the JSON). Samples counted by core.reference with the same settings.",
        "",
    ]
    table = []
    for r in sweep:
        table.append(
            [
                r["dataset"],
                r["mode"],
                f"{r['params']['step_voxels']:g}",
                r["params"]["acceleration"],
                f"{r['seconds']:.2f} s",
                f"{r['cpu_seconds']:.2f} s",
                f"{r['samples'] / 1e6:.2f} M",
                f"{r['samples_per_second'] / 1e6:.2f} M/s",
                f"{r['samples_per_march_second'] / 1e6:.2f} M/s",
                f"{r['rmse']:.2e}",
                f"{r['max_error']:.2e}",
            ]
        )
    lines += [
        markdown_table(
            [
                "volume",
                "mode",
                "step (voxels)",
                "accelerations",
                "time",
                "CPU time",
                "samples",
                "samples/s",
                "samples/s (time − empty render)",
                "RMSE",
                "max err",
            ],
            table,
        ),
        "",
    ]
    # the speed-up of each acceleration at equal step (its image is the same to ≤ 1 % of a pixel's value)
    speed = []
    for dataset in [d[0] for d in DATASETS]:
        for mode in MODES:
            for step in sorted({r["params"]["step_voxels"] for r in sweep}, reverse=True):
                group = {
                    r["params"]["acceleration"]: r
                    for r in sweep
                    if r["dataset"] == dataset and r["mode"] == mode and r["params"]["step_voxels"] == step
                }
                plain = group.get("none")
                if plain is None:
                    continue
                cells = [dataset, mode, f"{step:g}"]
                for accel in ("ET", "ESS", "ET+ESS"):
                    r = group.get(accel)
                    cells.append(
                        f"{plain['seconds'] / r['seconds']:.2f}× ({plain['samples'] / r['samples']:.2f}×)" if r else "—"
                    )
                speed.append(cells)
    lines += [
        "Speed-up of each acceleration over none at the same step: wall time (samples) ratio.",
        "",
        markdown_table(["volume", "mode", "step (voxels)", "ET", "ESS", "ET+ESS"], speed),
        "",
    ]
    big = [r for r in rows if r.get("kind") == "big_mip"]
    if big:
        r0 = big[0]
        lines += [
            f"**{r0['params']['grid'][0]}³ volume (the MRI head resampled), {r0['params']['resolution']}² MIP, "
            f"OSL, step {r0['params']['step_voxels']:g} voxel** (RMSE against the engine kernel at 0.25 voxel):",
            "",
            markdown_table(
                ["accelerations", "time", "CPU time", "first render after a change", "samples", "samples/s", "RMSE"],
                [
                    [
                        r["params"]["acceleration"],
                        f"{r['wall_seconds']:.2f} s",
                        f"{r['cpu_seconds']:.1f} s",
                        f"{r['first_render_seconds']:.2f} s",
                        f"{r['samples'] / 1e6:.1f} M",
                        f"{r['samples_per_second'] / 1e6:.2f} M/s",
                        f"{r['rmse_vs_kernel_quarter_voxel']:.1e}",
                    ]
                    for r in big
                ],
            ),
            "",
        ]
    return "\n".join(lines)
