"""A multichannel volume (core.channels) in every renderer against closed forms, and what a second channel costs.

The scene: a two-channel OME-TIFF imported through the operator (one Volume, a grid per channel): a box (voxels
4–19 of a 24³ grid of 1 mm voxels) where both channels are 1, each channel's transfer function a step at 0.5
(α = 0.08 and 0.05 per voxel, colours green-ish and magenta-ish), an orthographic camera down z through pixel
centres. Closed forms, with σ_c = −ln(1 − α_c)/h and L = 16 h: emission–absorption (σ₁c₁ + σ₂c₂)/σ·(1 − e^(−σL)),
σ = σ₁ + σ₂; emission (σ₁c₁ + σ₂c₂)·L; X-ray e^(−σL); MIP c₁ + c₂. Errors over the pixels ≥ 1.5 voxels inside the
box's edges (relative to the closed form's mean), at STANDARD quality (Cycles 64 samples).

Cost: each renderer's seconds for the two channels against the same renderer on channel 0 imported alone
(``channel=0``: one field, its own fast path), emission–absorption at COST_RES², the median of COST_RENDERS renders
each (after a warm-up), in the same run.
"""

import json
import math
import os

import numpy as np

from .closed_forms import CYCLES_SAMPLES, _camera, _row

NAME = "channels"
ORDER = 6
SUMMARY = False
RENDERERS = {
    "EMISSION_ABSORPTION": ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS"),
    "EMISSION": ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS"),
    "XRAY": ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS"),
    "MIP": ("OSL", "VOXEL_OPTICS"),
}
COST_RES = 128
COST_RENDERS = 5
ALPHAS = (0.08, 0.05)
COLOURS = ((0.1, 0.9, 0.2), (0.9, 0.1, 0.8))


def _stack(ctx):
    """The two-channel OME-TIFF (1 mm voxels) in the work folder."""
    import tifffile

    data = np.zeros((24, 24, 24), np.uint16)
    data[4:20, 4:20, 4:20] = 1
    stack = np.stack([data, data], axis=0).transpose(3, 0, 2, 1)  # z, c, y, x
    path = os.path.join(ctx.work_dir, "two_channels.ome.tif")
    sizes = {f"PhysicalSize{a}": 1000.0 for a in "XYZ"}
    tifffile.imwrite(path, stack, ome=True, metadata={"axes": "ZCYX", **sizes})
    return path


def _step(ctx, alpha, colour):
    TransferFunction = ctx.vo("core.transfer").TransferFunction
    return TransferFunction("step", [[0.0, *colour], [1.0, *colour]], [[0, 0], [0.499, 0], [0.501, alpha], [1, alpha]])


def _render(ctx, obj, mode, renderer, froxel_per_pixel=True):
    ctx.set_mode(obj, mode, renderer)
    ctx.pixel_centres()
    if renderer == "CYCLES":
        ctx.scene.cycles.samples = CYCLES_SAMPLES
    if renderer == "EEVEE" and froxel_per_pixel:  # (the 24² accuracy image; the timed one at STANDARD's tiles)
        ctx.scene.eevee.volumetric_tile_size = "1"
    if renderer in ("VOXEL_OPTICS", "OSL"):
        ctx.render_blender(name="warm-up")
    return ctx.render_blender(name=f"channels-{mode}-{renderer}")


def _hide_osl_box(ctx, obj):
    """The OSL ray-marcher's box of ``obj`` (if any) hidden from renders, so that only the timed volume renders."""
    box = ctx.bpy.data.objects.get(f"VO OSL box {obj.name}")
    if box is not None:
        box.hide_render = True


def run(ctx):
    rows = []
    ctx.clean_scene()
    path = _stack(ctx)
    obj = ctx.import_volume(path, unit_scale="MM")
    core_channels = ctx.vo("core.channels")
    tfs = [_step(ctx, a, c) for a, c in zip(ALPHAS, COLOURS)]
    ctx.vo("adapter.channels").store(obj, core_channels.Channels(tfs, names=["a", "b"]))
    h = obj.data.voxel_optics.voxel_size
    centre = np.array(json.loads(obj.data.voxel_optics.affine_json))[:3, :3] @ np.full(3, 11.5)
    centre = centre + np.array(json.loads(obj.data.voxel_optics.affine_json))[:3, 3]
    x, y = _camera(ctx, tuple(centre), 30.0 * h)
    mask = (np.abs(x - centre[0]) < (8 - 1.5) * h) & (np.abs(y - centre[1]) < (8 - 1.5) * h)
    sigmas = [-math.log1p(-a) / h for a in ALPHAS]
    sigma, length = sum(sigmas), 16.0 * h
    emitted = sum(s * np.array(c) for s, c in zip(sigmas, COLOURS))
    closed = {
        "EMISSION_ABSORPTION": emitted / sigma * -math.expm1(-sigma * length),
        "EMISSION": emitted * length,
        "XRAY": np.full(3, math.exp(-sigma * length)),
        "MIP": np.array(COLOURS[0]) + np.array(COLOURS[1]),
    }
    seconds_two = {}
    for mode, want in closed.items():
        for renderer in RENDERERS[mode]:
            image, seconds = _render(ctx, obj, mode, renderer)
            rows.append(_row(mode, renderer, "two-channel box", image, want, mask, seconds))
            if mode == "EMISSION_ABSORPTION":
                seconds_two[renderer] = seconds
            ctx.log(f"channels: {mode} {renderer}: relative RMSE {rows[-1]['relative_rmse']:.2e}")
    one = ctx.import_volume(path, unit_scale="MM", channel=0)  # the same box, one field
    ctx.set_transfer_function(one, tfs[0])
    ctx.scene.render.resolution_x = ctx.scene.render.resolution_y = COST_RES
    for renderer in RENDERERS["EMISSION_ABSORPTION"]:
        seconds = {}
        for name, volume, other in (("two", obj, one), ("one", one, obj)):
            other.hide_render, volume.hide_render = True, False
            _render(ctx, volume, "EMISSION_ABSORPTION", renderer, froxel_per_pixel=False)  # (and a warm-up)
            _hide_osl_box(ctx, other)
            seconds[name] = float(np.median([ctx.render_blender(name="cost")[1] for _ in range(COST_RENDERS)]))
        rows.append(
            {
                "renderer": renderer.lower().replace("_", " "),
                "setting": "cost of a second channel",
                "mode": "EMISSION_ABSORPTION",
                "scene": f"two channels / channel 0 alone, {COST_RES}²",
                "seconds": seconds["two"],
                "seconds_one_channel": seconds["one"],
                "time_ratio": seconds["two"] / seconds["one"],
            }
        )
        ctx.log(f"channels: {renderer}: two channels {seconds['two']:.3f} s, one {seconds['one']:.3f} s")
    ctx.note(
        "channels: one Volume of two channels, orthographic 24² px at pixel centres, STANDARD quality (Cycles 64 "
        "samples); errors against closed forms over the pixels 1.5 voxels inside the box; the cost rows divide the "
        f"two-channel render's median seconds ({COST_RENDERS} renders at {COST_RES}²) by the same renderer's on "
        "channel 0 imported alone"
    )
    return rows


def summary(rows):
    from ..metrics import markdown_table

    accuracy = [
        [r["mode"], r["renderer"], f"{r['relative_rmse']:.1e}", f"{r['relative_max']:.1e}", f"{r['seconds']:.2f}"]
        for r in rows
        if "relative_rmse" in r
    ]
    cost = [
        [r["renderer"], f"{r['seconds']:.3f}", f"{r['seconds_one_channel']:.3f}", f"{r['time_ratio']:.2f}×"]
        for r in rows
        if "time_ratio" in r
    ]
    return (
        markdown_table(["mode", "renderer", "relative RMSE", "relative max", "seconds"], accuracy)
        + "\n\n"
        + markdown_table(["renderer", "two channels s", "channel 0 alone s", "ratio"], cost)
    )
