"""Add-on preferences: where converted OpenVDB grids are cached."""
import os

import bpy
from bpy.props import StringProperty

ADDON_ID = __package__.rpartition(".")[0] or __package__


class VoxelOpticsPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    cache_dir: StringProperty(
        name="Cache Folder",
        description="Where converted .vdb grids are written (empty: the extension's user folder)",
        subtype="DIR_PATH",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "cache_dir")
        self.layout.label(text=f"In use: {cache_dir(context)}")


def cache_dir(context=None):
    """The cache folder in force: the preference if set, else the extension's user folder."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    chosen = addon.preferences.cache_dir if addon and addon.preferences else ""
    if chosen:
        return bpy.path.abspath(chosen)
    try:
        return bpy.utils.extension_path_user(ADDON_ID, path="cache", create=True)
    except (ValueError, AttributeError):  # running from a source tree, not as an installed extension
        return os.path.join(bpy.utils.user_resource("CACHE"), "voxel_optics")


_register, _unregister = bpy.utils.register_classes_factory((VoxelOpticsPreferences,))


def register():
    _register()


def unregister():
    _unregister()
