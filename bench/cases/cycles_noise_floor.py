"""Cycles' largest pixel error at 64 samples against its own noise floor, on the analytic cases and the real data.

Each volume is imported and framed as in its own case (real files downsampled to the bench's max_voxels, their
import's default TF or the case's preset; perspective camera at azimuth 30°, elevation 20°, 128² px), set to
emission–absorption in Cycles (STANDARD: biased ray marching at a one-voxel step, 64 samples), rendered with
seeds 0 and 1, then again at a quarter-voxel step (volume step rate ¼) to show how much of the error is the
step. The noise floor is the largest pixel difference between the two seeds; the error is the largest pixel
difference between seed 0 and core.reference at ⅛ voxel under Blender's boundary rule (values blend toward the
grid's background past the last voxel centres, ``outside = value_offset``), moved by Cycles 5.1+'s volume
offset and ending where Cycles' volume does (compat.cycles_volume_reach: a voxel of background further on each
axis's high side). The issue's bar: error ≤ 2 × noise floor; where a case does not meet it, the table says by how
much, and the largest error off the grid box's silhouette (the pixels within 1 px of the edge of the reference's
footprint, where Cycles' volume reaches a fraction of a voxel further than the reference's boundary rule).
"""

import os

import numpy as np

from ..datasets import MAX_VOXELS
from ..runner import VOLUMES

NAME = "cycles_noise_floor"
ORDER = 6
SUMMARY = False
SAMPLES = 64
REAL = [
    ("chest CT", "ct_chest_lung1.nrrd", "ct_bone"),
    ("MRI head", "mri_head_colin27.nii.gz", None),
    ("microscopy nuclei", "microscopy_nuclei.tif", None),
    ("protein potential", "protein_potential_mache.dx.gz", None),
    ("X-ray density map", "xray_density_1jzv.ccp4", None),
]


ANALYTIC = (
    "box touching the grid's faces",
    "linear sphere",
    "Gaussian blob",
    "random field, 1 mm voxels",
    "random field, 1 × 1 × 8 mm voxels",
)


def _analytic(ctx, name):
    """(data, TF, voxel spacing in mm) of the analytic cases: a box touching the grid's x faces, a linear sphere, a
    Gaussian blob, under a smooth TF (linear opacity), where the boundary rule shows; and a field of random values
    (a border of 0s) on cubic and on 1 × 1 × 8 mm voxels, which shows what anisotropic voxels do."""
    TransferFunction = ctx.vo("core.transfer").TransferFunction
    tf = TransferFunction("smooth", [[0.0, 0.2, 0.5, 1.0], [1.0, 1.0, 0.9, 0.6]], [[0.0, 0.0], [1.0, 0.25]])
    if name.startswith("random field"):
        data = np.random.default_rng(3).random((16, 16, 16)).astype(np.float32)
        for axis in range(3):
            np.moveaxis(data, axis, 0)[[0, -1]] = 0.0
        return data, tf, (1.0, 1.0, 8.0) if "8 mm" in name else (1.0, 1.0, 1.0)
    n = 24
    c = np.arange(n) - (n - 1) / 2
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    if name == "box touching the grid's faces":
        data = np.zeros((n, n, n), np.float32)
        data[:, 4:20, 4:20] = 1.0
    elif name == "linear sphere":
        data = np.clip(1.0 - np.sqrt(x * x + y * y + z * z) / 9.0, 0.0, None).astype(np.float32)
    else:
        data = np.exp(-(x * x + y * y + z * z) / (2 * 4.0**2)).astype(np.float32)
    return data, tf, (1.0, 1.0, 1.0)


def _seeds(ctx, step_rate):
    """Cycles' images at seeds 0 and 1 (float64, clipped to [0, 1]) and their mean seconds, at ``step_rate``."""
    scene = ctx.scene
    scene.cycles.volume_step_rate = step_rate
    images, seconds = [], []
    for seed in (0, 1):
        scene.cycles.seed = seed
        image, took = ctx.render_blender(name=f"noise-{seed}")
        images.append(np.clip(image.astype(np.float64), 0.0, 1.0))
        seconds.append(took)
    return images, float(np.mean(seconds))


def _silhouette(truth, width=1):
    """Pixels within ``width`` px of the edge of the reference's footprint (where it is exactly 0 and where not)."""
    empty = truth.max(axis=2) == 0.0
    near = np.zeros_like(empty)
    for dy in range(-width, width + 1):
        for dx in range(-width, width + 1):
            shifted = np.roll(np.roll(empty, dy, axis=0), dx, axis=1)
            near |= shifted != empty
    return near


def _measure(ctx, obj, name):
    scene = ctx.scene
    ctx.frame_camera()
    ctx.set_mode(obj, "EMISSION_ABSORPTION", "CYCLES")
    ctx.pixel_centres()
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.samples = SAMPLES
    inputs = ctx.reference_inputs(obj)
    moved = np.array(inputs.index_to_world, dtype=np.float64)
    moved[:3, 3] += np.array(ctx.vo("compat").cycles_volume_offset(obj), dtype=np.float64)
    shifted = type(inputs)(inputs.data, moved, inputs.tf, inputs.voxel_size, inputs.value_offset)
    reach = ctx.vo("compat").cycles_volume_reach() or ctx.vo("core.reference").BLEND_REACH
    truth, _ = ctx.reference(
        shifted, ctx.core_camera(), "EMISSION_ABSORPTION", step_voxels=0.125, outside=inputs.value_offset,
        empty_space_skipping=True, reach=reach,
    )  # fmt: skip
    truth = np.clip(truth, 0.0, 1.0)
    row = {"renderer": "cycles", "setting": f"samples={SAMPLES} {name}", "scene": name}
    row["shape"] = list(inputs.data.shape)
    silhouette = _silhouette(truth)
    row["silhouette_pixels"] = int(silhouette.sum())
    for key, rate in (("", 1.0), ("_step_quarter", 0.25)):
        images, seconds = _seeds(ctx, rate)
        floor = float(np.max(np.abs(images[0] - images[1])))
        error = float(np.max(np.abs(images[0] - truth)))
        row[f"max_error_off_silhouette{key}"] = float(np.max(np.abs(images[0] - truth)[~silhouette]))
        row.update(
            {
                f"seconds{key}": seconds,
                f"max_error{key}": error,
                f"noise_floor{key}": floor,
                f"ratio{key}": error / floor if floor > 0 else float("inf"),
                f"rmse{key}": float(np.sqrt(np.mean((images[0] - truth) ** 2))),
                f"rmse_noise_floor{key}": float(np.sqrt(np.mean((images[0] - images[1]) ** 2))),
            }
        )
        ctx.log(f"{NAME}: {name}, step rate {rate:g}: max error {error:.2e}, noise floor {floor:.2e}")
    row["within_twice_the_floor"] = row["max_error"] <= 2.0 * row["noise_floor"]
    return row


def run(ctx):
    rows = []
    for name in ANALYTIC:
        ctx.clean_scene()
        data, tf, spacing = _analytic(ctx, name)
        affine = np.diag([*spacing, 1.0])
        affine[:3, 3] = -(np.array(data.shape) - 1) / 2.0 * np.array(spacing)
        obj = ctx.import_array(name.split()[0].lower().strip(","), data, affine)
        ctx.set_transfer_function(obj, tf)
        rows.append(_measure(ctx, obj, name))
    max_voxels = MAX_VOXELS["quick" if ctx.quick else "full"]
    for name, file_name, preset in REAL:
        ctx.clean_scene()
        obj = ctx.import_volume(os.path.join(VOLUMES, file_name), max_voxels=max_voxels)
        if preset is not None:
            ctx.set_transfer_function(obj, ctx.vo("core.transfer_presets").preset(preset))
        rows.append(_measure(ctx, obj, name))
    ctx.note(
        f"{NAME}: Cycles STANDARD (64 samples, step rate 1, then 1/4), seeds 0 and 1, {ctx.resolution}² px; error "
        "against core.reference at 1/8 voxel under Blender's boundary rule, where Cycles puts the volume; max over "
        "pixels and RGB of values clipped to [0, 1]"
    )
    return rows


def summary(rows):
    from ..metrics import markdown_table

    table = [
        [
            r["scene"],
            f"{r['max_error']:.1e} / {r['noise_floor']:.1e} = {r['ratio']:.2f}",
            "yes" if r["within_twice_the_floor"] else "no",
            f"{r['max_error_step_quarter']:.1e} / {r['noise_floor_step_quarter']:.1e} = {r['ratio_step_quarter']:.2f}",
            f"{r['rmse']:.1e} → {r['rmse_step_quarter']:.1e}",
            f"{r['max_error_off_silhouette']:.1e} = {r['max_error_off_silhouette'] / r['noise_floor']:.2f}×",
        ]
        for r in rows
    ]
    header = [
        "case",
        "step rate 1 (STANDARD): max error / noise floor",
        "≤ 2×",
        "step rate ¼: max error / noise floor",
        "RMSE, step rate 1 → ¼",
        "max error off the box's silhouette (±1 px), step rate 1",
    ]
    return markdown_table(header, table)


def plot(ctx, rows):
    """No speed-against-error plot: one setting per case (the table is the result)."""
    return None
