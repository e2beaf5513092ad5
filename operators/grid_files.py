"""Operator and handler: write a volume's missing or damaged cache files again (adapter/grid_files.py)."""

import bpy
from bpy.app.handlers import persistent

from ..adapter import grid_rebuild
from ..adapter.importing import IMPORT_ERRORS
from ..adapter.volume_object import active_volume
from ._base import OnVolume, refusing


class VOXEL_OPTICS_OT_rebuild_grids(OnVolume, bpy.types.Operator):
    """Write the active volume's missing or damaged grid files again, from its source file"""

    bl_idname = "voxel_optics.rebuild_grids"
    bl_label = "Rebuild Grids"

    @refusing(grid_rebuild.GridFileError, *IMPORT_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        rebuilt = grid_rebuild.rebuild(context, obj)
        if not rebuilt:
            self.report({"INFO"}, f"{obj.name}: its grid files are whole; nothing to rebuild")
        else:
            self.report({"INFO"}, f"{obj.name}: rebuilt {len(rebuilt)} grid file(s) from its source")
        return {"FINISHED"}


@persistent
def rebuild_on_load(_filepath=None):
    """A file opened whose volumes' cache files are gone or damaged (a cleaned cache, another machine, a disk that
    filled up): write them again where the source is at hand; the others are said on the console and in the panels."""
    grid_rebuild.check_all(bpy.context)


_register, _unregister = bpy.utils.register_classes_factory((VOXEL_OPTICS_OT_rebuild_grids,))


def register():
    _register()
    bpy.app.handlers.load_post.append(rebuild_on_load)


def unregister():
    bpy.app.handlers.load_post.remove(rebuild_on_load)
    _unregister()
