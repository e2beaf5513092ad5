"""Read an OME-Zarr volume again at the pyramid level the scene camera needs (adapter.ome_zarr)."""

import bpy
from bpy.props import EnumProperty

from ..adapter import ome_zarr
from ..adapter.importing import IMPORT_ERRORS
from ..adapter.volume_object import active_volume
from ..nodes import modes
from ._base import OnVolume, finished, refusing


class VOXEL_OPTICS_OT_match_pyramid_level(OnVolume, bpy.types.Operator):
    """Read the OME-Zarr again at the level the scene camera needs (at most the voxel budget), leaving unread the
    chunks the cutting planes cut away; after the camera or a plane moved"""

    bl_idname = "voxel_optics.match_pyramid_level"
    bl_label = "Match Level to Camera"

    quality: EnumProperty(
        name="Quality",
        items=[
            ("VOLUME", "Volume's", "The volume's own quality setting"),
            ("DRAFT", "Draft", "One level coarser than a pixel per voxel"),
            ("STANDARD", "Standard", "A voxel at most a pixel wide at the volume's nearest depth"),
            ("FINAL", "Final", "A voxel at most half a pixel wide"),
        ],
        default="VOLUME",
    )

    @classmethod
    def poll(cls, context):
        return ome_zarr.is_pyramid_volume(active_volume(context))

    @refusing(ValueError, OSError, modes.ModeError, *IMPORT_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        result = ome_zarr.match_camera(context, obj, None if self.quality == "VOLUME" else self.quality)
        if not result["changed"]:
            return finished(self, f"{obj.name}: level {result['level']} already ({result['rule']})")
        return finished(
            self,
            f"{obj.name}: level {result['previous']} → {result['level']} ({result['rule']}); "
            + "; ".join(ome_zarr.describe(obj)),
        )


_register, _unregister = bpy.utils.register_classes_factory((VOXEL_OPTICS_OT_match_pyramid_level,))


def register():
    _register()


def unregister():
    _unregister()
