"""Tests of core.reference: convergence to closed forms, classification, accelerations."""

import numpy as np
import pytest

from voxel_optics.core import analytic, march, reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.composite import ShadingParams
from voxel_optics.core.transfer import TransferFunction


def grey_tf(opacity_points, color=(1.0, 1.0, 1.0)):
    """A TransferFunction of constant colour and the given opacity curve."""
    lo, hi = opacity_points[0][0], opacity_points[-1][0]
    return TransferFunction("test", [[lo, *color], [hi, *color]], opacity_points)


def identity_alpha_tf(color=(1.0, 1.0, 1.0)):
    """α = v on [0, 1]: a field of values 1 − e^(−σΔ0) then has extinction exactly σ."""
    return grey_tf([[0.0, 0.0], [1.0, 1.0]], color)


def ortho_view(center, extent, resolution, azimuth_deg=30.0, elevation_deg=25.0):
    return Camera.orbit(
        center,
        10.0 * extent,
        azimuth_deg,
        elevation_deg,
        type="ORTHO",
        ortho_scale=extent,
        resolution_x=resolution,
        resolution_y=resolution,
        clip_start=0.01,
        clip_end=1e4,
    )


def fitted_order(steps, errors):
    return float(np.polyfit(np.log(steps), np.log(errors), 1)[0])


# affine with 2 mm voxels and an offset, so index and world differ
SPACING = 2.0
AFFINE = np.diag([SPACING, SPACING, SPACING, 1.0])
AFFINE[:3, 3] = [-20.0, 5.0, 3.0]
SHAPE = (20, 20, 20)
CENTER_INDEX = np.array([9.5, 9.5, 9.5])
CENTER_WORLD = AFFINE[:3, :3] @ CENTER_INDEX + AFFINE[:3, 3]


def test_sphere_xray_converges_at_first_order():
    """Homogeneous sphere, XRAY: T(b) = exp(−2σ√(R² − b²)).

    The integrand jumps at the sphere's surface; the midpoint rule counts whole steps inside,
    so each ray's optical depth is off by up to σΔ per crossing, a sawtooth in the surface's
    position that varies from pixel to pixel: the RMSE falls as Δ¹ (order 1).
    """
    radius = 16.0  # scene units (8 voxels)
    field = march.AnalyticField(
        lambda p: (np.linalg.norm(p @ AFFINE[:3, :3].T + AFFINE[:3, 3] - CENTER_WORLD, axis=-1) <= radius) * 0.4, SHAPE
    )
    tf = grey_tf([[0.0, 0.0], [0.4, 0.4]])
    sigma = tf.extinction(0.4, SPACING)
    camera = ortho_view(CENTER_WORLD, 2.2 * radius, 24)
    origins, directions = camera.rays()
    to_center = CENTER_WORLD - origins
    along = np.sum(to_center * directions, axis=-1)
    impact = np.sqrt(np.maximum(np.sum(to_center**2, axis=-1) - along**2, 0.0))
    exact = analytic.sphere_transmittance(sigma, radius, impact)
    steps = np.array([1.0, 0.5, 0.25, 0.125])
    errors = []
    for step in steps:
        image = reference.render(field, AFFINE, tf, camera, "XRAY", step_voxels=step).image[..., 0]
        errors.append(reference.rmse(image, exact))
    order = fitted_order(steps, errors)
    assert 0.8 < order < 1.25, (order, errors)
    assert errors[-1] < 5e-3


def gaussian_alpha_field(peak_depth_per_voxel, width_voxels):
    """Values whose identity-α extinction is a Gaussian blob σ0·exp(−r²/2w²) (σ0Δ0 = peak_depth_per_voxel)."""

    def alpha(p):
        r2 = np.sum((p - CENTER_INDEX) ** 2, axis=-1)
        return -np.expm1(-peak_depth_per_voxel * np.exp(-r2 / (2.0 * width_voxels**2)))

    return march.AnalyticField(alpha, SHAPE)


def test_truncated_gaussian_xray_converges_at_second_order():
    """Gaussian blob cut by the volume box, XRAY against the erf closed form.

    The integrand is smooth along each ray inside the box but does not vanish at the box faces:
    the composite midpoint rule's error is (Δ²/24)·[σ'] at the ends, order 2. (Untruncated, the
    midpoint rule on a Gaussian converges faster than any power — not a useful test.)
    """
    width_voxels = 4.0
    field = gaussian_alpha_field(0.3, width_voxels)
    tf = identity_alpha_tf()
    camera = ortho_view(CENTER_WORLD, 40.0, 24, azimuth_deg=20.0, elevation_deg=35.0)
    origins, directions = camera.rays()
    rays = march.clip_rays(origins.reshape(-1, 3), directions.reshape(-1, 3), np.full(24 * 24, np.inf), AFFINE, SHAPE)
    depth = np.zeros(24 * 24)
    depth[rays.ids] = analytic.gaussian_optical_depth(
        origins.reshape(-1, 3)[rays.ids],
        directions.reshape(-1, 3)[rays.ids],
        CENTER_WORLD,
        0.3 / SPACING,
        width_voxels * SPACING,
        rays.t_enter,
        rays.t_exit,
    )
    exact = np.exp(-depth).reshape(24, 24)
    steps = np.array([2.0, 1.0, 0.5, 0.25])
    errors = [
        reference.rmse(reference.render(field, AFFINE, tf, camera, "XRAY", step_voxels=s).image[..., 0], exact)
        for s in steps
    ]
    order = fitted_order(steps, errors)
    assert 1.8 < order < 2.3, (order, errors)
    assert errors[-1] < 1e-4


def test_sampled_gaussian_volume_converges_near_the_closed_form():
    """On a grid the limit is the trilinear field's integral: close to the closed form, limited by the voxels."""
    blob, affine = analytic.gaussian_volume(n=24, spacing_mm=1.0, width_mm=4.0, peak=1.0)
    sigma_peak = 0.3  # per voxel = per mm
    data = -np.expm1(-sigma_peak * blob)  # identity-α values of a Gaussian extinction
    tf = identity_alpha_tf()
    camera = ortho_view((0.0, 0.0, 0.0), 30.0, 16)
    result, step = reference.converged(data, affine, tf, camera, "XRAY", tol=2e-4, step_voxels=1.0)
    assert result.stats["converged"] and step <= 0.5
    origins, directions = camera.rays()
    exact = np.exp(-analytic.gaussian_optical_depth(origins, directions, (0, 0, 0), sigma_peak, 4.0))
    assert reference.rmse(result.image[..., 0], exact) < 3e-3


def homogeneous_box(shape=(8, 8, 8), value=1.0):
    return np.full(shape, value)


def down_camera(shape, resolution=None, spacing=1.0):
    """Orthographic camera looking down −Z at a box of ``shape`` voxels at the origin, pixel centres on voxel
    centres."""
    nx, ny, _ = shape
    center = (0.5 * (nx - 1) * spacing, 0.5 * (ny - 1) * spacing)
    return Camera.look_at(
        (center[0], center[1], 50.0),
        (center[0], center[1], 0.0),
        type="ORTHO",
        ortho_scale=nx * spacing,
        resolution_x=resolution or nx,
        resolution_y=resolution or ny,
        clip_start=0.01,
    )


def test_optical_models_on_a_homogeneous_box_are_exact_at_any_step():
    data = homogeneous_box()
    tf = grey_tf([[0.0, 0.0], [1.0, 0.3]], color=(0.2, 0.5, 1.0))
    camera = down_camera(data.shape)
    sigma = tf.extinction(1.0, 1.0)
    length = 8.0
    background = np.array([0.1, 0.0, 0.3])
    for step in (0.3, 1.0, 2.5):
        ea = reference.render(
            data, np.eye(4), tf, camera, "EMISSION_ABSORPTION", step_voxels=step, background=background
        )
        expected = analytic.emission_absorption_constant([0.2, 0.5, 1.0], sigma, length, background)
        np.testing.assert_allclose(ea.image, np.broadcast_to(expected, ea.image.shape), rtol=1e-12)
        np.testing.assert_allclose(ea.alpha, 1 - np.exp(-sigma * length), rtol=1e-12)
        xray = reference.render(data, np.eye(4), tf, camera, "XRAY", step_voxels=step)
        np.testing.assert_allclose(xray.image, np.exp(-sigma * length), rtol=1e-12)
        emission = reference.render(data, np.eye(4), tf, camera, "EMISSION", step_voxels=step)
        np.testing.assert_allclose(
            emission.image[0, 0], analytic.emission_only_constant([0.2, 0.5, 1.0], sigma, length), rtol=1e-12
        )


def test_value_modes_on_a_ramp():
    data, affine = analytic.ramp_volume(shape=(6, 6, 10), axis=2, low=0.0, high=0.9)
    tf = TransferFunction("ramp", [[0.0, 0, 0, 0], [1.0, 1, 0.5, 0.25]], [[0.0, 0.1], [1.0, 0.1]])
    camera = Camera.look_at((0, 0, 40), (0, 0, 0), type="ORTHO", ortho_scale=6.0, resolution_x=4, resolution_y=4)
    mip = reference.render(data, affine, tf, camera, "MIP", step_voxels=0.25)
    minip = reference.render(data, affine, tf, camera, "MINIP", step_voxels=0.25)
    average = reference.render(data, affine, tf, camera, "AVERAGE", step_voxels=0.25)
    # clamp-to-edge: the top and bottom half voxels hold 0.9 and 0; the mean by length is 0.45
    np.testing.assert_allclose(mip.image, np.broadcast_to(tf.color(0.9), mip.image.shape), atol=1e-12)
    np.testing.assert_allclose(minip.image, np.broadcast_to(tf.color(0.0), minip.image.shape), atol=1e-12)
    np.testing.assert_allclose(average.image, np.broadcast_to(tf.color(0.45), average.image.shape), atol=1e-12)
    assert np.all(mip.alpha == 1.0)


def test_isosurface_hits_the_sphere_where_geometry_says():
    radius = 12.0
    field = march.AnalyticField(
        lambda p: radius - np.linalg.norm(p @ AFFINE[:3, :3].T + AFFINE[:3, 3] - CENTER_WORLD, axis=-1), SHAPE
    )
    tf = TransferFunction("iso", [[-1.0, 0.8, 0.6, 0.4], [1.0, 0.8, 0.6, 0.4]], [[-1.0, 1.0], [1.0, 1.0]])
    shading = ShadingParams(ambient=0.25, diffuse=0.75, specular=0.0)
    camera = Camera.look_at(
        CENTER_WORLD + [0.0, 0.0, 60.0], CENTER_WORLD, type="ORTHO", ortho_scale=32.0, resolution_x=16, resolution_y=16
    )
    result = reference.render(field, AFFINE, tf, camera, "ISOSURFACE", iso_value=0.0, step_voxels=1.0, shading=shading)
    origins, directions = camera.rays()
    to_center = CENTER_WORLD - origins
    along = np.sum(to_center * directions, axis=-1)
    impact2 = np.sum(to_center**2, axis=-1) - along**2
    hit = impact2 < radius**2
    np.testing.assert_array_equal(result.alpha > 0, hit)
    # headlight: n·l = cos of the angle between the outward normal and the view, √(1 − b²/R²)
    cosine = np.sqrt(np.maximum(1.0 - impact2 / radius**2, 0.0))
    expected = np.array([0.8, 0.6, 0.4]) * (0.25 + 0.75 * cosine)[..., None]
    np.testing.assert_allclose(result.image[hit], expected[hit], atol=0.02)


def sharp_tf():
    """A thin opaque shell at value 0.5 on a smooth field: the case pre-integration exists for."""
    return TransferFunction(
        "sharp",
        [[0.0, 0.1, 0.2, 1.0], [0.5, 1.0, 0.8, 0.2], [1.0, 1.0, 1.0, 1.0]],
        [[0.0, 0.0], [0.47, 0.0], [0.5, 0.9], [0.53, 0.0], [1.0, 0.0]],
    )


def test_preintegration_beats_post_beats_pre_classification():
    """At one step (half a voxel) on a thin shell: RMSE vs a converged post-classified image.

    Measured: pre-integrated ≈ 0.0025, post ≈ 0.046, pre-classified ≈ 0.098 (voxels rarely hit the shell).
    """
    data, affine = analytic.gaussian_volume(n=20, spacing_mm=1.0, width_mm=4.0, peak=1.0)
    tf = sharp_tf()
    camera = ortho_view((0.0, 0.0, 0.0), 22.0, 20)
    truth = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0 / 64).image
    finer = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0 / 32).image
    errors = {
        c: reference.rmse(
            reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.5, classification=c).image,
            truth,
        )
        for c in reference.CLASSIFICATIONS
    }
    assert reference.rmse(finer, truth) < 0.25 * errors["PREINTEGRATED"]  # the reference is converged enough
    assert errors["PREINTEGRATED"] < 0.2 * errors["POST"], errors
    assert errors["POST"] < 0.7 * errors["PRE"], errors


def test_preintegrated_matches_post_as_the_step_shrinks():
    data, affine = analytic.gaussian_volume(n=16, spacing_mm=1.0, width_mm=3.0, peak=1.0)
    tf = sharp_tf()
    camera = ortho_view((0.0, 0.0, 0.0), 18.0, 12)
    post = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0 / 32).image
    pi = reference.render(
        data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.25, classification="PREINTEGRATED", jitter=True
    ).image
    assert reference.rmse(pi, post) < 5e-3


def blob_scene():
    """A blob in a mostly empty 32³ volume and a TF that is transparent below 0.3."""
    data, affine = analytic.gaussian_volume(n=32, spacing_mm=1.0, width_mm=3.0, peak=1.0, center_mm=(3.0, -2.0, 1.0))
    tf = TransferFunction("blob", [[0.0, 0.2, 0.4, 1.0], [1.0, 1.0, 0.9, 0.5]], [[0.0, 0.0], [0.3, 0.0], [1.0, 0.6]])
    camera = Camera.orbit((0.0, 0.0, 0.0), 80.0, 35.0, 20.0, lens_mm=50, resolution_x=24, resolution_y=24)
    return data, affine, tf, camera


@pytest.mark.parametrize(
    "mode, classification",
    [
        ("EMISSION_ABSORPTION", "POST"),
        ("EMISSION_ABSORPTION", "PRE"),
        ("EMISSION_ABSORPTION", "PREINTEGRATED"),
        ("XRAY", "POST"),
        ("EMISSION", "POST"),
        ("SHADED", "POST"),
        ("SHADOWS", "POST"),
        ("MIP", "POST"),
        ("MINIP", "POST"),
    ],
)
def test_empty_space_skipping_changes_nothing_but_the_work(mode, classification):
    data, affine, tf, camera = blob_scene()
    if mode == "MINIP":
        data = 1.0 - data
    options = dict(
        step_voxels=0.5, classification=classification, light_direction=(0.3, -1.0, -0.5), preintegration_table_size=64
    )
    plain = reference.render(data, affine, tf, camera, mode, **options)
    skipping = reference.render(data, affine, tf, camera, mode, empty_space_skipping=True, macrocell=4, **options)
    assert np.max(np.abs(plain.image - skipping.image)) <= 1e-6
    # MIP/MINIP skip only behind the running extremum; the others skip all transparent space
    fraction = 0.9 if mode in ("MIP", "MINIP") else 0.7
    assert skipping.stats["samples"] < fraction * plain.stats["samples"], (skipping.stats, plain.stats)
    if mode == "SHADOWS":
        assert skipping.stats["light_samples"] < plain.stats["light_samples"]


def test_skipping_keeps_preintegrated_values_the_table_sees():
    """A block of 0.29 just below an opacity edge at 0.3: on a 64-node table 0.29 lies in the cell whose upper
    node (0.302) is opaque, so pre-integration gives it colour and opacity, and a macrocell holding only values
    up to 0.29 is not empty. The skipping test once asked the TF itself (transparent there) and dropped the
    block: the image went from α ≈ 0.9 to nothing."""
    data = np.zeros((24, 24, 24))
    data[8:16, 8:16, 8:16] = 0.29
    tf = TransferFunction(
        "edge", [[0.0, 1.0, 0.8, 0.6], [1.0, 1.0, 0.8, 0.6]], [[0, 0], [0.3, 0], [0.301, 0.8], [1, 0.8]]
    )
    camera = ortho_view((11.5, 11.5, 11.5), 36.0, 12)
    options = dict(step_voxels=0.5, classification="PREINTEGRATED", preintegration_table_size=64)
    plain = reference.render(data, np.eye(4), tf, camera, "EMISSION_ABSORPTION", **options)
    skipping = reference.render(
        data, np.eye(4), tf, camera, "EMISSION_ABSORPTION", empty_space_skipping=True, macrocell=4, **options
    )
    assert plain.alpha.max() > 0.5
    assert np.max(np.abs(plain.image - skipping.image)) <= 1e-12
    assert np.max(np.abs(plain.alpha - skipping.alpha)) <= 1e-12
    assert skipping.stats["samples"] < plain.stats["samples"]


@pytest.mark.parametrize("threshold", [0.9, 0.99])
def test_early_ray_termination_error_is_bounded(threshold):
    data, affine, _, camera = blob_scene()
    tf = TransferFunction("dense", [[0.0, 1.0, 0.5, 0.2], [1.0, 0.2, 0.5, 1.0]], [[0.0, 0.0], [0.1, 0.5], [1.0, 0.9]])
    plain = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION")
    early = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", early_termination=threshold)
    assert np.max(np.abs(plain.image - early.image)) <= 1.0 - threshold
    assert early.stats["samples"] < plain.stats["samples"]
    default = reference.render(data, affine, tf, camera, "XRAY", early_termination=True)
    assert np.max(np.abs(default.image - reference.render(data, affine, tf, camera, "XRAY").image)) <= 0.01


def test_shadows_from_a_directional_light_through_a_homogeneous_box():
    data = homogeneous_box((8, 8, 8))
    tf = grey_tf([[0.0, 0.0], [1.0, 0.2]], color=(1.0, 0.5, 0.25))
    camera = down_camera(data.shape)
    result = reference.render(data, np.eye(4), tf, camera, "SHADOWS", light_direction=(1.0, 0.0, 0.0), step_voxels=0.5)
    sigma = tf.extinction(1.0, 1.0)
    # pixel column c looks down the voxel column x = c: light has crossed c + 0.5 voxels
    light = np.exp(-sigma * (np.arange(8) + 0.5))
    expected = np.array([1.0, 0.5, 0.25])[None, None, :] * light[None, :, None] * (1 - np.exp(-8 * sigma))
    np.testing.assert_allclose(result.image, np.broadcast_to(expected, result.image.shape), rtol=1e-9)


def test_shaded_headlight_on_a_ramp():
    # value rises along −x: n = −∇f/|∇f| = +x; light from +x (travelling along −x): n·l = 1
    data, affine = analytic.ramp_volume(shape=(8, 8, 8), axis=0, low=1.0, high=0.0)
    tf = grey_tf([[0.0, 0.1], [1.0, 0.1]])
    camera = Camera.look_at((40, 0, 0), (0, 0, 0), type="ORTHO", ortho_scale=4.0, resolution_x=4, resolution_y=4)
    shading = ShadingParams(ambient=0.2, diffuse=0.5, specular=0.3, shininess=10.0)
    shaded = reference.render(data, affine, tf, camera, "SHADED", shading=shading)
    plain = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION")
    # interior gradient is exact; at the two end voxels clamp-to-edge halves it but keeps the direction
    np.testing.assert_allclose(shaded.image, plain.image * (0.2 + 0.5) + 0.3 * plain.alpha[..., None], rtol=1e-9)
    side_light = reference.render(data, affine, tf, camera, "SHADED", shading=shading, light_direction=(0, 0, -1))
    np.testing.assert_allclose(
        side_light.image, plain.image * 0.2 + 0.3 * 0.5**5 * plain.alpha[..., None], rtol=1e-9
    )  # n·l = 0; h halfway between +x and +z: (n·h)^10 = (1/√2)^10


def test_cutting_plane_keeps_the_side_its_normal_points_to():
    data = homogeneous_box()
    tf = grey_tf([[0.0, 0.0], [1.0, 0.3]])
    camera = down_camera(data.shape)
    sigma = tf.extinction(1.0, 1.0)
    kept_top = reference.render(data, np.eye(4), tf, camera, "XRAY", cutting_planes=[((0, 0, 2.0), (0, 0, 1))])
    np.testing.assert_allclose(kept_top.image, np.exp(-sigma * 5.5), rtol=1e-12)  # z from 2 to 7.5
    inverted = reference.render(
        data,
        np.eye(4),
        tf,
        camera,
        "XRAY",
        cutting_planes=[{"point": (0, 0, 2.0), "normal": (0, 0, 1), "inverted": True}],
    )
    np.testing.assert_allclose(inverted.image, np.exp(-sigma * 2.5), rtol=1e-12)
    both = reference.render(
        data, np.eye(4), tf, camera, "XRAY", cutting_planes=[((0, 0, 2.0), (0, 0, 1)), ((0, 0, 2.0), (0, 0, -1))]
    )
    np.testing.assert_allclose(both.image, 1.0)
    assert both.stats["rays"] == 0


def test_jitter_is_reproducible_and_unbiased_on_average():
    data, affine, tf, camera = blob_scene()
    plain = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0)
    a = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0, jitter=True, seed=3)
    b = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0, jitter=True, seed=3)
    np.testing.assert_array_equal(a.image, b.image)
    assert reference.rmse(a.image, plain.image) < 0.02


def test_converged_halves_the_step_until_the_change_is_small():
    data, affine, tf, camera = blob_scene()
    result, step = reference.converged(data, affine, tf, camera, "EMISSION_ABSORPTION", tol=1e-3, step_voxels=2.0)
    assert result.stats["converged"] and result.stats["rmse_change"] < 1e-3
    assert result.stats["step_voxels"] == step < 2.0


def test_a_128_image_of_a_64_cube_renders_in_well_under_a_few_seconds():
    data, affine = analytic.gaussian_volume(n=64, spacing_mm=1.0, width_mm=10.0)
    tf = TransferFunction("t", [[0, 1, 0.5, 0.2], [1, 1, 1, 1]], [[0, 0], [0.1, 0], [1, 0.3]])
    camera = Camera.orbit((0, 0, 0), 200, 30, 20, resolution_x=128, resolution_y=128)
    result = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.5)
    assert result.stats["seconds"] < 2.0
    assert result.stats["rays"] > 0.3 * result.stats["rays_total"]


def test_errors_say_what_was_expected():
    data, affine, tf, camera = blob_scene()
    with pytest.raises(ValueError, match="unknown mode"):
        reference.render(data, affine, tf, camera, "PAINT")
    with pytest.raises(ValueError, match="iso_value"):
        reference.render(data, affine, tf, camera, "ISOSURFACE")
    with pytest.raises(ValueError, match="classification"):
        reference.render(data, affine, tf, camera, "XRAY", classification="post-hoc")


@pytest.mark.parametrize(
    "reach, depth", [(reference.BLEND_REACH, 13), (reference.CYCLES_REACH, 14), ((1, (2, 2, 3)), 15)]
)
def test_blenders_boundary_rule_ends_where_its_reach_says(reach, depth):
    """Under a constant-opacity TF the emission-only image is σ times each ray's length inside the volume: looking
    down z through a 6 × 6 × 12 grid of 1 mm voxels, the volume runs from index −low to 11 + high (13 voxels with
    the blend's reach, 14 with Cycles', 15 with 3 voxels on z's high side), and its footprint along x likewise."""
    shape = (6, 6, 12)
    data = np.random.default_rng(1).random(shape).astype(np.float32)  # values that vary; opacity doesn't
    tf = grey_tf([[0.0, 0.2], [1.0, 0.2]])
    camera = Camera.look_at((2.5, 2.5, 100.0), (2.5, 2.5, 0.0), up=(0.0, 1.0, 0.0), type="ORTHO", ortho_scale=12.0,
                            resolution_x=48, resolution_y=4, clip_start=1.0, clip_end=1e3)  # fmt: skip
    rendered = reference.render(data, np.eye(4), tf, camera, "EMISSION", step_voxels=0.05, outside=0.5, reach=reach)
    image = rendered.image[..., 0]
    sigma = -np.log(0.8)
    assert image.max() == pytest.approx(depth * sigma, rel=1e-6)
    low, high = (np.broadcast_to(r, (3,)) for r in reach)
    x = 2.5 + ((np.arange(48) + 0.5) / 48 - 0.5) * 12.0  # index x of each pixel column
    inside = (x > -low[0]) & (x < 5 + high[0])
    assert np.all(image[2, inside] > 0.99 * depth * sigma) and np.all(image[2, ~inside] == 0.0)


def test_a_reach_shorter_than_the_blend_is_refused():
    data, affine, tf, camera = blob_scene()
    with pytest.raises(ValueError, match="at least one voxel"):
        reference.render(data, affine, tf, camera, "XRAY", outside=0.0, reach=(0, 1))
