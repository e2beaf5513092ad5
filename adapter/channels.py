"""A multichannel volume's channels on its Volume (core.channels): stored as JSON, edited as the Classify panel's
channel rows.

``settings.channels_json`` holds {"channels": core.channels.Channels.to_dict(), "offsets": each channel's grid
offset} (empty: one field). The file holds one grid per channel (core.channels.grid_name), each relative
to its own outside value. The panel's rows (``voxel_optics_classify.channels``) are a copy of the channels' colour
maps, windows, opacities and visibility: an edit of a row writes the channels back (:func:`store_rows`).
"""

import json

import numpy as np

from ..core import channels as core_channels
from ..core import modes as registry
from ..core import vdb as core_vdb
from ..nodes.modes import ModeError
from ..nodes.osl_material import MAX_OSL_CHANNELS

RENDERERS = ("CYCLES", "EEVEE", "VOXEL_OPTICS", "OSL")
"""The renderers that draw a multichannel volume: Cycles and EEVEE from one material reading every channel's grid,
the engine marching the channels (engine/channels.py), the OSL ray-marcher with its channel slots (at most
nodes.osl_material.MAX_OSL_CHANNELS shown)."""
MATERIAL_RENDERERS = ("CYCLES", "EEVEE")


def is_multichannel(obj):
    return bool(obj.data.voxel_optics.channels_json)


def _stored(obj):
    return json.loads(obj.data.voxel_optics.channels_json)


def channels(obj):
    """The volume's core.channels.Channels, or None for a volume of one field."""
    return core_channels.Channels.from_dict(_stored(obj)["channels"]) if is_multichannel(obj) else None


def offsets(obj):
    """Each channel's grid offset: its value = grid value + offset."""
    return list(_stored(obj)["offsets"])


def grid_names(obj):
    return [core_channels.grid_name(c) for c in range(len(offsets(obj)))]


def values(obj, path):
    """The values (nx, ny, nz, C) in the file ``path`` (volume_object.grid_path: as imported), each channel in its
    own units (read_vdb adds its stamped offset back)."""
    return np.stack([core_vdb.read_vdb(path, grid_name=name).data for name in grid_names(obj)], axis=-1)


def store(obj, chs, channel_offsets=None, rows=True):
    """Make ``chs`` the volume's channels (``channel_offsets`` as stored unless given), and (``rows``) the rows."""
    settings = obj.data.voxel_optics
    if channel_offsets is None:
        channel_offsets = offsets(obj)
    settings.channels_json = json.dumps({"channels": chs.to_dict(), "offsets": [float(o) for o in channel_offsets]})
    settings.transfer_function_json = json.dumps(chs.tfs[0].to_dict())  # (what reads one TF reads the first's)
    classify = obj.data.voxel_optics_classify
    classify.preset = "CUSTOM"
    classify.automatic_choice = f"{chs.count} channels: " + ", ".join(chs.names)
    classify.automatic_rule = ""
    if rows:
        sync_rows(obj)


_SYNCING = False


def sync_rows(obj):
    """The panel's rows from the stored channels (no edit callbacks while they are written)."""
    global _SYNCING
    chs = channels(obj)
    classify = obj.data.voxel_optics_classify
    _SYNCING = True
    try:
        classify.channels.clear()
        for c, tf in enumerate(chs.tfs if chs is not None else ()):
            row = classify.channels.add()
            row.name, row.visible = chs.names[c], chs.visible[c]
            color = tf.metadata.get("channel_color")
            row.colour = color if color in core_channels.CHANNEL_COLORS else "GRAY"
            row.low, row.high = (float(v) for v in tf.value_range)
            row.opacity = float(tf.opacity_points[:, 1].max())
        if chs is not None:
            classify.channel_blend = chs.blend
    finally:
        _SYNCING = False


def store_rows(obj):
    """A row (or the blend) was edited: the channels from the rows, stored (no-op while sync_rows writes them)."""
    if _SYNCING or not is_multichannel(obj):
        return False
    classify = obj.data.voxel_optics_classify
    tfs, names, visible = [], [], []
    for row in classify.channels:
        high = row.high if row.high > row.low else row.low + 1e-6 * max(1.0, abs(row.low))
        tfs.append(core_channels.channel_tf(row.colour, (row.low, high), row.opacity))
        names.append(row.name)
        visible.append(bool(row.visible))
    store(obj, core_channels.Channels(tfs, visible, classify.channel_blend, names), rows=False)
    return True


def describe(obj):
    """'DAPI green 0 … 832, GFP magenta 0 … 790 (additive)': each shown channel's colour map and window."""
    chs = channels(obj)
    parts = [
        f"{chs.names[c]} {chs.tfs[c].metadata.get('channel_color', 'custom').lower()} "
        f"{chs.tfs[c].value_range[0]:.4g} … {chs.tfs[c].value_range[1]:.4g}"
        for c in chs.shown
    ]
    return f"{', '.join(parts) or 'no channel shown'} ({chs.blend.lower()})"


def check(obj, mode, engine, classification="POST"):
    """A ModeError, before anything changes, for what a multichannel volume cannot be set to."""
    if not is_multichannel(obj):
        return
    if engine not in RENDERERS:
        raise ModeError(
            f"a multichannel volume renders in {', '.join(RENDERERS)} for now; found {engine!r} "
            "(import one channel, channel=N, for the other renderers)"
        )
    if classification != "POST":
        raise ModeError(f"a multichannel volume is post-classified (each channel per sample); found {classification!r}")
    offered = [m for m in core_channels.MODES if m in registry.RENDERER_BY_NAME[engine].modes]
    if mode not in offered:
        raise ModeError(f"a multichannel volume renders in {', '.join(offered)} on {engine}; found {mode!r}")
    chs = channels(obj)
    if engine == "OSL" and len(chs.shown) > MAX_OSL_CHANNELS:
        raise ModeError(
            f"the OSL ray-marcher marches at most {MAX_OSL_CHANNELS} channels together; {len(chs.shown)} are shown "
            "(hide some, or render with the Voxel Optics engine)"
        )
    if chs.blend == "INDEPENDENT" and mode == "EMISSION_ABSORPTION" and engine in MATERIAL_RENDERERS:
        raise ModeError(
            "Cycles and EEVEE draw the channels as one medium (Additive): Independent blending needs a marcher"
        )


def osl_inputs(obj, path, mode):
    """(values of the first visible channel, its TF, [(values, TF)] of the other visible ones, independent) that the
    OSL ray-marcher draws ``obj`` with from the values file ``path``, the Opacity Scale applied to every TF; the
    first two None when no channel is shown."""
    chs, scale = channels(obj), obj.data.voxel_optics.opacity_scale
    data = values(obj, path)
    drawn = [(np.ascontiguousarray(data[..., c]), chs.tfs[c].scaled(scale)) for c in chs.shown]
    independent = chs.blend == "INDEPENDENT" and mode == "EMISSION_ABSORPTION"
    if not drawn:
        return None, None, [], independent
    return drawn[0][0], drawn[0][1], drawn[1:], independent


def material_inputs(obj):
    """(Channels, offsets, grid names) that nodes.modes.build_material draws a multichannel volume with."""
    return channels(obj), offsets(obj), grid_names(obj)
