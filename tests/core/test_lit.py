"""LIT in the engine's kernel and the reference: single scattering of a sun, against the slab closed forms.

A homogeneous slab (a box 48 × 48 × 8 voxels of constant extinction, albedo = the TF colour) lit by a
directional light of irradiance E at θ_l from the face normal, seen at θ_v: core.analytic's
slab_single_scattering_reflected (viewer on the lit side) and _transmitted (the far side), for every phase
function of the seed. The discrete model differs from the closed form only by the midpoint rule on T_light,
its trilinear interpolation between voxel centres and its clamp within half a voxel of the faces: measured
0.32 % (reflected) and 0.14 % (transmitted) at σL = 0.96 and quarter-voxel steps; the test allows 0.5 %.
"""

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from voxel_optics.core import analytic, optics, reference  # noqa: E402
from voxel_optics.core.camera import Camera  # noqa: E402
from voxel_optics.core.transfer import TransferFunction  # noqa: E402
from voxel_optics.engine import kernel  # noqa: E402

SHAPE = (48, 48, 8)
ALBEDO = np.array([0.9, 0.6, 0.3])
SIGMA = 0.12  # per voxel (voxel = 1 scene unit): σL = 0.96
PHASES = [("HENYEY_GREENSTEIN", 0.5), ("HENYEY_GREENSTEIN", -0.3), ("RAYLEIGH", 0.0), ("SCHLICK", 0.6)]
PHASES += [("MIE_HAZY", 0.0), ("MIE_MURKY", 0.0), ("ISOTROPIC", 0.0)]


def slab_scene():
    """(data, index→scene, TF): the box is the slab (z from −0.5 to 7.5), any value has extinction SIGMA."""
    alpha = -math.expm1(-SIGMA)
    tf = TransferFunction("slab", [[0.0, *ALBEDO], [1.0, *ALBEDO]], [[0.0, alpha], [1.0, alpha]])
    return np.zeros(SHAPE), np.eye(4), tf


def geometry(theta_light, theta_view, side):
    """(light travel direction, camera) for a light from above the lit face (z = 7.5) at θ_l and a viewer at θ_v,
    on the lit side ('reflected') or below the far face ('transmitted'), in the x–z plane on the other side."""
    t_l, t_v = math.radians(theta_light), math.radians(theta_view)
    travel = np.array([math.sin(t_l), 0.0, -math.cos(t_l)])
    centre = np.array([23.5, 23.5, 3.5])
    to_viewer = np.array([-math.sin(t_v), 0.0, math.cos(t_v) if side == "reflected" else -math.cos(t_v)])
    camera = Camera.look_at(centre + 60.0 * to_viewer, centre, type="ORTHO", ortho_scale=4.0, resolution_x=4,
                            resolution_y=4, clip_start=0.1, clip_end=200.0)  # fmt: skip
    return travel, camera, to_viewer


def closed_form(side, theta_light, theta_view, phase, anisotropy, travel, to_viewer, irradiance):
    mu_l, mu_v = math.cos(math.radians(theta_light)), math.cos(math.radians(theta_view))
    p = float(optics.phase_value(phase, float(travel @ to_viewer), anisotropy))
    form = (
        analytic.slab_single_scattering_reflected
        if side == "reflected"
        else analytic.slab_single_scattering_transmitted
    )
    return np.array([float(form(SIGMA, SHAPE[2], a, p, mu_l, mu_v, irradiance)) for a in ALBEDO])


@pytest.mark.parametrize("phase, anisotropy", PHASES)
@pytest.mark.parametrize("side", ["reflected", "transmitted"])
def test_single_scattering_matches_the_slab_closed_forms(side, phase, anisotropy):
    data, affine, tf = slab_scene()
    theta_light, theta_view = 35.0, 20.0
    travel, camera, to_viewer = geometry(theta_light, theta_view, side)
    want = closed_form(side, theta_light, theta_view, phase, anisotropy, travel, to_viewer, 2.5)
    options = dict(step_voxels=0.25, light_direction=travel, phase=phase, anisotropy=anisotropy, light_irradiance=2.5)
    scene = kernel.prepare(data, affine, tf, step_voxels=0.25)
    image, alpha, stats = kernel.render(scene, camera, "LIT", early_termination=None, **options)
    ref = reference.render(data, affine, tf, camera, "LIT", **options)
    assert stats["mode"] == "LIT" and stats["light_samples"] > 0
    for got in (image, ref.image):
        np.testing.assert_allclose(got.reshape(-1, 3), np.tile(want, (16, 1)), rtol=5e-3)
    np.testing.assert_allclose(image, ref.image, rtol=1e-4, atol=1e-7)


def test_lit_is_shadows_times_the_phase_and_shows_the_background():
    """On a background B, P = E·p·C_shadows + T·B, the transmittance the same as SHADOWS'."""
    data, affine, tf = slab_scene()
    travel, camera, to_viewer = geometry(35.0, 20.0, "reflected")
    scene = kernel.prepare(data, affine, tf, step_voxels=0.5)
    background = (0.2, 0.3, 0.4)
    shadows, shadows_alpha, _ = kernel.render(scene, camera, "SHADOWS", light_direction=travel, background=(0, 0, 0))
    lit, alpha, _ = kernel.render(scene, camera, "LIT", light_direction=travel, background=background, phase="RAYLEIGH")
    p = float(optics.phase_value("RAYLEIGH", float(travel @ to_viewer)))
    np.testing.assert_allclose(alpha, shadows_alpha)
    want = p * shadows + (1.0 - shadows_alpha)[..., None] * np.array(background)
    np.testing.assert_allclose(lit, want, rtol=1e-5)


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(phase="DRAINE"), "phase function"),
        (dict(phase="HENYEY_GREENSTEIN", anisotropy=1.0), "anisotropy"),
        (dict(light_irradiance=-1.0), "light_irradiance"),
    ],
)
def test_bad_lit_settings_are_refused_before_any_work(options, message):
    data, affine, tf = slab_scene()
    _, camera, _ = geometry(35.0, 20.0, "reflected")
    scene = kernel.prepare(data, affine, tf)
    with pytest.raises(ValueError, match=message):
        kernel.render(scene, camera, "LIT", **options)
    with pytest.raises(ValueError, match=message):
        reference.render(data, affine, tf, camera, "LIT", **options)
