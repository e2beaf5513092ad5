"""Multichannel volumes (core.channels, adapter.channels): apply the channel rows to the volume's material."""

import bpy

from ..adapter import channels as channel_rows
from ..adapter.classification import rebuild_material
from ..adapter.volume_object import active_volume, grid_path
from ..core import channels as core_channels
from ..nodes import modes
from ._base import OnVolume, refusing

BUILD_ERRORS = (ValueError, OSError, modes.ModeError)


class _OnMultichannel(OnVolume):
    @classmethod
    def poll(cls, context):
        obj = active_volume(context)
        return obj is not None and channel_rows.is_multichannel(obj)


class VOXEL_OPTICS_OT_apply_channels(_OnMultichannel, bpy.types.Operator):
    """Rebuild the volume's material from its channel rows (colour maps, windows, opacities, visibility)"""

    bl_idname = "voxel_optics.apply_channels"
    bl_label = "Apply Channels"
    bl_options = {"REGISTER", "UNDO"}

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        channel_rows.store_rows(obj)
        rebuild_material(context, obj)
        return {"FINISHED"}


class VOXEL_OPTICS_OT_auto_channel_windows(_OnMultichannel, bpy.types.Operator):
    """Set each channel's window from its background (Otsu's threshold) to its 99.5th percentile"""

    bl_idname = "voxel_optics.auto_channel_windows"
    bl_label = "Auto Windows"
    bl_options = {"REGISTER", "UNDO"}

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        chs = channel_rows.channels(obj)
        data = channel_rows.values(obj, grid_path(obj))
        windowed = core_channels.default_channels(data, chs.names)
        for c, tf in enumerate(windowed.tfs):  # the colour maps and opacities as they are, new windows
            color = chs.tfs[c].metadata.get("channel_color", core_channels.default_color(c))
            opacity = float(chs.tfs[c].opacity_points[:, 1].max())
            windowed.tfs[c] = core_channels.channel_tf(color, tf.value_range, opacity)
        windowed.visible, windowed.blend = chs.visible, chs.blend
        channel_rows.store(obj, windowed)
        rebuild_material(context, obj)
        return {"FINISHED"}


_register, _unregister = bpy.utils.register_classes_factory(
    (VOXEL_OPTICS_OT_apply_channels, VOXEL_OPTICS_OT_auto_channel_windows)
)


def register():
    _register()


def unregister():
    _unregister()
