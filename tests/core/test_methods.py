"""The engine's shear-warp and splatting (engine/methods.py) against closed forms, the reference and ray casting;
the method switch (core.modes.METHODS) and what it refuses."""

import numpy as np
import pytest

from voxel_optics.core import analytic, modes, reference, spec
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer import TransferFunction
from voxel_optics.engine import kernel

METHODS = ("SHEAR_WARP", "SPLATTING")
N = 24
COLOUR = (1.0, 0.5, 0.25)


def step_tf(alpha=0.08):
    """Opacity α per voxel for values ≥ 0.5, none below."""
    return TransferFunction(
        "step", [[0.0, *COLOUR], [1.0, *COLOUR]], [[0.0, 0.0], [0.499, 0.0], [0.501, alpha], [1.0, alpha]]
    )


def down_camera(n=N, resolution=N):
    """Orthographic, looking down −z at an n³ grid of unit voxels, pixel centres on voxel centres."""
    centre = 0.5 * (n - 1)
    return Camera.look_at(
        (centre, centre, 10.0 * n),
        (centre, centre, 0.0),
        type="ORTHO",
        ortho_scale=float(n),
        resolution_x=resolution,
        resolution_y=resolution,
        clip_start=0.01,
        clip_end=1e4,
    )


def slab(depth, n=N):
    """A box 4…19 across x and y, ``depth`` voxels deep along z, in an n³ grid of zeros."""
    data = np.zeros((n, n, n), np.float32)
    data[4:20, 4:20, 2 : 2 + depth] = 1.0
    return data


INSIDE = (slice(7, 17), slice(7, 17))  # pixels well inside the box (a splat blurs its edge by ~2 voxels)


@pytest.mark.parametrize("method", METHODS)
def test_physics_on_an_axis_aligned_orthographic_view(method):
    """Ray casting's checks: X-ray transmittance squares with depth (0.03 + 5 %), emission doubles (6 %), the MIP
    does not grow; and each against its closed form."""
    tf = step_tf()
    camera = down_camera()
    images = {}
    for depth in (8, 16):
        scene = kernel.prepare(slab(depth), np.eye(4), tf)
        for mode in ("XRAY", "EMISSION", "MIP"):
            image, _, stats = kernel.render(scene, camera, mode, method=method, early_termination=None)
            assert stats["method"] == method and stats["principal_axis"] == 2
            images[mode, depth] = image[INSIDE]
    sigma = tf.extinction(1.0, 1.0)
    thin, thick = images["XRAY", 8], images["XRAY", 16]
    assert np.abs(thick - thin**2).max() <= 0.03 + 0.05 * thin.max() ** 2
    np.testing.assert_allclose(thin, np.exp(-sigma * 8), rtol=2e-3)
    np.testing.assert_allclose(images["EMISSION", 16], 2 * images["EMISSION", 8], rtol=0.06)
    np.testing.assert_allclose(images["EMISSION", 8][..., 0], COLOUR[0] * sigma * 8, rtol=2e-3)
    np.testing.assert_allclose(images["MIP", 16], images["MIP", 8], atol=1e-6)
    np.testing.assert_allclose(images["MIP", 8], np.broadcast_to(COLOUR, images["MIP", 8].shape), atol=1e-5)


@pytest.mark.parametrize("mode", modes.METHOD_MODES)
def test_shear_warp_on_an_aligned_view_is_the_ray_caster(mode):
    """Along an index axis with pixel centres on voxel centres, a slice is a step: the two coincide."""
    data, affine = analytic.gaussian_volume(n=20, spacing_mm=1.0, width_mm=3.0, peak=1.0, center_mm=(2.0, -1.0, 1.0))
    tf = TransferFunction("blob", [[0.0, 0.2, 0.4, 1.0], [1.0, 1.0, 0.9, 0.5]], [[0.0, 0.0], [0.3, 0.0], [1.0, 0.6]])
    camera = Camera.look_at(
        affine[:3, :3] @ [9.5, 9.5, 200.0] + affine[:3, 3],
        affine[:3, :3] @ [9.5, 9.5, 0.0] + affine[:3, 3],
        type="ORTHO",
        ortho_scale=20.0,
        resolution_x=20,
        resolution_y=20,
        clip_start=0.01,
        clip_end=1e4,
    )
    scene = kernel.prepare(data, affine, tf)
    warped = kernel.render(scene, camera, mode, method="SHEAR_WARP", early_termination=None)[0]
    ray_cast = reference.render(data, affine, tf, camera, mode, step_voxels=1.0, early_termination=None).image
    np.testing.assert_allclose(warped, ray_cast, atol=2e-5)


def blob():
    data, affine = analytic.gaussian_volume(n=32, spacing_mm=1.0, width_mm=3.0, peak=1.0, center_mm=(3.0, -2.0, 1.0))
    tf = TransferFunction("blob", [[0.0, 0.2, 0.4, 1.0], [1.0, 1.0, 0.9, 0.5]], [[0.0, 0.0], [0.3, 0.0], [1.0, 0.6]])
    return data, affine, tf


CAMERAS = {
    "oblique orthographic": lambda: Camera.orbit(
        (0.0, 0.0, 0.0), 400.0, 35.0, 20.0, type="ORTHO", ortho_scale=40.0, resolution_x=32, resolution_y=32
    ),
    "perspective": lambda: Camera.orbit((0.0, 0.0, 0.0), 90.0, 35.0, 20.0, resolution_x=32, resolution_y=32),
}
BOUNDS = {"SHEAR_WARP": (0.01, 0.03), "SPLATTING": (0.03, 0.04)}
"""RMSE against the reference at a quarter-voxel step, of each method at other angles: (optical modes, MIP) (the
bench states them on the real volumes)."""


@pytest.mark.parametrize("view", CAMERAS)
@pytest.mark.parametrize("method", METHODS)
def test_error_against_the_reference_at_other_angles(method, view):
    data, affine, tf = blob()
    camera = CAMERAS[view]()
    scene = kernel.prepare(data, affine, tf)
    errors = {}
    for mode in ("EMISSION_ABSORPTION", "XRAY", "MIP"):
        image = kernel.render(scene, camera, mode, method=method)[0]
        truth = reference.render(data, affine, tf, camera, mode, step_voxels=0.25).image
        assert truth.std() > 0.01  # (the blob is in the picture)
        errors[mode] = reference.rmse(image, truth)
    print(method, view, errors)
    optical, projection = BOUNDS[method]
    assert errors["EMISSION_ABSORPTION"] < optical and errors["XRAY"] < optical and errors["MIP"] < projection, errors


@pytest.mark.parametrize("method", METHODS)
def test_skipping_and_termination_change_the_work_not_the_image(method):
    data, affine, tf = blob()
    camera = CAMERAS["oblique orthographic"]()
    scene = kernel.prepare(data, affine, tf)
    full, _, every = kernel.render(scene, camera, "EMISSION_ABSORPTION", method=method, empty_space_skipping=False)
    skipped, _, fewer = kernel.render(scene, camera, "EMISSION_ABSORPTION", method=method)
    np.testing.assert_allclose(skipped, full, atol=1e-6)
    assert fewer["samples"] < 0.5 * every["samples"]
    dense = kernel.prepare(np.where(data > 0.05, 1.0, 0.0), affine, tf)
    stopped = kernel.render(dense, camera, "EMISSION_ABSORPTION", method=method, early_termination=0.9)[0]
    whole = kernel.render(dense, camera, "EMISSION_ABSORPTION", method=method, early_termination=None)[0]
    assert 0 < np.abs(stopped - whole).max() <= 0.1 * whole.max()


@pytest.mark.parametrize("method", METHODS)
def test_a_cutting_plane_keeps_the_side_its_normal_points_to(method):
    data = slab(16)
    scene = kernel.prepare(data, np.eye(4), step_tf(0.3))
    camera = down_camera()
    whole = kernel.render(scene, camera, "EMISSION_ABSORPTION", method=method)[0]
    cut = kernel.render(
        scene, camera, "EMISSION_ABSORPTION", method=method, cutting_planes=[((11.5, 0.0, 0.0), (1.0, 0.0, 0.0))]
    )[0]
    # image rows run down −y; columns along +x: x > 11.5 kept
    np.testing.assert_allclose(cut[INSIDE[0], 15:17], whole[INSIDE[0], 15:17], atol=1e-5)
    assert np.abs(cut[INSIDE[0], 5:8]).max() < 0.02 * whole.max()


@pytest.mark.parametrize("method", METHODS)
def test_nan_voxels_never_reach_a_pixel(method):
    data = slab(8)
    data[10:12, 10:12, :] = np.nan
    data[2, 2, 2] = np.inf
    scene = kernel.prepare(data, np.eye(4), step_tf())
    for camera in (down_camera(), CAMERAS["perspective"]()):
        for mode in modes.METHOD_MODES:
            image, alpha, _ = kernel.render(scene, camera, mode, method=method)
            assert np.all(np.isfinite(image)) and np.all(np.isfinite(alpha))


def test_what_the_methods_refuse():
    data, affine, tf = blob()
    scene = kernel.prepare(data, affine, tf)
    camera = CAMERAS["perspective"]()
    with pytest.raises(ValueError, match="Shear-Warp renders EMISSION_ABSORPTION, XRAY, EMISSION, MIP, MINIP, not S"):
        kernel.render(scene, camera, "SHADED", method="SHEAR_WARP")
    inside = Camera.look_at((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), resolution_x=8, resolution_y=8)
    with pytest.raises(ValueError, match="outside the slab of slices"):
        kernel.render(scene, inside, "MIP", method="SPLATTING")
    labels = kernel.prepare(np.round(data * 3), affine, tf, sampling="NEAREST")
    with pytest.raises(ValueError, match="one intensity field"):
        kernel.render(labels, camera, "MIP", method="SHEAR_WARP")
    with pytest.raises(ValueError, match="unknown method 'WARP'"):
        kernel.render(scene, camera, "MIP", method="WARP")
    with pytest.raises(ValueError, match="EEVEE does not render by Shear-Warp: its methods are AUTO, VOLUME"):
        modes.check_method("EEVEE", "EMISSION_ABSORPTION", "SHEAR_WARP")
    assert modes.methods_of("VOXEL_OPTICS", "SHADED") == ("AUTO", "RAY_CASTING")
    assert modes.method_used("EEVEE", "AUTO") == "VOLUME" and modes.method_used("VOXEL_OPTICS", "AUTO") == "RAY_CASTING"


def test_a_render_spec_says_the_method():
    base = {"format": "voxel_optics.RenderSpec/1", "input": {"path": "sample:HEAD_PHANTOM"}}
    base["output"] = {"path": "a.png"}
    chosen = spec.RenderSpec.from_dict({**base, "engine": "VOXEL_OPTICS", "mode": "MIP", "method": "splatting"})
    assert chosen.method == "SPLATTING" and chosen.to_dict()["method"] == "SPLATTING"
    assert "method" not in spec.RenderSpec.from_dict(base).to_dict()
    with pytest.raises(spec.SpecError, match="method"):
        spec.RenderSpec.from_dict({**base, "engine": "CYCLES", "method": "SHEAR_WARP"})
    with pytest.raises(spec.SpecError, match="a method of engine VOXEL_OPTICS that renders SHADED"):
        spec.RenderSpec.from_dict({**base, "engine": "VOXEL_OPTICS", "mode": "SHADED", "method": "SHEAR_WARP"})
    with pytest.raises(spec.SpecError, match="classification"):
        spec.RenderSpec.from_dict(
            {**base, "engine": "VOXEL_OPTICS", "method": "SHEAR_WARP", "classification": "PREINTEGRATED"}
        )
