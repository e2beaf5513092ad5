"""A multichannel volume in the Voxel Optics engine (core.channels): its channels read from the one .vdb, marched
together where the additive model needs it (kernel.prepare_channels: emission–absorption, emission, X-ray), or
each rendered on its own and combined (core.channels.combine: the projections, Independent emission–absorption),
as core.reference_channels computes them."""

import json
from dataclasses import dataclass, field

import numpy as np

from ..adapter import channels as channel_rows
from ..adapter import grid_files
from ..adapter.volume_object import grid_path
from ..core import channels as core_channels
from . import kernel

_prepared = {}  # (values file, channels JSON, Opacity Scale, affine, voxel size) → ChannelScenes (two at most)


@dataclass(eq=False)
class ChannelScenes:
    """A multichannel volume's kernel scenes: ``joint`` (its visible channels together) and ``single`` (one per
    channel index), each made when a mode first needs it."""

    channels: core_channels.Channels
    values: np.ndarray
    index_to_scene: np.ndarray
    voxel_size: float
    joint: object = None
    single: dict = field(default_factory=dict)

    @property
    def tf(self):
        return self.channels.tfs[0]


def prepared(obj, mode, ready):
    """The ChannelScenes ``mode`` needs for ``obj`` (cached while its file, channels and Opacity Scale stay);
    ``ready(storage)`` makes the kernel for a grid storage type ready (engine.blender.ready_kernel). A ValueError
    names what a multichannel volume cannot be rendered in."""
    settings = obj.data.voxel_optics
    chs = channel_rows.channels(obj)
    core_channels.check_mode(mode, chs.blend)
    path = grid_path(obj)
    if grid_files.file_problem(path):  # gone or damaged: say which and what to do (Rebuild Grids)
        raise ValueError(grid_files.describe(obj))
    key = (path, settings.channels_json, settings.opacity_scale, settings.affine_json, settings.voxel_size)
    entry = _prepared.get(key)
    if entry is None:
        scaled = core_channels.Channels(
            [tf.scaled(settings.opacity_scale) for tf in chs.tfs], chs.visible, chs.blend, chs.names
        )
        index_to_scene = np.array(json.loads(settings.affine_json), dtype=np.float64)
        entry = ChannelScenes(scaled, channel_rows.values(obj, path), index_to_scene, settings.voxel_size)
        for old in list(_prepared)[:-1]:
            _prepared.pop(old)
        _prepared[key] = entry
    scenes = []
    if core_channels.renders_separately(mode, chs.blend):
        for c in entry.channels.shown:
            if c not in entry.single:
                entry.single[c] = kernel.prepare(
                    np.ascontiguousarray(entry.values[..., c]),
                    entry.index_to_scene,
                    entry.channels.tfs[c],
                    voxel_size=entry.voxel_size,
                )
            scenes.append(entry.single[c])
    elif entry.channels.shown:
        if entry.joint is None:
            entry.joint = kernel.prepare_channels(
                entry.values, entry.index_to_scene, entry.channels, voxel_size=entry.voxel_size
            )
        scenes.append(entry.joint)
    for storage in {scene.data.dtype.name for scene in scenes}:
        ready(storage)
    return entry


def render(entry, camera, mode, **options):
    """kernel.render's (image, alpha, stats) of the multichannel volume ``entry`` in ``mode`` with ``options``."""
    chs = entry.channels
    shape = (camera.resolution_y, camera.resolution_x)
    if not chs.shown:  # every channel hidden: the background alone
        image, alpha = core_channels.combine([], mode, options["background"], shape)
        return image.astype(np.float32), alpha.astype(np.float32), {"samples": 0, "seconds": 0.0, "cancelled": False}
    if not core_channels.renders_separately(mode, chs.blend):
        image, alpha, stats = kernel.render(entry.joint, camera, mode, **options)
        return image, alpha, dict(stats, channels=len(chs.shown), blend=chs.blend)
    callback = options.pop("tile_callback", None)
    parts, total = [], []
    for n, c in enumerate(chs.shown):

        def part(row_start, row_stop, image, alpha, n=n):  # the job's progress, channel after channel
            return callback(row_start, (n * shape[0] + row_stop) // len(chs.shown), image, alpha)

        image, alpha, stats = kernel.render(
            entry.single[c],
            camera,
            mode,
            **dict(options, background=(0.0, 0.0, 0.0)),
            tile_callback=part if callback else None,
        )
        if stats["cancelled"]:
            return image, alpha, stats
        parts.append((image, alpha))
        total.append(stats)
    image, alpha = core_channels.combine(parts, mode, options["background"], shape)
    stats = dict(total[0], channels=len(chs.shown), blend=chs.blend)
    stats.update(samples=sum(s["samples"] for s in total), seconds=sum(s["seconds"] for s in total))
    return image.astype(np.float32), alpha.astype(np.float32), stats
