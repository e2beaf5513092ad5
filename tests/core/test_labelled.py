"""An intensity volume coloured by its label map (core.labelled) in the reference, against closed forms."""

import numpy as np
import pytest

from voxel_optics.core import labels as core_labels
from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.labelled import LabelledError, LabelledTransferFunction, check_grids
from voxel_optics.core.labels import Label, LabelTable
from voxel_optics.core.optics import extinction_from_opacity
from voxel_optics.core.transfer import TransferFunction

SHAPE = (8, 8, 10)
SPACING = 2.0
AFFINE = np.diag([SPACING, SPACING, SPACING, 1.0])
DEPTH = SHAPE[2] * SPACING
RED, GREEN, BLUE, WHITE = np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], np.ones(3)
BACKGROUND = np.array([0.1, 0.2, 0.3])
ALPHA = 0.3


def white_tf():
    return TransferFunction("flat", [[0.0, 1, 1, 1], [1.0, 1, 1, 1]], [[0.0, ALPHA], [1.0, ALPHA]])


def table(hidden=()):
    colours = {0: (0.0, 0.0, 0.0), 1: tuple(RED), 2: tuple(GREEN), 3: tuple(BLUE)}
    return LabelTable(
        {v: Label(v, f"l{v}", c, 0.8 if v else 0.0, v not in hidden and v != 0) for v, c in colours.items()}, "test"
    )


def down_z(resolution=8):
    """Orthographic, down −z, one pixel per voxel column (pixel centres on the voxel centres)."""
    centre = AFFINE[:3, :3] @ (np.array(SHAPE) / 2.0 - 0.5)
    return Camera.look_at(
        centre + np.array([0.0, 0.0, 100.0]),
        centre,
        up=(0.0, 1.0, 0.0),
        type="ORTHO",
        ortho_scale=SHAPE[0] * SPACING,
        resolution_x=resolution,
        resolution_y=resolution,
        clip_start=0.01,
        clip_end=1e4,
    )


def render(labels, mode="EMISSION_ABSORPTION", camera=None, **options):
    intensity = np.full(SHAPE, 0.5, dtype=np.float32)
    settings = {k: options.pop(k) for k in ("strength", "unlabelled", "hidden") if k in options}
    tf = LabelledTransferFunction.from_table(
        white_tf(),
        labels,
        table(settings.pop("hidden", ())),
        **settings,
    )
    options.setdefault("background", BACKGROUND)
    return reference.render(intensity, AFFINE, tf, camera or down_z(), mode, step_voxels=0.25, **options)


SIGMA = extinction_from_opacity(ALPHA, SPACING)
T_HALF = np.exp(-SIGMA * DEPTH / 2)


def front_blue_back_red():
    labels = np.ones(SHAPE, dtype=np.int32)
    labels[..., 5:] = 3  # the camera (at +z) sees blue first
    return labels


def test_each_column_takes_its_labels_colour_and_the_intensitys_opacity():
    labels = np.full(SHAPE, 3, dtype=np.int32)
    labels[:4] = 1
    result = render(labels)
    t = np.exp(-SIGMA * DEPTH)
    red, blue = RED * (1 - t) + t * BACKGROUND, BLUE * (1 - t) + t * BACKGROUND
    columns = result.image.reshape(-1, SHAPE[0], 3)
    left = np.allclose(columns[:, :4], red, atol=1e-9) and np.allclose(columns[:, 4:], blue, atol=1e-9)
    right = np.allclose(columns[:, :4], blue, atol=1e-9) and np.allclose(columns[:, 4:], red, atol=1e-9)
    assert left or right
    assert np.allclose(result.alpha, 1 - t)


def test_labels_along_the_ray_are_composited_front_to_back():
    result = render(front_blue_back_red())
    want = BLUE * (1 - T_HALF) + T_HALF * RED * (1 - T_HALF) + T_HALF**2 * BACKGROUND
    assert np.allclose(result.image, want, atol=1e-9)


def test_a_hidden_label_is_cut_away_and_the_unlabelled_drawn_or_not():
    result = render(front_blue_back_red(), hidden=(3,))
    assert np.allclose(result.image, RED * (1 - T_HALF) + T_HALF * BACKGROUND, atol=1e-9)
    labels = front_blue_back_red()
    labels[..., :5] = 0  # the back half unlabelled: the intensity's own white, or nothing
    shown = render(labels)
    assert np.allclose(shown.image, BLUE * (1 - T_HALF) + T_HALF * WHITE * (1 - T_HALF) + T_HALF**2 * BACKGROUND)
    hidden = render(labels, unlabelled="HIDE")
    assert np.allclose(hidden.image, BLUE * (1 - T_HALF) + T_HALF * BACKGROUND, atol=1e-9)


def test_strength_mixes_the_label_colour_with_the_intensitys():
    labels = np.ones(SHAPE, dtype=np.int32)
    t = np.exp(-SIGMA * DEPTH)
    result = render(labels, strength=0.25)
    assert np.allclose(result.image, (0.75 * WHITE + 0.25 * RED) * (1 - t) + t * BACKGROUND, atol=1e-9)


def test_emission_and_xray_follow_the_same_model():
    result = render(front_blue_back_red(), mode="EMISSION", background=(0, 0, 0))
    assert np.allclose(result.image, (BLUE + RED) * SIGMA * DEPTH / 2, atol=1e-9)
    xray = render(front_blue_back_red(), mode="XRAY", hidden=(3,))
    assert np.allclose(xray.image, T_HALF, atol=1e-9)


def test_between_a_red_and_a_blue_label_no_pixel_takes_label_2s_green():
    """Labels 1 (red) and 3 (blue) touch; the table's label 2 is green. Sampled nearest, as the model says, no
    pixel of an oblique view has any green; read through the label table trilinearly (the labels' own values
    interpolated, as a scalar field would be), the band between them turns green."""
    labels = np.ones(SHAPE, dtype=np.int32)
    labels[4:] = 3
    camera = Camera.look_at(
        (60.0, 45.0, 70.0), (7.0, 7.0, 9.0), type="ORTHO", ortho_scale=30.0, resolution_x=24, resolution_y=24
    )
    image = render(labels, camera=camera, background=(0, 0, 0)).image
    assert image[..., 0].max() > 0.2 and image[..., 2].max() > 0.2
    assert image[..., 1].max() == 0.0
    blended = reference.render(
        labels.astype(np.float32),
        AFFINE,
        core_labels.transfer_function(table(), on="VALUE"),
        camera,
        "EMISSION_ABSORPTION",
        step_voxels=0.25,
    )
    assert blended.image[..., 1].max() > 0.05


def test_labels_on_other_voxels_or_modes_without_a_transfer_function_are_refused():
    check_grids(SHAPE, AFFINE, SHAPE, AFFINE)
    with pytest.raises(LabelledError, match=r"expected shape \(8, 8, 10\), found \(8, 8, 9\)"):
        check_grids(SHAPE, AFFINE, (8, 8, 9), AFFINE)
    moved = AFFINE.copy()
    moved[0, 3] = 1.0
    with pytest.raises(LabelledError, match="must lie on the volume's voxels"):
        check_grids(SHAPE, AFFINE, SHAPE, moved)
    with pytest.raises(LabelledError, match="strength"):
        LabelledTransferFunction.from_table(white_tf(), np.ones(SHAPE, np.int32), table(), strength=2.0)
    with pytest.raises(ValueError, match="labels colour a volume post-classified in EMISSION_ABSORPTION"):
        render(np.ones(SHAPE, dtype=np.int32), mode="MIP")
