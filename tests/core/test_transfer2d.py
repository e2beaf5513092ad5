"""2D transfer functions (core.transfer2d): the table, Levoy's iso contours, the joint histogram, and the reference
renderer's classification by value × gradient magnitude against closed forms."""

import numpy as np
import pytest

from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer import TransferFunction
from voxel_optics.core.transfer2d import TransferFunction2D, gradient_magnitude, histogram2d, levoy_iso_contours

SHAPE = (40, 12, 12)
SPACING = 2.0
AFFINE = np.diag([SPACING, SPACING, SPACING, 1.0])
SLOPE = 0.025  # value per voxel of the ramp along x


def white():
    return TransferFunction("white", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0.0, 0.0], [1.0, 0.0]])


def ramp_data():
    """v = SLOPE·i along x: |∇f| = SLOPE per voxel everywhere inside (central differences are exact on a ramp)."""
    return np.broadcast_to((SLOPE * np.arange(SHAPE[0]))[:, None, None], SHAPE).astype(np.float32).copy()


def down_y(resolution=(40, 6)):
    """Orthographic, looking along +y across the ramp: each pixel column sees one value along its whole ray."""
    centre = AFFINE[:3, :3] @ ((np.array(SHAPE) - 1) / 2.0)
    width = SHAPE[0] * SPACING
    return Camera.look_at(
        centre - np.array([0.0, 200.0, 0.0]),
        centre,
        up=(0.0, 0.0, 1.0),
        type="ORTHO",
        ortho_scale=width,
        resolution_x=resolution[0],
        resolution_y=resolution[1],
        clip_start=0.01,
        clip_end=1e4,
    )


def test_the_table_is_bilinear_and_clamped():
    table = np.array([[0.0, 0.2], [0.4, 1.0]])
    tf = TransferFunction2D(white(), table, (0.0, 1.0), 2.0)
    thickness = -np.log1p(-np.minimum(table, 1 - 1e-6))
    assert tf.opacity(0.5, 1.0) == pytest.approx(-np.expm1(-thickness.mean()))  # the thickness is bilinear
    assert tf.opacity(-5.0, 9.0) == pytest.approx(0.2) and tf.opacity(np.nan, 0.0) == 0.0
    assert TransferFunction2D.from_dict(tf.to_dict()).opacity(0.3, 0.7) == pytest.approx(tf.opacity(0.3, 0.7))
    np.testing.assert_allclose(tf.envelope().opacity(np.array([0.0, 1.0])), [0.2, 1.0])


def test_levoy_contours_are_a_band_of_constant_thickness_in_voxels():
    """α = α_n(1 − |f_n − v|/(r·g)): at a gradient of g per voxel the band reaches r·g in value either side, so in
    space it is r voxels either side of the iso surface whatever the gradient."""
    tf = levoy_iso_contours(
        white(), [0.5], [0.8], thickness=2.0, value_range=(0.0, 1.0), gradient_max=0.1, nodes=(401, 101)
    )
    for g in (0.025, 0.05):
        v = 0.5 + np.array([0.0, 1.0, 2.0, 3.0]) * g  # 0, 1, 2, 3 voxels from the surface
        np.testing.assert_allclose(tf.opacity(v, g), [0.8, 0.4, 0.0, 0.0], atol=2e-3)
    assert tf.opacity(0.9, 0.0) == 0.0  # no gradient, off the iso value: inside a material, clear


def test_reference_classifies_by_gradient_magnitude_as_the_closed_form_says():
    """A ramp seen across: a Levoy band of 2 voxels around v = 0.5 shows as a tent across the image, each column
    c·(1 − (1 − α(v))^(L/Δ0)) with α from the value it sees; a 2D TF that wants steeper gradients than the ramp has
    shows nothing; a 1D TF of the envelope (the largest opacity at each value) shows columns the 2D TF does not."""
    data = ramp_data()
    tf = levoy_iso_contours(
        white(), [0.5], [0.3], thickness=2.0, value_range=(0.0, 1.0), gradient_max=0.1, nodes=(801, 101)
    )
    camera = down_y()
    result = reference.render(data, AFFINE, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.25)
    x_voxel = np.arange(SHAPE[0])  # pixel column i sees voxel column i (40 px across 40 voxels)
    alpha = tf.opacity(SLOPE * x_voxel, SLOPE)
    expected = 1.0 - (1.0 - alpha) ** (SHAPE[1] * 1.0)  # L = 12 voxels, Δ0 = 1 voxel
    got = result.image[3, :, 0]
    np.testing.assert_allclose(got[1:-1], expected[1:-1], atol=2e-3)
    assert got.max() > 0.9 and got[:5].max() < 1e-6  # the band, and clear far from it
    steep = TransferFunction2D(white(), np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]), (0.0, 1.0), 2 * SLOPE * 2)
    assert reference.render(data, AFFINE, steep, camera, "EMISSION_ABSORPTION").image.max() < 1e-9
    flat = reference.render(data, AFFINE, tf.envelope(), camera, "EMISSION_ABSORPTION", step_voxels=0.25)
    off_band = np.abs(x_voxel - 20) >= 3  # ≥ 3 voxels from the surface: beyond the 2D band, inside the envelope's
    assert got[off_band].max() < 1e-6 and flat.image[3, 16:25, 0][np.abs(np.arange(16, 25) - 20) >= 3].min() > 0.05


def test_histogram2d_puts_a_ramp_at_its_one_gradient():
    counts, v_edges, g_edges = histogram2d(ramp_data(), (SPACING,) * 3, bins=(20, 8), gradient_max=4 * SLOPE)
    assert counts.sum() == np.prod(SHAPE)
    column = np.argmax(counts.sum(axis=0))
    assert g_edges[column] <= SLOPE < g_edges[column + 1]
    np.testing.assert_allclose(gradient_magnitude(ramp_data(), (SPACING,) * 3)[5:-5, 5, 5], SLOPE, rtol=1e-5)


def test_bad_2d_transfer_functions_are_refused():
    with pytest.raises(ValueError, match="opacities must lie in"):
        TransferFunction2D(white(), [[0.0, 2.0], [0.0, 0.0]], (0, 1), 1.0)
    with pytest.raises(ValueError, match="high > low"):
        TransferFunction2D(white(), [[0.0, 0.0], [0.0, 0.0]], (1, 1), 1.0)
    with pytest.raises(ValueError, match=r"values ≥ 2"):
        TransferFunction2D(white(), [[0.0, 0.0]], (0, 1), 1.0)
    with pytest.raises(ValueError, match="thickness"):
        levoy_iso_contours(white(), [0.5], [0.5], thickness=0.0)
    tf = levoy_iso_contours(white(), [0.5], [0.5])
    with pytest.raises(ValueError, match="post-classified"):
        reference.render(ramp_data(), AFFINE, tf, down_y(), "EMISSION_ABSORPTION", classification="PREINTEGRATED")
