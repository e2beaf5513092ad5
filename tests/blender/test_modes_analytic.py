"""Each optical model in Cycles and EEVEE against closed forms (orthographic views of homogeneous boxes, spheres,
ramps).

Tolerances, and why:
  Cycles  RMSE 2 % of the mean (+0.004): biased ray marching with a jittered start averages the step
          function of the box edge over the samples; the residual is the Jensen gap of exp() over
          the ±1-step count of samples inside, plus the noise of 16 samples (single pixels: 3×).
  EEVEE   RMSE 8 % of the mean (+0.01): froxel slicing integrates σ piecewise-constant over a fixed
          number of view-aligned slices between volumetric start and end, so the box's near and far
          faces are quantised to a slice; and it keeps each froxel's values in 11/10-bit floats
          (EEVEE_FROXEL_PRECISION, 2^-6).
Where a closed form is sensitive to it, a test also shows that its bound tells σ = −ln(1 − α)/Δ from α/Δ.

Cycles 5.1+ translates every volume object by up to 0.001 object units per axis, from a hash of its name
(compat.cycles_volume_offset): with these 1 mm voxels, up to one voxel. The expectations of the tests whose
picture varies inside the volume (sphere, ramp, blob) are placed where Cycles puts the grid
(cycles_shift); without that, 5.1.2 misses by RMSE 0.033 (sphere), 0.042 (ramp), 0.026 (blob POST) and
5.2.4/5.3.1 by 0.015, 0.027, 0.078 (POST), 0.073 (PRE). The boxes' masks keep 1.5 mm from every edge, more
than the shift, so they need none.
"""

import json
import math

import numpy as np
import pytest
from mathutils import Matrix

from blender_env import bpy, render_to_array
from voxel_optics import compat
from voxel_optics.core import analytic, optics, reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer import TransferFunction

TOLERANCE = {"CYCLES": (0.02, 0.004), "EEVEE": (0.08, 0.01), "OSL": (0.01, 0.004), "VOXEL_OPTICS": (0.005, 0.002)}
N, LO, HI = 24, 4, 20  # the box: voxels LO..HI-1 of an N³ grid of 1 mm voxels
MM = 0.001  # scene units per mm
RES = 24
NO_REACH = pytest.mark.skipif(
    compat.cycles_volume_reach() is None,
    reason="before 5.1 Cycles' volume covers whole leaf nodes, no box around the grid (compat.cycles_volume_reach)",
)
ALPHA = 0.08  # opacity per voxel inside


def scene_camera(scene, scale=0.03, res=RES):
    """The scene's orthographic test camera (ortho_camera) as a core.camera.Camera, for the reference."""
    return Camera(
        matrix_world=np.array(scene.camera.matrix_world),
        type="ORTHO",
        ortho_scale=scale,
        clip_start=0.001,
        clip_end=1.0,
        resolution_x=res,
        resolution_y=res,
    )


def step_tf(alpha=ALPHA, colour=(1.0, 1.0, 1.0)):
    """Opacity α for values ≥ 0.5, 0 below: σ is constant inside the box's cell boundary."""
    return TransferFunction(
        name="step",
        color_points=np.array([[0.0, *colour], [1.0, *colour]]),
        opacity_points=np.array([[0.0, 0.0], [0.499, 0.0], [0.501, alpha], [1.0, alpha]]),
    )


def import_array(tmp_path, data, name, spacing=(1.0, 1.0, 1.0), tf=None):
    affine = np.diag([*spacing, 1.0])
    affine[:3, 3] = -(np.array(data.shape) - 1) / 2 * np.array(spacing)  # centred on the origin
    path = tmp_path / f"{name}.npz"
    np.savez(path, volume=data.astype(np.float32), affine=affine)
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path), unit_scale="MM") == {"FINISHED"}
    obj = bpy.context.active_object
    if tf is not None:
        obj.data.voxel_optics.transfer_function_json = json.dumps(tf.to_dict())
    return obj


def ortho_camera(scene, scale=0.03, res=RES):
    data = bpy.data.cameras.new("ortho")
    data.type, data.ortho_scale, data.clip_start, data.clip_end = "ORTHO", scale, 0.001, 1.0
    camera = bpy.data.objects.new("ortho", data)
    scene.collection.objects.link(camera)
    camera.matrix_world = Matrix.Translation((0.0, 0.0, 0.1))  # looking down −Z
    scene.camera = camera
    scene.render.resolution_x = scene.render.resolution_y = res
    return camera


def cycles_shift(obj, engine="CYCLES"):
    """World (x, y, z) by which `engine` moves the volume object when it renders it: Cycles 5.1+'s name-hashed
    offset (compat.cycles_volume_offset, up to 1 mm = one voxel here), none in EEVEE or before 5.1."""
    return np.array(compat.cycles_volume_offset(obj)) if engine == "CYCLES" else np.zeros(3)


def pixel_centres(scale=0.03, res=RES):
    """World x, y of each pixel centre of the orthographic camera above (row 0 at the top)."""
    c = ((np.arange(res) + 0.5) / res - 0.5) * scale
    return np.meshgrid(c, -c, indexing="xy")


def render(scene, tmp_path, mode, engine, obj, quality="STANDARD"):
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, quality=quality) == {"FINISHED"}
    scene.cycles.samples = 16
    scene.cycles.filter_width = 0.01  # point-sample each pixel's centre, as the closed forms do
    scene.render.filter_size = 0.0  # EEVEE's pixel filter, likewise
    scene.eevee.volumetric_tile_size = "1"
    return render_to_array(scene, tmp_path / f"{mode}_{engine}.exr")[..., :3]


def box(scene, tmp_path, touching=False):
    """The box of voxels LO..HI-1 (``touching``: along x it runs the grid's whole width, to its faces, where
    Blender's volumes end) in a grid of 0s; (object, inside mask, outside mask, σ, length along the view)."""
    data = np.zeros((N, N, N), np.float32)
    if touching:
        data[:, LO:HI, LO:HI] = 1.0
    else:
        data[LO:HI, LO:HI, LO:HI] = 1.0
    obj = import_array(tmp_path, data, "edge_box" if touching else "box", tf=step_tf())
    ortho_camera(scene)
    x, y = pixel_centres()
    half = (HI - LO) / 2 * MM
    half_x = N / 2 * MM if touching else half
    inside = (np.abs(x) < half_x - 1.5 * MM) & (np.abs(y) < half - 1.5 * MM)
    outside = (np.abs(x) > half_x + 1.5 * MM) | (np.abs(y) > half + 1.5 * MM)
    sigma = -math.log1p(-ALPHA) / MM  # per scene unit: reference length one voxel
    return obj, inside, outside, sigma, (HI - LO) * MM


def check(engine, got, want, mask, what):
    """RMSE over the mask within abs + rel·mean|want|, and no pixel beyond three times that (noise)."""
    rel, absolute = TOLERANCE[engine]
    want = np.broadcast_to(want, got.shape)[mask]
    err = got[mask] - want
    bound = absolute + rel * float(np.mean(np.abs(want)))
    rmse = float(np.sqrt(np.mean(err**2)))
    print(f"{engine} {what}: rmse {rmse:.5f}, max {np.abs(err).max():.5f}, bound {bound:.5f}")
    assert rmse <= bound, f"{engine} {what}: RMSE {rmse:.4f} > {bound:.4f}"
    assert np.abs(err).max() <= 3 * bound, f"{engine} {what}: max error {np.abs(err).max():.4f} > {3 * bound:.4f}"


@pytest.mark.parametrize("touching", [False, True], ids=["inside", "touching the grid's faces"])
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_xray_of_a_box_is_exp_minus_sigma_L(clean_scene, tmp_path, engine, touching):
    obj, inside, outside, sigma, length = box(clean_scene, tmp_path, touching)
    image = render(clean_scene, tmp_path, "XRAY", engine, obj)
    want = float(analytic.slab_transmittance(sigma, length))
    check(engine, image.mean(axis=2), want, inside, "X-ray inside")
    check(engine, image.mean(axis=2), 1.0, outside, "X-ray outside (white back-light)")


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS"])
def test_opacity_scale_is_one_optical_thickness_in_every_renderer(clean_scene, tmp_path, engine):
    """X-ray of the box at Opacity Scale 0.1: T = exp(−0.1·σ·L) whichever renderer (the OSL shader and the
    engine once ignored the scale and showed exp(−σ·L))."""
    obj, inside, outside, sigma, length = box(clean_scene, tmp_path)
    obj.data.voxel_optics.opacity_scale = 0.1
    image = render(clean_scene, tmp_path, "XRAY", engine, obj)
    want = float(analytic.slab_transmittance(0.1 * sigma, length))
    check(engine, image.mean(axis=2), want, inside, "X-ray at Opacity Scale 0.1")


BOX_CLOSED_FORMS = {
    "XRAY": lambda sigma, length: float(analytic.slab_transmittance(sigma, length)),
    "EMISSION_ABSORPTION": lambda sigma, length: float(analytic.emission_absorption_constant(1.0, sigma, length)),
    "EMISSION": lambda sigma, length: float(analytic.emission_only_constant(1.0, sigma, length)),
}


EEVEE_FROXEL_PRECISION = 2.0**-6
"""EEVEE keeps each froxel's extinction, emission and scattering in R11F_G11F_B10F textures (6-bit mantissas in red
and green, 5 in blue): its volume values are good to about 2^-6 of themselves (seen: the box's emission 1.4 % low
at 64, 128 and 256 slices alike, its X-ray within 0.1 %)."""


@pytest.mark.parametrize("mode", sorted(BOX_CLOSED_FORMS))
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_the_box_shows_extinction_not_opacity(clean_scene, tmp_path, engine, mode):
    """σ = −ln(1 − α)/Δ, not α/Δ (4.2 % less at α = 0.08): at FINAL quality each native renderer's image of the
    white box is within half the gap between the closed forms of σ and of α-as-σ (plus, in EEVEE, its froxels'
    precision), and that bound is smaller than the gap: a material that used α as σ fails. Measured (5.3): Cycles
    ≤ 1e-3 of the gap in every mode; EEVEE 0.03 of it (X-ray), 0.35 (emission, 1.4 % low) and 0.64 (EA: its
    froxels' 2^-6 is as large as EA's 2 % gap here, so EEVEE's EA cannot tell; its X-ray and emission do)."""
    obj, inside, _, sigma, length = box(clean_scene, tmp_path)
    image = render(clean_scene, tmp_path, mode, engine, obj, quality="FINAL").mean(axis=2)
    closed_form = BOX_CLOSED_FORMS[mode]
    want, wrong = closed_form(sigma, length), closed_form(ALPHA / MM, length)
    error = float(np.sqrt(np.mean((image[inside] - want) ** 2)))
    bias = float(np.mean(image[inside]) - want)
    gap = abs(want - wrong)
    allowed = 0.5 * gap + (EEVEE_FROXEL_PRECISION * want if engine == "EEVEE" else 0.0)
    print(f"{engine} {mode}: RMSE {error:.5f} (bias {bias:+.5f}), allowed {allowed:.5f}, α-as-σ gap {gap:.5f}")
    assert gap / want > 0.015
    assert error < allowed, f"{engine} {mode}: RMSE {error:.4f} > {allowed:.4f} (the α-as-σ gap is {gap:.4f})"
    if not (engine == "EEVEE" and mode == "EMISSION_ABSORPTION"):
        assert allowed < gap  # the bound tells σ from α


ROTATION = Matrix.Rotation(math.radians(30.0), 3, "Z") @ Matrix.Rotation(math.radians(90.0), 3, "X")
SPACING = (1.0, 2.0, 1.5)  # mm: the view ray runs along index j (2 mm voxels); i and k lie in the image


def rotated_affine(shape):
    """Index → world mm of a grid of ``shape`` on voxels of SPACING turned by ROTATION (index j → world +z, i and
    k in the image plane), centred on the origin."""
    affine = np.eye(4)
    affine[:3, :3] = np.array(ROTATION) @ np.diag(SPACING)
    affine[:3, 3] = -affine[:3, :3] @ ((np.array(shape) - 1) / 2)
    return affine


def rotated_import(tmp_path, data, name, tf):
    """``data`` imported on rotated_affine's voxels; returns (object, its index → world mm matrix)."""
    affine = rotated_affine(data.shape)
    path = tmp_path / f"{name}.npz"
    np.savez(path, volume=data.astype(np.float32), affine=affine)
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path), unit_scale="MM") == {"FINISHED"}
    obj = bpy.context.active_object
    obj.data.voxel_optics.transfer_function_json = json.dumps(tf.to_dict())
    return obj, affine


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS"])
def test_xray_and_emission_absorption_through_rotated_anisotropic_voxels(clean_scene, tmp_path, engine):
    """The box on voxels of 1 × 2 × 1.5 mm, turned so that the view runs along its 2 mm axis and its other two
    axes lie at 30° in the image: T = e^(−σL) with L = 16 × 2 mm and σ per reference length (one mean voxel,
    1.5 mm), and the footprint a 16 × 24 mm rectangle at 30°. A renderer that took index space for world space, or
    the mean spacing for the spacing along the ray, misses by far more than the tolerance."""
    data = np.zeros((N, N, N), np.float32)
    data[LO:HI, LO:HI, LO:HI] = 1.0
    colour = np.array([0.9, 0.5, 0.2])
    obj, affine = rotated_import(tmp_path, data, "turned", step_tf(colour=tuple(colour)))
    voxel = obj.data.voxel_optics.voxel_size
    assert voxel == pytest.approx(np.mean(SPACING) * MM, rel=1e-6)  # the reference length: the mean spacing
    ortho_camera(clean_scene, scale=0.04, res=32)
    x, y = pixel_centres(scale=0.04, res=32)
    shift = cycles_shift(obj, engine) / MM
    world = np.stack([x.ravel() / MM - shift[0], y.ravel() / MM - shift[1], np.zeros(x.size)], axis=1)
    index = (np.linalg.inv(affine) @ np.c_[world, np.ones(len(world))].T)[:3].T  # (i, ·, k) of each pixel's ray
    u, w = index[:, 0].reshape(x.shape), index[:, 2].reshape(x.shape)
    lo, hi = LO - 0.5, HI - 0.5  # the box's cell faces in index units
    margin = 1.5  # voxels (1.5 mm along i, 2.25 mm along k): the blended faces and Cycles' shift
    inside = (u > lo + margin) & (u < hi - margin) & (w > lo + margin) & (w < hi - margin)
    outside = (u < lo - margin) | (u > hi + margin) | (w < lo - margin) | (w > hi + margin)
    assert inside.sum() > 60 and outside.sum() > 60
    sigma = -math.log1p(-ALPHA) / voxel
    length = (HI - LO) * SPACING[1] * MM
    if engine == "VOXEL_OPTICS":
        # one jittered sample per pixel at a one-voxel (1.5 mm) step: 32 mm is 21.3 steps, so each pixel's τ is
        # 21 or 22 steps' worth (σΔ = 0.083 apart): noise of 0.47·σΔ in τ around an unbiased mean. The pixels'
        # mean is held to the engine's bound, each pixel to that noise (three of its standard deviations).
        def measure(image, want, mask, what):
            check(engine, np.atleast_1d(image[mask].mean()), want, np.ones(1, bool), what + " (mean)")
            noise = 0.47 * -math.log1p(-ALPHA) * float(np.mean(want))
            assert np.abs(image[mask] - want).max() <= 3 * noise + 1e-4, what
    else:

        def measure(image, want, mask, what):
            check(engine, image, want, mask, what)

    image = render(clean_scene, tmp_path, "XRAY", engine, obj).mean(axis=2)
    measure(image, float(analytic.slab_transmittance(sigma, length)), inside, "rotated anisotropic X-ray")
    measure(image, 1.0, outside, "rotated anisotropic X-ray outside")
    image = render(clean_scene, tmp_path, "EMISSION_ABSORPTION", engine, obj)
    want = analytic.emission_absorption_constant(colour, sigma, length)
    for channel in range(3):
        measure(image[..., channel], float(want[channel]), inside, f"rotated anisotropic EA {channel}")
        measure(image[..., channel], 0.0, outside, "rotated anisotropic EA outside")


def shaded_sphere_closed_form(b, radius, sigma, colour, shading, samples=4000):
    """Blinn–Phong emission–absorption of the sphere f = 0.5 + (R − r)/2R (the step TF: σ and colour c where
    f ≥ 0.5, i.e. r ≤ R; f slopes all the way in, so the gradient is radial everywhere inside) under a headlight
    along the view (l = v = h = +z), in one dimension: along the ray at impact parameter b the normal is the radial
    direction, n·l = z/r, and I(b) = ∫ σ e^(−σs) (c (k_a + k_d max(0, n·l)) + k_s max(0, n·l)^p) ds over the
    chord. Independent of the renderers' grids, gradients and marching."""
    out = np.zeros_like(b, dtype=np.float64)
    for index, impact in np.ndenumerate(b):
        if impact >= radius:
            continue
        half = math.sqrt(radius * radius - impact * impact)
        s = (np.arange(samples) + 0.5) / samples * 2 * half
        z = half - s
        n_l = np.maximum(z / np.sqrt(impact * impact + z * z), 0.0)
        shade = colour * (shading.ambient + shading.diffuse * n_l) + shading.specular * n_l**shading.shininess
        weight = sigma * np.exp(-sigma * s) * (2 * half / samples)
        out[index] = float(np.sum(weight * shade))
    return out


@pytest.mark.parametrize("engine", ["OSL", "VOXEL_OPTICS"])
def test_shaded_sphere_has_radial_normals_on_rotated_anisotropic_voxels(clean_scene, tmp_path, engine):
    """A sphere of radius 8 mm (f = 0.5 + (R − r)/2R: a radial gradient) sampled on the turned 1 × 2 × 1.5 mm
    voxels, SHADED under the headlight, against shaded_sphere_closed_form. Measured (5.3): RMSE 0.008 (OSL) and
    0.014 (the engine, jittered); core.reference's 0.007 at a 0.1-voxel step (0.0012 on unturned 1 mm voxels: the
    rest is central differences over 2 mm); the same image without its diffuse and specular terms is 0.32 off.
    Normals taken in index space tilt by tens of degrees here."""
    from voxel_optics.core.composite import ShadingParams

    radius = 8.0  # mm
    shape = (30, 15, 20)  # 30 × 30 × 30 mm around the centre
    affine = rotated_affine(shape)
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    r = np.linalg.norm(ijk @ affine[:3, :3].T + affine[:3, 3], axis=1).reshape(shape)
    data = np.clip(0.5 + (radius - r) / (2 * radius), 0.0, 1.0)
    alpha, colour = 0.3, 0.8
    obj, _ = rotated_import(tmp_path, data, "shaded", step_tf(alpha=alpha, colour=(colour,) * 3))
    ortho_camera(clean_scene, scale=0.024, res=24)
    image = render(clean_scene, tmp_path, "SHADED", engine, obj, quality="FINAL").mean(axis=2)
    x, y = pixel_centres(scale=0.024, res=24)
    b = np.hypot(x, y) / MM
    sigma = -math.log1p(-alpha) / np.mean(SPACING)  # per mm: the reference length is the mean spacing
    want = shaded_sphere_closed_form(b, radius, sigma, colour, ShadingParams())
    flat = shaded_sphere_closed_form(b, radius, sigma, colour, ShadingParams(diffuse=0.0, specular=0.0))
    disc = b < 0.75 * radius  # off the silhouette, where a one-voxel shell under the pixel varies fast
    error = float(np.sqrt(np.mean((image[disc] - want[disc]) ** 2)))
    spread = float(np.sqrt(np.mean((want[disc] - flat[disc]) ** 2)))
    largest = float(np.abs(image - want)[disc].max())
    print(f"{engine} SHADED: RMSE {error:.4f} (max {largest:.4f}); the unshaded image is {spread:.4f} off")
    assert spread > 0.2
    assert error < 0.08 * spread, f"{engine} SHADED: RMSE {error:.4f} against radial normals"


LIT_ALBEDO = 0.02  # low: what Cycles scatters more than once adds ~albedo of single scattering


@pytest.mark.parametrize("phase, anisotropy", [("HENYEY_GREENSTEIN", 0.3), ("RAYLEIGH", 0.0)])
@pytest.mark.parametrize("engine", ["CYCLES", "VOXEL_OPTICS"])
def test_lit_slab_single_scattering(clean_scene, tmp_path, engine, phase, anisotropy, request):
    """A slab 10 mm thick (40 × 40 × 10 voxels of 1 in a grid of 0s, the step TF), a Sun of strength E = 1250 W/m²
    at 35° from the normal, seen from above: core.analytic.slab_single_scattering_reflected. The engine scatters
    once (its LIT is SHADOWS times E·p; measured −0.8 % at the engine's one-voxel step, jittered); Cycles' LIT
    scatters up to four times (volume bounces 4): measured +2.1 % (HG backward, g = 0.3) and +1.1 % (Rayleigh)
    at albedo 0.02, with the noise of 64 samples (at 0.05: +5.0 % and +2.4 %). Cycles before 5.2 is darker than
    that (Rayleigh: 4.2 −6.5 %, 4.5 −13.3 %, 5.0 −6.5 %; HG 4.5 −12.6 %; 5.1 not measured; the same with the
    grids written half a voxel back or not): expected to fail there, strictly, so a fixed Blender is noticed."""
    if engine == "CYCLES" and bpy.app.version < (5, 2, 0):
        request.applymarker(pytest.mark.xfail(strict=True, reason="Cycles before 5.2 scatters 6-13 % less light"))
    data = np.zeros((44, 44, 14), np.float32)
    data[2:42, 2:42, 2:12] = 1.0  # (a grid of 1s alone is one constant tile, with no bounds to render)
    tf = step_tf(alpha=0.1, colour=(LIT_ALBEDO,) * 3)
    obj = import_array(tmp_path, data, "slab", tf=tf)
    obj.data.voxel_optics_classify.phase, obj.data.voxel_optics_classify.anisotropy = phase, anisotropy
    ortho_camera(clean_scene, scale=0.01, res=8)
    sun_data = bpy.data.lights.new("sun", "SUN")
    sun_data.energy, sun_data.angle = 1250.0, 0.0
    sun = bpy.data.objects.new("sun", sun_data)
    clean_scene.collection.objects.link(sun)
    theta = math.radians(35.0)
    sun.matrix_world = Matrix.Rotation(theta, 4, "Y")  # its −Z (the way light travels) tilted toward +x
    travel = -np.array(sun.matrix_world)[:3, 2]
    image = render(clean_scene, tmp_path, "LIT", engine, obj)
    if engine == "CYCLES":
        clean_scene.cycles.samples = 64
        image = render_to_array(clean_scene, tmp_path / "lit64.exr")[..., :3]
    sigma = -math.log1p(-0.1) / MM
    p = float(optics.phase_value(phase, float(travel @ np.array([0.0, 0.0, 1.0])), anisotropy))
    want = float(analytic.slab_single_scattering_reflected(sigma, 10 * MM, LIT_ALBEDO, p, math.cos(theta), 1.0, 1250.0))
    got = float(image.mean())
    print(f"{engine} LIT {phase}: {got:.5f} vs closed form {want:.5f} ({got / want - 1:+.2%})")
    assert got == pytest.approx(want, rel=0.015 if engine == "VOXEL_OPTICS" else 0.04)


@pytest.mark.parametrize("touching", [False, True], ids=["inside", "touching the grid's faces"])
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_emission_absorption_of_a_box_is_c_times_one_minus_exp(clean_scene, tmp_path, engine, touching):
    obj, inside, outside, sigma, length = box(clean_scene, tmp_path, touching)
    colour = np.array([0.9, 0.5, 0.2])
    obj.data.voxel_optics.transfer_function_json = json.dumps(step_tf(colour=tuple(colour)).to_dict())
    image = render(clean_scene, tmp_path, "EMISSION_ABSORPTION", engine, obj)
    want = analytic.emission_absorption_constant(colour, sigma, length)
    for channel in range(3):
        check(engine, image[..., channel], float(want[channel]), inside, f"EA channel {channel}")
        check(engine, image[..., channel], 0.0, outside, "EA outside")


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_emission_only_is_linear_in_length(clean_scene, tmp_path, engine):
    """A sphere seen emission-only: each pixel is c·σ·chord(b), linear in the chord length."""
    radius_vox = 8.0
    c = np.arange(N) - (N - 1) / 2
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    data = np.clip(radius_vox - np.sqrt(x * x + y * y + z * z) + 0.5, 0.0, 1.0)  # 0.5 iso at r = R exactly
    obj = import_array(tmp_path, data, "sphere", tf=step_tf(alpha=0.02))
    ortho_camera(clean_scene)
    image = render(clean_scene, tmp_path, "EMISSION", engine, obj).mean(axis=2)
    px, py = pixel_centres()
    shift = cycles_shift(obj, engine)
    b = np.hypot(px - shift[0], py - shift[1])
    radius = radius_vox * MM
    sigma = -math.log1p(-0.02) / MM
    want = sigma * analytic.sphere_chord_length(radius, b)
    interior = b < radius - 1.5 * MM
    check(engine, image, want, interior, "emission = cσL")
    check(engine, image, 0.0, b > radius + 1.5 * MM, "emission outside")


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_ramp_shows_the_transfer_functions_colours_in_order(clean_scene, tmp_path, engine):
    """Values rise linearly along x; emission-only, each column shows the TF colour at its value, in order.

    The expected image is core.reference's float64 ray cast of the same grid, TF and camera (fine
    step): it includes the trilinear blend at the box faces, which no closed form does. (EEVEE reads
    grids as half floats: the outside value is kept near the ramp so they stay exact enough.)
    """
    data = np.full((N, N, N), -1.0, np.float32)  # outside: −1, which the TF makes invisible
    ramp = np.linspace(0.0, 1.0, HI - LO)
    data[LO:HI, LO:HI, LO:HI] = ramp[:, None, None]
    colours = np.array([[0.0, 1.0, 0.0, 0.0], [0.5, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 1.0]])  # red → green → blue
    opacity = np.array([[-0.001, 0.0], [0.0, 0.05], [1.0, 0.05]])
    tf = TransferFunction(name="rgb", color_points=colours, opacity_points=opacity)
    obj = import_array(tmp_path, data, "ramp", tf=tf)
    ortho_camera(clean_scene)
    image = render(clean_scene, tmp_path, "EMISSION", engine, obj)
    affine = np.diag([MM, MM, MM, 1.0])
    affine[:3, 3] = -(N - 1) / 2 * MM + cycles_shift(obj, engine)
    camera = scene_camera(clean_scene)
    want = reference.render(data, affine, tf, camera, "EMISSION", step_voxels=0.05).image
    px, py = pixel_centres()
    shift = cycles_shift(obj, engine)
    value = ((px - shift[0]) / MM + (N - 1) / 2 - LO) / (HI - 1 - LO)  # the ramp's value at each pixel's x
    # Half a voxel clear of the ramp's ends, where the TF turns invisible within 0.001 of the value: a pixel
    # within a few hundredths of a voxel of that edge (as Cycles 5.1's shift of "ramp" puts column 6) loses
    # or gains whole samples (seen: 0.048 = one of 16; Blender 5.0 does the same with the object moved there).
    edge = 0.5 / (HI - 1 - LO)
    inside = (np.abs(py - shift[1]) < (HI - LO) / 2 * MM - 1.5 * MM) & (value > edge) & (value < 1.0 - edge)
    for channel in range(3):
        check(engine, image[..., channel], want[..., channel], inside, f"ramp channel {channel}")
    middle = RES // 2
    hue = np.argmax(image[middle], axis=1)[inside[middle] & (image[middle].max(axis=1) > 0.05)]
    assert list(dict.fromkeys(hue)) == [0, 1, 2], f"colours out of order: {hue}"


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_cutting_plane_removes_exactly_its_half_space(clean_scene, tmp_path, engine):
    obj, inside, outside, sigma, length = box(clean_scene, tmp_path)
    assert bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE") == {"FINISHED"}
    plane = next(o for o in bpy.data.objects if o.voxel_optics_plane.is_cutting_plane)
    plane.location = (0.002, 0.0, 0.0)
    plane.rotation_euler = (0.0, math.pi / 2, 0.0)  # local +Z → world +X: keeps x ≥ 2 mm
    image = render(clean_scene, tmp_path, "EMISSION_ABSORPTION", engine, obj).mean(axis=2)
    x, _ = pixel_centres()
    removed = inside & (x < 0.002 - 1.0 * MM)
    kept = inside & (x > 0.002 + 1.0 * MM)
    check(engine, image, 0.0, removed, "beyond the plane")
    want = float(np.mean(analytic.emission_absorption_constant(np.ones(3), sigma, length)))
    check(engine, image, want, kept, "kept side")


def test_cycles_reads_a_cubes_depth_in_proportion(clean_scene, tmp_path):
    """Cubes of 1, 16 and 32 voxels on a side in a border of 0s, a linear-opacity TF at Opacity Scale 0.1, Cycles
    at STANDARD: −ln T and the emission grow with the depth as core.reference says under Blender's boundary rule
    (ratio ≈ 2.007 both). A review once measured T16 = 0.332, T32 = 0.121 and I32/I16 = 1.944 (4 % short); on
    5.3 this set-up gives T16 = 0.3325, T32 = 0.1097 and 2.007, within 0.1 % of the reference's ratio."""
    tf = TransferFunction("linear", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0.0, 0.0], [1.0, 0.5]])
    got, want = {}, {}
    for n in (16, 32):
        for item in list(bpy.data.objects):
            bpy.data.objects.remove(item)
        data = np.zeros((n + 4,) * 3, np.float32)
        data[2:-2, 2:-2, 2:-2] = 1.0
        obj = import_array(tmp_path, data, f"cube{n}", tf=tf)
        obj.data.voxel_optics.opacity_scale = 0.1
        ortho_camera(clean_scene, scale=0.004, res=4)
        affine = np.diag([MM, MM, MM, 1.0])
        affine[:3, 3] = -(n + 3) / 2 * MM + cycles_shift(obj)
        for mode in ("XRAY", "EMISSION"):
            image = render(clean_scene, tmp_path, mode, "CYCLES", obj).mean()
            got[n, mode] = -math.log(image) if mode == "XRAY" else image
            camera = scene_camera(clean_scene, 0.004, 4)
            reach = compat.cycles_volume_reach() or reference.BLEND_REACH  # (transparent outside: either does)
            options = dict(step_voxels=0.1, voxel_size=MM, outside=0.0, reach=reach)
            ref = reference.render(data, affine, tf.scaled(0.1), camera, mode, **options).image.mean()
            want[n, mode] = -math.log(ref) if mode == "XRAY" else ref
    for mode in ("XRAY", "EMISSION"):
        ratio, expected = got[32, mode] / got[16, mode], want[32, mode] / want[16, mode]
        print(f"{mode}: Cycles {ratio:.4f}, reference {expected:.4f}")
        assert ratio == pytest.approx(expected, rel=5e-3)


def _boundary_scene(name):
    """(data, TF) of the boundary-rule cases: a box touching the grid's x faces, a linear sphere, a Gaussian blob;
    a smooth TF (linear opacity), under which blending toward empty past the last voxel shows."""
    c = np.arange(N) - (N - 1) / 2
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    if name == "edge box":
        data = np.zeros((N, N, N), np.float32)
        data[:, LO:HI, LO:HI] = 1.0
    elif name == "sphere":
        data = np.clip(1.0 - np.sqrt(x * x + y * y + z * z) / 9.0, 0.0, None).astype(np.float32)
    else:
        data = np.exp(-(x * x + y * y + z * z) / (2 * 4.0**2)).astype(np.float32)
    tf = TransferFunction("smooth", [[0.0, 0.2, 0.5, 1.0], [1.0, 1.0, 0.9, 0.6]], [[0.0, 0.0], [1.0, 0.25]])
    return data, tf


@NO_REACH
@pytest.mark.parametrize("name", ["edge box", "sphere", "blob"])
def test_cycles_matches_the_reference_under_blenders_boundary_rule(clean_scene, tmp_path, name):
    """Cycles (64 samples, emission–absorption) against core.reference with Blender's boundary rule (values blend
    toward the grid's background past the last voxel centres, reference.render(outside=...), where Cycles' volume
    ends: compat.cycles_volume_reach): the largest pixel
    error stays within twice Cycles' own noise floor (the largest difference between two seeds). Under the
    marchers' clamp-to-edge rule the box touching the grid's faces is off by far more at those faces. Measured
    (5.3): max error 0.0084, 0.0014, 0.0007 against noise floors 0.0093, 0.0014, 0.0008; under the clamp rule
    0.58, 0.0014, 0.0102."""
    data, tf = _boundary_scene(name)
    obj = import_array(tmp_path, data, name.replace(" ", "_"), tf=tf)
    ortho_camera(clean_scene)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES", quality="FINAL") == {"FINISHED"}
    clean_scene.cycles.samples, clean_scene.cycles.filter_width = 64, 0.01
    images = []
    for seed in (0, 1):
        clean_scene.cycles.seed = seed
        images.append(render_to_array(clean_scene, tmp_path / f"seed{seed}.exr")[..., :3].astype(np.float64))
    affine = np.diag([MM, MM, MM, 1.0])
    affine[:3, 3] = -(N - 1) / 2 * MM + cycles_shift(obj)
    camera = scene_camera(clean_scene)
    outside = float(obj.data.voxel_optics.value_offset)
    options = dict(step_voxels=0.05, voxel_size=MM)
    reach = compat.cycles_volume_reach()
    blended = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", outside=outside, reach=reach, **options)
    blended = blended.image
    clamped = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", **options).image
    floor = float(np.max(np.abs(images[0] - images[1])))
    error = float(np.max(np.abs(images[0] - blended)))
    clamp_error = float(np.max(np.abs(images[0] - clamped)))
    print(f"{name}: max error {error:.4f} (clamp rule {clamp_error:.4f}), noise floor {floor:.4f}")
    assert np.ptp(blended) > 0.1
    assert error <= 2.0 * floor, f"{name}: max error {error:.4f} > 2 × noise floor {floor:.4f}"
    if name == "edge box":
        assert clamp_error > 2.0 * floor  # the rule is what the faces show


@NO_REACH
def test_where_cycles_volume_ends(clean_scene, tmp_path):
    """Where Cycles' volume ends (compat.cycles_volume_reach): a 16 × 16 × 12 grid under a constant-opacity TF, so
    that the emission-only image is σ times the length of each ray inside the volume whatever the values. In 5.1+,
    looking down the z axis, Cycles shows 14 voxels' worth (index −1 … 13: two voxels past the last centre, 11)
    where the blend alone ends at 12 (13 voxels), and its footprint reaches index 17 along x, not 16. The
    reference with that reach matches it within 1 % of the peak at all but a pixel or two (centres within a tenth
    of a voxel of a face); with the blend's reach (BLEND_REACH) every ray is short and a band of pixels is
    missing. (4.2–5.0 cover no box: compat.cycles_volume_reach.)"""
    shape = (16, 16, 12)
    c = [np.arange(k) - (k - 1) / 2 for k in shape]
    x, y, z = np.meshgrid(*c, indexing="ij")
    data = np.exp(-(x * x + y * y + z * z) / (2 * 4.0**2)).astype(np.float32)  # values that vary; opacity doesn't
    tf = TransferFunction("constant", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0.0, 0.2], [1.0, 0.2]])
    obj = import_array(tmp_path, data, "reach", tf=tf)
    scale, res = 0.024, 48
    ortho_camera(clean_scene, scale=scale, res=res)
    image = render(clean_scene, tmp_path, "EMISSION", "CYCLES", obj, quality="FINAL")[..., 0].astype(np.float64)
    affine = np.diag([MM, MM, MM, 1.0])
    affine[:3, 3] = -(np.array(shape) - 1) / 2 * MM + cycles_shift(obj)
    camera = scene_camera(clean_scene, scale, res)
    options = dict(step_voxels=0.05, voxel_size=MM, outside=float(obj.data.voxel_optics.value_offset))
    low, high = reach = compat.cycles_volume_reach()
    cycles_rule = reference.render(data, affine, tf, camera, "EMISSION", reach=reach, **options)
    blend_rule = reference.render(data, affine, tf, camera, "EMISSION", reach=reference.BLEND_REACH, **options)
    sigma_voxel = -math.log(0.8)
    depth = low + shape[2] - 1 + high
    print(f"deepest ray: Cycles {image.max() / sigma_voxel:.3f} voxels, reach {low} … {high}: {depth}")
    assert image.max() == pytest.approx(depth * sigma_voxel, rel=2e-3)
    error = np.abs(image - cycles_rule.image[..., 0])
    blend_error = np.abs(image - blend_rule.image[..., 0])
    print(f"max error: CYCLES_REACH {error.max():.4f}, BLEND_REACH {blend_error.max():.4f} (peak {image.max():.3f})")
    off = int(np.sum(error > 0.01 * image.max()))
    blend_off = int(np.sum(blend_error > 0.01 * image.max()))
    print(f"pixels off by > 1 % of the peak: CYCLES_REACH {off}, BLEND_REACH {blend_off} of {res * res}")
    assert off <= 2  # a pixel centre within a tenth of a voxel of a face can fall either side of it
    assert blend_off > res  # every ray is a voxel short, and a band of pixels along x = 16…17 is missing
    assert blend_error.max() > 0.05 * image.max()


@pytest.mark.parametrize("classification", ["POST", "PRE"])
def test_pre_and_post_classification_match_the_reference(clean_scene, tmp_path, classification):
    """A Gaussian blob under a sharp shell TF: Cycles' pre- and post-classified renders each match the
    reference's same classification, and differ from each other (the option changes what is computed)."""
    c = np.arange(N) - (N - 1) / 2
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    data = np.exp(-(x * x + y * y + z * z) / (2 * 4.0**2)).astype(np.float32)
    colours = np.array([[0.0, 0.1, 0.2, 1.0], [0.5, 1.0, 0.6, 0.1], [1.0, 1.0, 1.0, 1.0]])
    shell = np.array([[0.0, 0.0], [0.45, 0.0], [0.5, 0.6], [0.55, 0.0], [1.0, 0.0]])
    tf = TransferFunction(name="shell", color_points=colours, opacity_points=shell)
    obj = import_array(tmp_path, data, "blob", tf=tf)
    ortho_camera(clean_scene)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.voxel_optics.set_mode(
        mode="EMISSION_ABSORPTION", engine="CYCLES", quality="FINAL", classification=classification
    ) == {"FINISHED"}
    clean_scene.cycles.samples, clean_scene.cycles.filter_width = 32, 0.01
    image = render_to_array(clean_scene, tmp_path / f"{classification}.exr")[..., :3]
    affine = np.diag([MM, MM, MM, 1.0])
    affine[:3, 3] = -(N - 1) / 2 * MM + cycles_shift(obj)
    camera = scene_camera(clean_scene)
    want = {
        k: reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.05, classification=k).image
        for k in ("PRE", "POST")
    }
    mine, other = ("PRE", "POST") if classification == "PRE" else ("POST", "PRE")
    rmse = float(np.sqrt(np.mean((image - want[mine]) ** 2)))
    gap = float(np.sqrt(np.mean((want["PRE"] - want["POST"]) ** 2)))
    print(f"{classification}: rmse vs reference {rmse:.4f}; pre–post gap {gap:.4f}")
    assert gap > 0.02, "the test TF must make pre- and post-classification differ"
    assert rmse < 0.5 * gap, f"{classification}: RMSE {rmse:.4f} against the reference's {mine}"
    assert rmse < float(np.sqrt(np.mean((image - want[other]) ** 2)))


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS"])
def test_two_boxes_one_above_the_other_are_one_radiograph(clean_scene, tmp_path, engine):
    """Every renderer draws every volume of the scene: two boxes stacked along the view are, in X-ray, the
    closed form of their summed length, exp(−σ·2L) (each of them alone is exp(−σL))."""
    first, inside, _, sigma, length = box(clean_scene, tmp_path)
    second = import_array(tmp_path, np.asarray(_box_data(), np.float32), "box_below", tf=step_tf())
    second.location.z = -(HI - LO + 2) * MM  # straight below the first, with a gap: one behind the other
    for obj in (second, first):
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.voxel_optics.set_mode(mode="XRAY", engine=engine) == {"FINISHED"}
    image = render(clean_scene, tmp_path, "XRAY", engine, first)
    check(engine, image.mean(axis=2), float(analytic.slab_transmittance(sigma, 2 * length)), inside, "two boxes")


def _box_data():
    data = np.zeros((N, N, N), np.float32)
    data[LO:HI, LO:HI, LO:HI] = 1.0
    return data
