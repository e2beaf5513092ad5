"""Every mode × renderer against a closed form: the accuracy table of the README.

Scenes (imported through the operator, an orthographic camera straight down the grid's z axis, pixel centres):
- a box (voxels 4–19 of a 24³ grid of 1 mm voxels, the step TF: α = 0.08 per voxel for values ≥ 0.5): X-ray
  T = e^(−σL), emission–absorption c·(1 − e^(−σL)), emission c·σ·L (core.analytic), pixels ≥ 1.5 voxels
  inside its edges;
- a sphere of linear profile 1 − r/R (R = 9 mm): MIP = the TF colour at 1 − b/R (b the impact parameter), pixels
  with b < R − 1.5 voxels;
- a slab (40 × 40 × 10 voxels of 1 in a border of 0s), a Sun of 1250 W/m² at 35° from the normal, albedo 0.02,
  Henyey–Greenstein g = 0.3: LIT = core.analytic.slab_single_scattering_reflected, the 8 × 8 central pixels.

Each renderer at the extension's STANDARD quality (Cycles 64 samples, EEVEE one froxel per pixel, the engine
jittered as a user renders): error = RMSE and max over the pixels, and both relative to the closed form's mean.
The MIP closed form is the continuous cone, the grid its samples: the reference's error there is trilinear
interpolation's, near the apex. Cycles' and EEVEE's LIT scatter more than once (volume bounces 4;
EEVEE's LIT is its own approximation with volumetric shadows off): what they add over single scattering is in
their error. The OSL ray-marcher has no LIT, Cycles and EEVEE no MIP.
"""

import math

import numpy as np

NAME = "closed_forms"
ORDER = 5
SUMMARY = False
RENDERERS = {
    "XRAY": ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS", "reference"),
    "EMISSION_ABSORPTION": ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS", "reference"),
    "EMISSION": ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS", "reference"),
    "MIP": ("OSL", "VOXEL_OPTICS", "reference"),
    "LIT": ("CYCLES", "VOXEL_OPTICS", "reference"),
}
RES = 24
CYCLES_SAMPLES = 64


def _camera(ctx, centre, scale):
    """An orthographic camera above ``centre`` (scene units) looking down −z, ``scale`` wide, RES² px."""
    bpy = ctx.bpy
    from mathutils import Matrix

    data = bpy.data.cameras.new("closed-form camera")
    data.type, data.ortho_scale, data.clip_start, data.clip_end = "ORTHO", scale, 0.001 * scale, 100.0 * scale
    camera = bpy.data.objects.new("closed-form camera", data)
    ctx.scene.collection.objects.link(camera)
    camera.matrix_world = Matrix.Translation((centre[0], centre[1], centre[2] + 10.0 * scale))
    ctx.scene.camera = camera
    ctx.scene.render.resolution_x = ctx.scene.render.resolution_y = RES
    ctx.scene.render.resolution_percentage = 100
    ctx.pixel_centres()
    c = ((np.arange(RES) + 0.5) / RES - 0.5) * scale
    x, y = np.meshgrid(c, -c, indexing="xy")
    return x + centre[0], y + centre[1]


def _step_tf(ctx, alpha, colour):
    TransferFunction = ctx.vo("core.transfer").TransferFunction
    return TransferFunction("step", [[0.0, *colour], [1.0, *colour]], [[0, 0], [0.499, 0], [0.501, alpha], [1, alpha]])


def _render(ctx, obj, mode, renderer, inputs, camera, **reference_options):
    """(image (RES, RES, 3), seconds) of ``renderer`` ('reference' or an engine of set_mode)."""
    if renderer == "reference":
        return ctx.reference(inputs, camera, mode, step_voxels=0.25, **reference_options)
    ctx.set_mode(obj, mode, renderer)
    ctx.pixel_centres()
    if renderer == "CYCLES":
        ctx.scene.cycles.samples = CYCLES_SAMPLES
    if renderer == "EEVEE":
        ctx.scene.eevee.volumetric_tile_size = "1"  # one froxel per pixel (STANDARD's 4 blurs a 24 px image)
    if renderer == "VOXEL_OPTICS":
        ctx.render_blender(name="warm-up")  # (the first render of a grid type after an install compiles the kernel)
    return ctx.render_blender(name=f"{mode}-{renderer}")


def _row(mode, renderer, scene_name, image, want, mask, seconds):
    got = image[mask].astype(np.float64)
    expected = np.broadcast_to(want, image.shape)[mask]
    error = got - expected
    scale = float(np.mean(np.abs(expected)))
    rmse, worst = float(np.sqrt(np.mean(error**2))), float(np.max(np.abs(error)))
    return {
        "renderer": renderer if renderer == "reference" else renderer.lower().replace("_", " "),
        "setting": f"{mode} {scene_name}",
        "mode": mode,
        "scene": scene_name,
        "seconds": seconds,
        "rmse": rmse,
        "max_error": worst,
        "relative_rmse": rmse / scale,
        "relative_max": worst / scale,
        "closed_form_mean": scale,
    }


def _box(ctx, rows):
    analytic = ctx.vo("core.analytic")
    data = np.zeros((24, 24, 24), np.float32)
    data[4:20, 4:20, 4:20] = 1.0
    obj = ctx.import_array("box", data, np.diag([1.0, 1.0, 1.0, 1.0]) @ _centred(data.shape))
    colour = np.array([0.9, 0.5, 0.2])
    ctx.set_transfer_function(obj, _step_tf(ctx, 0.08, tuple(colour)))
    inputs = ctx.reference_inputs(obj)
    h = inputs.voxel_size
    x, y = _camera(ctx, (0.0, 0.0, 0.0), 30.0 * h)
    mask = (np.abs(x) < (8 - 1.5) * h) & (np.abs(y) < (8 - 1.5) * h)
    sigma, length = -math.log1p(-0.08) / h, 16.0 * h
    closed = {
        "XRAY": np.full(3, float(analytic.slab_transmittance(sigma, length))),
        "EMISSION_ABSORPTION": np.asarray(analytic.emission_absorption_constant(colour, sigma, length)),
        "EMISSION": np.asarray(analytic.emission_only_constant(colour, sigma, length)),
    }
    camera = ctx.core_camera()
    for mode, want in closed.items():
        for renderer in RENDERERS[mode]:
            image, seconds = _render(ctx, obj, mode, renderer, inputs, camera)
            rows.append(_row(mode, renderer, "box", image, want, mask, seconds))
            ctx.log(f"closed_forms: {mode} {renderer}: relative RMSE {rows[-1]['relative_rmse']:.2e}")


def _sphere(ctx, rows):
    TransferFunction = ctx.vo("core.transfer").TransferFunction
    c = np.arange(24) - 11.5
    x3, y3, z3 = np.meshgrid(c, c, c, indexing="ij")
    data = np.clip(1.0 - np.sqrt(x3 * x3 + y3 * y3 + z3 * z3) / 9.0, 0.0, None).astype(np.float32)
    obj = ctx.import_array("linear_sphere", data, _centred(data.shape))
    tf = TransferFunction("ramp", [[0.0, 0.0, 0.2, 0.6], [1.0, 1.0, 0.9, 0.3]], [[0.0, 0.0], [1.0, 0.5]])
    ctx.set_transfer_function(obj, tf)
    inputs = ctx.reference_inputs(obj)
    h = inputs.voxel_size
    x, y = _camera(ctx, (0.0, 0.0, 0.0), 30.0 * h)
    b = np.sqrt(x * x + y * y) / h
    mask = b < 9.0 - 1.5
    want = tf.color(np.clip(1.0 - b / 9.0, 0.0, 1.0))
    camera = ctx.core_camera()
    for renderer in RENDERERS["MIP"]:
        image, seconds = _render(ctx, obj, "MIP", renderer, inputs, camera)
        rows.append(_row("MIP", renderer, "linear sphere", image, want, mask, seconds))


def _slab(ctx, rows):
    bpy = ctx.bpy
    from mathutils import Matrix

    analytic, optics = ctx.vo("core.analytic"), ctx.vo("core.optics")
    data = np.zeros((44, 44, 14), np.float32)
    data[2:42, 2:42, 2:12] = 1.0
    obj = ctx.import_array("slab", data, _centred(data.shape))
    albedo, g, energy, theta = 0.02, 0.3, 1250.0, math.radians(35.0)
    ctx.set_transfer_function(obj, _step_tf(ctx, 0.1, (albedo,) * 3))
    classify = obj.data.voxel_optics_classify
    classify.phase, classify.anisotropy = "HENYEY_GREENSTEIN", g
    sun = bpy.data.objects.new("closed-form sun", bpy.data.lights.new("closed-form sun", "SUN"))
    sun.data.energy, sun.data.angle = energy, 0.0
    ctx.scene.collection.objects.link(sun)
    sun.matrix_world = Matrix.Rotation(theta, 4, "Y")
    travel = -np.array(sun.matrix_world)[:3, 2]
    inputs = ctx.reference_inputs(obj)
    h = inputs.voxel_size
    x, y = _camera(ctx, (0.0, 0.0, 0.0), 10.0 * h)
    mask = np.ones(x.shape, dtype=bool)
    p = float(optics.phase_value("HENYEY_GREENSTEIN", float(travel @ np.array([0.0, 0.0, 1.0])), g))
    sigma = -math.log1p(-0.1) / h
    want = float(analytic.slab_single_scattering_reflected(sigma, 10 * h, albedo, p, math.cos(theta), 1.0, energy))
    camera = ctx.core_camera()
    options = dict(light_direction=travel, light_irradiance=energy, phase="HENYEY_GREENSTEIN", anisotropy=g)
    for renderer in RENDERERS["LIT"]:
        image, seconds = _render(ctx, obj, "LIT", renderer, inputs, camera, **options)
        rows.append(_row("LIT", renderer, "slab, sun 35°", image, np.full(3, want), mask, seconds))
    bpy.data.objects.remove(sun)


def _centred(shape):
    affine = np.eye(4)
    affine[:3, 3] = -(np.array(shape) - 1) / 2.0
    return affine


def run(ctx):
    rows = []
    for build in (_box, _sphere, _slab):
        ctx.clean_scene()
        build(ctx, rows)
    ctx.note(
        "closed_forms: orthographic, 24² px at pixel centres, STANDARD quality (Cycles 64 samples), reference at "
        "¼ voxel; errors over the pixels away from the objects' edges, relative = error / mean of the closed form"
    )
    return rows


def summary(rows):
    from ..metrics import markdown_table

    table = [
        [
            r["mode"],
            r["scene"],
            r["renderer"],
            f"{r['relative_rmse']:.1e}",
            f"{r['relative_max']:.1e}",
            f"{r['seconds']:.2f} s",
        ]
        for r in rows
    ]
    return markdown_table(["mode", "closed form", "renderer", "RMSE / mean", "max / mean", "time"], table)


def plot(ctx, rows):
    """Time against the error relative to the closed form (not against the converged reference)."""
    return ctx.plot(NAME, rows, title="error against closed forms", error_key="relative_rmse")
