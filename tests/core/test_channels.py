"""Multichannel volumes (core.channels) and their reference images (core.reference_channels) against closed forms."""

import numpy as np
import pytest

from voxel_optics.core import channels as core_channels
from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.channels import Channels, channel_tf
from voxel_optics.core.optics import extinction_from_opacity
from voxel_optics.core.reference_channels import render_channels
from voxel_optics.core.transfer import TransferFunction

SHAPE = (6, 6, 10)
SPACING = 2.0
AFFINE = np.diag([SPACING, SPACING, SPACING, 1.0])
DEPTH = SHAPE[2] * SPACING  # the box of cells along z, in scene units


def flat_tf(color, opacity):
    """Constant colour and opacity over 0…1."""
    return TransferFunction("flat", [[0.0, *color], [1.0, *color]], [[0.0, opacity], [1.0, opacity]])


def ramp_tf(color, opacity):
    """Constant colour, opacity rising from 0 at value 0 to ``opacity`` at 1."""
    return TransferFunction("ramp", [[0.0, *color], [1.0, *color]], [[0.0, 0.0], [1.0, opacity]])


def down_z(resolution=4):
    """An orthographic camera looking down −z through the middle of the box (every ray crosses DEPTH)."""
    centre = AFFINE[:3, :3] @ (np.array(SHAPE) / 2.0 - 0.5)
    return Camera.look_at(
        centre + np.array([0.0, 0.0, 100.0]),
        centre,
        up=(0.0, 1.0, 0.0),
        type="ORTHO",
        ortho_scale=4.0,
        resolution_x=resolution,
        resolution_y=resolution,
        clip_start=0.01,
        clip_end=1e4,
    )


def two_channels(blend="ADDITIVE"):
    red, blue = flat_tf((1.0, 0.0, 0.0), 0.2), flat_tf((0.0, 0.0, 1.0), 0.5)
    return Channels([red, blue], blend=blend)


def constant_data(values=(0.5, 0.5)):
    return np.stack([np.full(SHAPE, v, dtype=np.float32) for v in values], axis=-1)


def sigmas(chs):
    return [extinction_from_opacity(tf.opacity(0.5), SPACING) for tf in chs.tfs]


BACKGROUND = np.array([0.1, 0.2, 0.3])


def test_additive_emission_absorption_is_one_medium_of_summed_extinction_and_emission():
    """σ = σ₁ + σ₂, ε = σ₁c₁ + σ₂c₂: P = (ε/σ)(1 − e^(−σL)) + e^(−σL)·B."""
    chs = two_channels()
    s1, s2 = sigmas(chs)
    result = render_channels(
        constant_data(), AFFINE, chs, down_z(), "EMISSION_ABSORPTION", step_voxels=0.25, background=BACKGROUND
    )
    total = s1 + s2
    t = np.exp(-total * DEPTH)
    expected = (s1 * np.array([1.0, 0, 0]) + s2 * np.array([0, 0, 1.0])) / total * (1 - t) + t * BACKGROUND
    assert np.allclose(result.image, expected, atol=1e-9)
    assert np.allclose(result.alpha, 1 - t)


def test_independent_emission_absorption_adds_each_channel_alone():
    """Each channel absorbs only its own light: P = Σ c_k(1 − e^(−σ_k L)) + Π e^(−σ_k L)·B — brighter than the
    additive medium, where each channel also absorbs the other's."""
    chs = two_channels("INDEPENDENT")
    s1, s2 = sigmas(chs)
    result = render_channels(
        constant_data(), AFFINE, chs, down_z(), "EMISSION_ABSORPTION", step_voxels=0.25, background=BACKGROUND
    )
    t1, t2 = np.exp(-s1 * DEPTH), np.exp(-s2 * DEPTH)
    expected = np.array([1 - t1, 0, 1 - t2]) + t1 * t2 * BACKGROUND
    assert np.allclose(result.image, expected, atol=1e-9)
    assert np.allclose(result.alpha, 1 - t1 * t2)
    additive = render_channels(
        constant_data(),
        AFFINE,
        two_channels(),
        down_z(),
        "EMISSION_ABSORPTION",
        step_voxels=0.25,
        background=BACKGROUND,
    )
    assert np.all(result.image[..., [0, 2]] > additive.image[..., [0, 2]] + 1e-3)


def test_emission_and_xray_add_the_channels():
    chs = two_channels()
    s1, s2 = sigmas(chs)
    emission = render_channels(constant_data(), AFFINE, chs, down_z(), "EMISSION", step_voxels=0.5)
    assert np.allclose(emission.image, [s1 * DEPTH, 0.0, s2 * DEPTH], atol=1e-9)
    xray = render_channels(constant_data(), AFFINE, chs, down_z(), "XRAY", step_voxels=0.5)
    assert np.allclose(xray.image, np.exp(-(s1 + s2) * DEPTH), atol=1e-12)


def test_mip_projects_each_channel_and_adds_their_colours():
    """Channel 1 peaks at one voxel, channel 2 at another on the same ray: the pixel is c₁(max₁) + c₂(max₂)."""
    data = np.zeros(SHAPE + (2,), dtype=np.float32)
    data[..., 1:4, 0] = 0.8  # a slab of channel 1 at z = 1…3
    data[..., 6:9, 1] = 0.6  # and one of channel 2 at z = 6…8
    green = channel_tf("GREEN", (0.0, 1.0))
    magenta = channel_tf("MAGENTA", (0.0, 1.0))
    result = render_channels(
        data, AFFINE, Channels([green, magenta]), down_z(), "MIP", step_voxels=0.25, background=BACKGROUND
    )
    assert np.allclose(result.image, [0.6, 0.8, 0.6], atol=1e-9)
    assert np.all(result.alpha == 1.0)
    # the channel colour maps ramp from black: a channel at its window's low end adds nothing
    assert np.allclose(green.color(0.0), 0.0) and np.allclose(magenta.color(1.0), [1.0, 0.0, 1.0])


def test_hidden_channel_adds_nothing_and_one_channel_is_its_transfer_function():
    data = np.random.default_rng(3).random(SHAPE + (2,)).astype(np.float32)
    tf = ramp_tf((0.9, 0.5, 0.2), 0.6)
    other = flat_tf((0.0, 1.0, 0.0), 0.9)
    camera = down_z(6)
    for mode in ("EMISSION_ABSORPTION", "MIP"):
        hidden = Channels([tf, other], visible=[True, False])
        single = reference.render(
            np.ascontiguousarray(data[..., 0]), AFFINE, tf, camera, mode, step_voxels=0.5, background=BACKGROUND
        )
        both = render_channels(data, AFFINE, hidden, camera, mode, step_voxels=0.5, background=BACKGROUND)
        assert np.allclose(both.image, single.image, atol=1e-9), mode
        assert single.image.std() > 1e-3  # (the field varies: a real comparison)


def test_each_channel_blends_toward_its_own_background():
    """Blender's boundary rule per channel: the X-ray image of two channels is the product of each channel's own
    (optical depths add exactly), each padded with its own outside value."""
    rng = np.random.default_rng(5)
    data = rng.random(SHAPE + (2,)).astype(np.float32)
    chs = Channels([ramp_tf((1, 1, 1), 0.1), ramp_tf((1, 1, 1), 0.3)])
    camera = Camera.orbit(
        AFFINE[:3, :3] @ (np.array(SHAPE) / 2.0),
        200.0,
        30.0,
        20.0,
        type="ORTHO",
        ortho_scale=30.0,
        resolution_x=12,
        resolution_y=12,
        clip_start=0.01,
        clip_end=1e4,
    )
    outside = (0.2, 0.7)
    both = render_channels(data, AFFINE, chs, camera, "XRAY", step_voxels=0.5, outside=outside)
    product = np.ones((12, 12, 3))
    for c in range(2):
        part = reference.render(
            np.ascontiguousarray(data[..., c]), AFFINE, chs.tfs[c], camera, "XRAY", step_voxels=0.5, outside=outside[c]
        )
        product *= part.image
    assert np.allclose(both.image, product, atol=1e-9)
    assert product.min() < 0.9  # (the rays cross the volume)


@pytest.mark.parametrize(
    "call, message",
    [
        (dict(mode="SHADED"), "renders in"),
        (dict(mode="EMISSION_ABSORPTION", classification="PREINTEGRATED"), "post-classified"),
        (dict(mode="MIP", empty_space_skipping=True), "skipping"),
        (dict(mode="MIP", data=np.zeros(SHAPE + (3,))), r"\(nx, ny, nz, 2\)"),
    ],
)
def test_what_a_multichannel_render_refuses(call, message):
    data = call.pop("data", constant_data())
    with pytest.raises(ValueError, match=message):
        render_channels(data, AFFINE, two_channels(), down_z(), **call)


def test_channels_refuse_what_they_cannot_hold():
    tf = flat_tf((1, 1, 1), 0.5)
    with pytest.raises(ValueError, match="1…8 channels"):
        Channels([tf] * 9)
    with pytest.raises(ValueError, match="visibility"):
        Channels([tf, tf], visible=[True])
    with pytest.raises(ValueError, match="blend"):
        Channels([tf], blend="MULTIPLY")
    with pytest.raises(ValueError, match="unknown channel colour"):
        channel_tf("PURPLE", (0, 1))
    with pytest.raises(ValueError, match="high > low"):
        channel_tf("GREEN", (1, 1))


def test_default_channels_window_each_channel_and_round_trip():
    rng = np.random.default_rng(0)
    data = np.stack([rng.normal(100, 10, SHAPE), rng.normal(5000, 300, SHAPE)], axis=-1)
    chs = core_channels.default_channels(data, names=["DAPI", "GFP"])
    assert [tf.metadata["channel_color"] for tf in chs.tfs] == ["GREEN", "MAGENTA"]
    assert chs.tfs[0].value_range[1] < 200 < chs.tfs[1].value_range[0]
    again = Channels.from_dict(chs.to_dict())
    assert again.names == ["DAPI", "GFP"] and again.tfs == chs.tfs and again.visible == [True, True]


def test_a_channels_automatic_window_starts_at_its_background():
    """A fluorescence channel is mostly dim background with sparse bright signal: its window starts at the
    background (Otsu's threshold), so the background is clear, not glowing as from the 1st percentile."""
    rng = np.random.default_rng(1)
    values = rng.normal(100.0, 5.0, (20, 20, 20))
    values[5:9, 5:9, 5:9] = rng.normal(1000.0, 50.0, (4, 4, 4))
    lo, hi = core_channels.channel_window(values)
    assert lo > 120.0 and hi > 900.0  # above the background's noise, up to the signal
    tf = channel_tf("GREEN", (lo, hi))
    assert float(tf.opacity(np.array([110.0]))[0]) == 0.0
