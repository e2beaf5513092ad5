"""The reference image of a multichannel volume (core.channels): the ground truth every renderer's channels are
checked against.

Additive emission–absorption, emission and X-ray march the channels together: one walk samples every channel at
each sample point and classifies it by the additive model (core.channels.Channels.extinction / color, which the
reference's post-classifier takes as it takes a transfer function). MIP, MinIP and the average project each
channel on its own walk and add the colours; INDEPENDENT emission–absorption renders each channel alone and adds
the images. Post-classification only (a pre-integration table per pair of channels' values does not exist), no
empty-space skipping (its macrocells hold one field's range).
"""

import numpy as np

from . import reference
from .channels import check_mode, combine, renders_separately


class _Joint:
    """The channels as the reference's post-classifier reads a transfer function (values (n, C))."""

    joint_channels = True

    def __init__(self, channels):
        self.channels = channels
        self.value_range = channels.value_range

    def extinction(self, values, voxel_size):
        return self.channels.extinction(values, voxel_size)

    def color(self, values):
        return self.channels.color(values)


def render_channels(volume_data, index_to_world, channels, camera, mode, **options):
    """core.reference.render's image of ``volume_data`` (nx, ny, nz, C) under ``channels`` (core.channels.Channels);
    ``options`` as render takes them, ``outside`` one value or one per channel (each channel's grid background).
    """
    check_mode(mode, channels.blend)
    data = np.asarray(volume_data)
    if data.ndim != 4 or data.shape[3] != channels.count:
        raise ValueError(
            f"{channels.count} channels need values shaped (nx, ny, nz, {channels.count}), found {data.shape}"
        )
    if options.get("classification", "POST") != "POST":
        raise ValueError(
            f"a multichannel volume is post-classified, found classification {options['classification']!r}"
        )
    if options.get("empty_space_skipping"):
        raise ValueError("empty-space skipping reads one field's range: off for a multichannel volume")
    outside = options.pop("outside", None)
    reach = options.pop("reach", reference.BLEND_REACH)
    background = np.asarray(options.pop("background", (0.0, 0.0, 0.0)), dtype=np.float64).reshape(3)
    if outside is not None:  # each channel blends toward its own background: pad each, then render unpadded
        outside = np.broadcast_to(np.asarray(outside, dtype=np.float64), (channels.count,))
        padded = [
            reference.blended_boundary(data[..., c], index_to_world, outside[c], reach) for c in range(channels.count)
        ]
        if options.get("voxel_size") is None:
            options["voxel_size"] = reference.voxel_size_of(index_to_world)
        data = np.stack([p[0] for p in padded], axis=-1)
        index_to_world = padded[0][1]
        options["cutting_planes"] = list(options.get("cutting_planes", ())) + padded[0][2]
    if not renders_separately(mode, channels.blend):
        return reference.render(data, index_to_world, _Joint(channels), camera, mode, background=background, **options)
    parts, samples = [], 0
    for c in channels.shown:
        part = reference.render(
            np.ascontiguousarray(data[..., c]),
            index_to_world,
            channels.tfs[c],
            camera,
            mode,
            background=(0, 0, 0),
            **options,
        )
        parts.append((part.image, part.alpha))
        samples += part.stats["samples"]
    image, alpha = combine(parts, mode, background, (camera.resolution_y, camera.resolution_x))
    stats = {"samples": samples, "mode": mode, "blend": channels.blend, "channels": len(channels.shown)}
    return reference.RenderResult(image, alpha, stats)
