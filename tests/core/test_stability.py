"""Numerical stability of core.reference on hard cases: extreme optical depths, tiny and thin volumes, bad voxels,
odd geometry."""

import numpy as np
import pytest

from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.composite import ShadingParams
from voxel_optics.core.transfer import TransferFunction

ALL_MODES = reference.MODES


def tf_of(opacity_points, color=(1.0, 0.5, 0.25), unit_distance_voxels=1.0):
    lo, hi = opacity_points[0][0], opacity_points[-1][0]
    return TransferFunction(
        "test", [[lo, *color], [hi, *color]], opacity_points, unit_distance_voxels=unit_distance_voxels
    )


def down_camera(shape, spacing=1.0, resolution=None, kind="ORTHO"):
    """Looking down −Z at a box of ``shape`` voxels whose first voxel centre is the origin; pixel centres on voxel
    centres."""
    nx, ny, _ = shape
    cx, cy = 0.5 * (nx - 1) * spacing, 0.5 * (ny - 1) * spacing
    return Camera.look_at(
        (cx, cy, 100.0),
        (cx, cy, 0.0),
        type=kind,
        ortho_scale=nx * spacing,
        resolution_x=resolution or nx,
        resolution_y=resolution or ny,
        clip_start=0.01,
    )


def render_all(data, affine, tf, camera, **options):
    results = {}
    for mode in ALL_MODES:
        extra = {"iso_value": 0.5 * sum(tf.value_range)} if mode == "ISOSURFACE" else {}
        results[mode] = reference.render(data, affine, tf, camera, mode, **extra, **options)
    return results


def assert_sane(result):
    assert np.all(np.isfinite(result.image)), result.stats
    assert np.all(np.isfinite(result.alpha))
    assert np.all((result.alpha >= 0) & (result.alpha <= 1))


@pytest.mark.parametrize("optical_depth", np.logspace(-8, 4, 7))
def test_optical_depth_from_1e_minus_8_to_1e4(optical_depth):
    data = np.ones((8, 8, 8))
    length_voxels = 8.0
    # α per Δ0 so that τ = −ln(1 − α)·L/Δ0: a short Δ0 reaches τ = 1e4 without α hitting its 1 − 1e-6 clamp
    unit = 1.0 if optical_depth <= 10 else 1e-3
    alpha = -np.expm1(-optical_depth * unit / length_voxels)
    tf = tf_of([[0.0, 0.0], [1.0, alpha]], unit_distance_voxels=unit)
    camera = down_camera(data.shape)
    for classification in reference.CLASSIFICATIONS:
        # a homogeneous segment is the table's diagonal, exact at any table size
        options = {"classification": classification, "preintegration_table_size": 32}
        xray = reference.render(data, np.eye(4), tf, camera, "XRAY", **options)
        assert_sane(xray)
        np.testing.assert_allclose(xray.image, np.exp(-optical_depth), rtol=1e-9, atol=1e-300)
        # opacity keeps its relative precision at τ = 1e-8 (expm1), and is exactly 1 − e^(−τ)
        np.testing.assert_allclose(xray.alpha, -np.expm1(-optical_depth), rtol=1e-7)
        ea = reference.render(
            data, np.eye(4), tf, camera, "EMISSION_ABSORPTION", **options, step_voxels=0.7, background=(0.0, 0.0, 1.0)
        )
        assert_sane(ea)
        expected = np.array([1.0, 0.5, 0.25]) * -np.expm1(-optical_depth) + np.array([0, 0, 1.0]) * np.exp(
            -optical_depth
        )
        np.testing.assert_allclose(ea.image, np.broadcast_to(expected, ea.image.shape), rtol=1e-7, atol=1e-300)


def test_one_and_two_voxel_volumes():
    tf = tf_of([[0.0, 0.0], [1.0, 0.5]])
    one = np.ones((1, 1, 1))
    affine = np.diag([3.0, 3.0, 3.0, 1.0])
    camera = Camera.look_at(
        (0.0, 0.0, 20.0), (0.0, 0.0, 0.0), type="ORTHO", ortho_scale=4.0, resolution_x=5, resolution_y=5
    )
    for result in render_all(one, affine, tf, camera).values():
        assert_sane(result)
    xray = reference.render(one, affine, tf, camera, "XRAY")
    # the cell box is 3 scene units on a side; Δ0 = one voxel = 3 scene units: T = 1 − α through the centre
    assert xray.image[2, 2, 0] == pytest.approx(0.5, rel=1e-12)
    assert xray.stats["rays"] == 9  # the 3 × 3 pixels whose centres lie within ±1.5 scene units
    two = np.arange(8, dtype=np.float64).reshape(2, 2, 2) / 7.0
    camera_two = Camera.orbit((1.5, 1.5, 1.5), 20.0, 30.0, 40.0, resolution_x=6, resolution_y=6)
    results = render_all(two, affine, tf, camera_two, empty_space_skipping=True)
    for result in results.values():
        assert_sane(result)
    assert results["MIP"].alpha.max() == 1.0


def test_a_slab_one_voxel_thick():
    tf = tf_of([[0.0, 0.0], [1.0, 0.6]])
    sigma = tf.extinction(1.0, 1.0)
    # a volume one voxel thick: clamp-to-edge holds the value across the whole cell
    thin = np.ones((6, 6, 1))
    xray = reference.render(thin, np.eye(4), tf, down_camera(thin.shape), "XRAY", step_voxels=0.3)
    np.testing.assert_allclose(xray.image, np.exp(-sigma), rtol=1e-12)
    # one voxel of value 1 inside zeros: the trilinear hat along z integrates to 2·∫₀¹ σ(v) dv
    slab = np.zeros((6, 6, 9))
    slab[:, :, 4] = 1.0
    v = np.linspace(0.0, 1.0, 200001)
    sigma_v = tf.extinction(v, 1.0)
    exact_depth = 2.0 * np.sum(0.5 * (sigma_v[1:] + sigma_v[:-1]) * np.diff(v))  # trapezoid
    fine = reference.render(slab, np.eye(4), tf, down_camera(slab.shape), "XRAY", step_voxels=1.0 / 64)
    np.testing.assert_allclose(fine.image, np.exp(-exact_depth), rtol=1e-4)
    coarse = reference.render(slab, np.eye(4), tf, down_camera(slab.shape), "XRAY", step_voxels=1.0)
    assert_sane(coarse)  # a step of one voxel samples the slab once, at its centre
    np.testing.assert_allclose(coarse.image, np.exp(-sigma), rtol=1e-12)


def test_anisotropic_voxels_do_not_change_a_homogeneous_box():
    tf = tf_of([[0.0, 0.0], [1.0, 0.1]])
    anisotropic = np.ones((20, 20, 2))  # 0.5 × 0.5 × 5 mm voxels
    isotropic = np.ones((10, 10, 10))  # 1 mm voxels, the same 10 mm box
    affine_a = np.diag([0.5, 0.5, 5.0, 1.0])
    affine_a[:3, 3] = [0.25, 0.25, 2.5]
    affine_i = np.eye(4)
    affine_i[:3, 3] = [0.5, 0.5, 0.5]
    camera = Camera.orbit((5.0, 5.0, 5.0), 40.0, 25.0, 35.0, lens_mm=35, resolution_x=16, resolution_y=16)
    assert reference.voxel_size_of(affine_a) == pytest.approx(2.0)  # mean spacing
    for mode in ("XRAY", "EMISSION_ABSORPTION", "EMISSION"):
        a = reference.render(anisotropic, affine_a, tf, camera, mode, voxel_size=1.0, step_voxels=0.37)
        b = reference.render(isotropic, affine_i, tf, camera, mode, voxel_size=1.0, step_voxels=0.37)
        np.testing.assert_allclose(a.image, b.image, rtol=1e-10, atol=1e-14)
        np.testing.assert_array_equal(a.alpha > 0, b.alpha > 0)


def test_a_constant_field_shades_without_nan_normals():
    data = np.full((6, 6, 6), 0.7)
    tf = tf_of([[0.0, 0.0], [1.0, 0.3]])
    camera = Camera.orbit((2.5, 2.5, 2.5), 30.0, 20.0, 30.0, resolution_x=10, resolution_y=10)
    shading = ShadingParams(ambient=0.25, diffuse=0.6, specular=0.4)
    shaded = reference.render(data, np.eye(4), tf, camera, "SHADED", shading=shading)
    plain = reference.render(data, np.eye(4), tf, camera, "EMISSION_ABSORPTION")
    assert_sane(shaded)
    # zero gradient: n = 0, so c·k_a and no highlight
    np.testing.assert_allclose(shaded.image, 0.25 * plain.image, rtol=1e-12)
    iso = reference.render(data, np.eye(4), tf, camera, "ISOSURFACE", iso_value=0.7)
    assert_sane(iso)


def test_nan_and_inf_voxels_are_empty_and_never_reach_a_pixel():
    rng = np.random.default_rng(7)
    data = rng.random((10, 10, 10))
    data[2:4, :, :] = np.nan
    data[6, 6, :] = np.inf
    data[7, 2, 3] = -np.inf
    tf = tf_of([[0.0, 0.0], [1.0, 0.4]])
    camera = Camera.orbit((4.5, 4.5, 4.5), 40.0, 10.0, 60.0, resolution_x=12, resolution_y=12)
    for options in (
        {},
        {"empty_space_skipping": True, "macrocell": 4},
        {"classification": "PRE"},
        {"classification": "PREINTEGRATED", "preintegration_table_size": 32},
        {"early_termination": True, "jitter": True},
    ):
        for result in render_all(data, np.eye(4), tf, camera, **options).values():
            assert_sane(result)
    # a column of void voxels seen end-on is empty: the background shows through
    column = np.ones((5, 5, 5))
    column[2, 2, :] = np.nan
    xray = reference.render(column, np.eye(4), tf, down_camera(column.shape), "XRAY")
    assert xray.image[2, 2, 0] == 1.0 and xray.image[0, 0, 0] < 1.0


def test_int16_hounsfield_units():
    rng = np.random.default_rng(3)
    hu = rng.integers(-1024, 3072, size=(12, 12, 12)).astype(np.int16)
    hu[4:8, 4:8, 4:8] = 1500
    tf = TransferFunction(
        "bone",
        [[-1024, 0, 0, 0], [300, 0.9, 0.6, 0.4], [3071, 1, 1, 1]],
        [[-1024, 0.0], [200, 0.0], [400, 0.4], [3071, 0.8]],
        units="HU",
    )
    affine = np.diag([0.8, 0.8, 1.5, 1.0])
    camera = Camera.orbit((4.4, 4.4, 8.25), 50.0, 30.0, 20.0, resolution_x=12, resolution_y=12)
    for mode in ("EMISSION_ABSORPTION", "MIP", "SHADED"):
        as_int = reference.render(hu, affine, tf, camera, mode, empty_space_skipping=True)
        as_float = reference.render(hu.astype(np.float64), affine, tf, camera, mode)
        assert_sane(as_int)
        np.testing.assert_allclose(as_int.image, as_float.image, rtol=1e-12, atol=1e-15)
    iso = reference.render(hu, affine, tf, camera, "ISOSURFACE", iso_value=1000)
    assert_sane(iso)
    assert iso.alpha.sum() > 0


def test_camera_inside_the_volume():
    data = np.ones((9, 9, 9))
    tf = tf_of([[0.0, 0.0], [1.0, 0.2]])
    sigma = tf.extinction(1.0, 1.0)
    camera = Camera.look_at(
        (4.0, 4.0, 4.0), (10.0, 4.0, 4.0), lens_mm=20, clip_start=0.25, resolution_x=9, resolution_y=7
    )
    result = reference.render(data, np.eye(4), tf, camera, "XRAY", step_voxels=0.5)
    assert_sane(result)
    origins, directions = camera.rays()
    # every ray starts at the near plane, inside, and leaves through a face of the cell box [−0.5, 8.5]³
    with np.errstate(divide="ignore"):
        to_faces = np.where(
            directions > 0,
            (8.5 - origins) / directions,
            np.where(directions < 0, (-0.5 - origins) / directions, np.inf),
        )
    exit_length = to_faces.min(axis=-1)
    np.testing.assert_allclose(result.image[..., 0], np.exp(-sigma * exit_length), rtol=1e-12)
    for mode_result in render_all(data, np.eye(4), tf, camera).values():
        assert_sane(mode_result)


def test_rays_grazing_the_bounding_box():
    data = np.ones((8, 8, 8))
    tf = tf_of([[0.0, 0.0], [1.0, 0.3]])
    sigma = tf.extinction(1.0, 1.0)
    # 9 × 9 pixel centres on x, y = −0.5 … 7.5: the outer rows and columns run exactly along box faces
    camera = Camera.look_at(
        (3.5, 3.5, 50.0), (3.5, 3.5, 0.0), type="ORTHO", ortho_scale=9.0, resolution_x=9, resolution_y=9
    )
    result = reference.render(data, np.eye(4), tf, camera, "XRAY")
    assert_sane(result)
    # the box is closed: rays on its faces and edges see the edge voxels' value all the way
    np.testing.assert_allclose(result.image, np.exp(-sigma * 8.0), rtol=1e-12)
    # a perspective ray through a box corner, and rays in a face plane at an angle
    corner = Camera.look_at((-0.5 - 5.0, -0.5 - 5.0, -0.5 - 5.0), (-0.5, -0.5, -0.5), resolution_x=5, resolution_y=5)
    for mode_result in render_all(data, np.eye(4), tf, corner).values():
        assert_sane(mode_result)
    in_face = Camera.look_at(
        (-10.0, 3.0, 7.5), (3.5, 3.5, 7.5), type="ORTHO", ortho_scale=4.0, resolution_x=5, resolution_y=5
    )
    assert_sane(reference.render(data, np.eye(4), tf, in_face, "EMISSION_ABSORPTION"))


def test_a_cutting_plane_exactly_on_a_voxel_face():
    data = np.ones((8, 8, 8))
    tf = tf_of([[0.0, 0.0], [1.0, 0.3]])
    sigma = tf.extinction(1.0, 1.0)
    camera = down_camera(data.shape)
    on_face = reference.render(
        data, np.eye(4), tf, camera, "XRAY", step_voxels=1.0, cutting_planes=[((0.0, 0.0, 3.5), (0.0, 0.0, 1.0))]
    )
    np.testing.assert_allclose(on_face.image, np.exp(-sigma * 4.0), rtol=1e-12)  # voxels 4 … 7 kept
    on_box_face = reference.render(
        data, np.eye(4), tf, camera, "XRAY", cutting_planes=[((0.0, 0.0, -0.5), (0.0, 0.0, 1.0))]
    )
    np.testing.assert_allclose(on_box_face.image, np.exp(-sigma * 8.0), rtol=1e-12)
    nothing = reference.render(
        data,
        np.eye(4),
        tf,
        camera,
        "EMISSION_ABSORPTION",
        background=(0.2, 0.3, 0.4),
        cutting_planes=[((0.0, 0.0, -0.5), (0.0, 0.0, -1.0))],
    )
    assert nothing.stats["rays"] == 0
    np.testing.assert_allclose(nothing.image, np.broadcast_to([0.2, 0.3, 0.4], nothing.image.shape))
    for mode_result in render_all(
        data, np.eye(4), tf, camera, cutting_planes=[((0.0, 0.0, 3.5), (0.0, 0.0, 1.0))]
    ).values():
        assert_sane(mode_result)


def test_a_step_longer_than_the_volume():
    data = np.ones((4, 4, 4))
    tf = tf_of([[0.0, 0.0], [1.0, 0.3]])
    xray = reference.render(data, np.eye(4), tf, down_camera(data.shape), "XRAY", step_voxels=100.0)
    np.testing.assert_allclose(xray.image, np.exp(-tf.extinction(1.0, 1.0) * 4.0), rtol=1e-12)
    assert xray.stats["samples"] == xray.stats["rays"]
