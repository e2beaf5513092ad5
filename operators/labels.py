"""Label maps (core.labels, adapter.labels): read a label table, apply the labels to every renderer."""

import dataclasses
import os

import bpy
from bpy.props import StringProperty

from ..adapter import labels as label_rows
from ..adapter.classification import rebuild_material
from ..adapter.volume_object import active_volume
from ..core import labels as core_labels
from ..nodes import modes
from ..nodes.osl_material import OSLBuildError
from ._base import OnVolume, refusing

BUILD_ERRORS = (ValueError, OSError, modes.ModeError, OSLBuildError)  # LabelError is a ValueError


class _OnLabelMap(OnVolume):
    @classmethod
    def poll(cls, context):
        obj = active_volume(context)
        return obj is not None and label_rows.is_label_map(obj)


class VOXEL_OPTICS_OT_load_label_table(_OnLabelMap, bpy.types.Operator):
    """Name and colour the labels from a 3D Slicer colour table or an ITK-SNAP label file"""

    bl_idname = "voxel_optics.load_label_table"
    bl_label = "Load Label Colours"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="File", subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.ctbl;*.txt;*.lut", options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        path = bpy.path.abspath(self.filepath)
        read = core_labels.read_table(path)  # LabelError (what was expected and found): nothing changed
        present = label_rows.table(obj).values()
        table = core_labels.table_for(present, read)
        label_rows.store_table(obj, table)
        rebuild_material(context, obj)
        named = sum(1 for value in present if value in read)
        self.report({"INFO"}, f"{obj.name}: {named} of {len(present)} labels named by {os.path.basename(path)}")
        return {"FINISHED"}


class VOXEL_OPTICS_OT_apply_labels(_OnLabelMap, bpy.types.Operator):
    """Rebuild the volume's material from its labels (the Voxel Optics engine follows edits at once)"""

    bl_idname = "voxel_optics.apply_labels"
    bl_label = "Apply Labels"
    bl_options = {"REGISTER", "UNDO"}

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        label_rows.store_rows(obj)
        rebuild_material(context, obj)
        return {"FINISHED"}


class VOXEL_OPTICS_OT_show_all_labels(_OnLabelMap, bpy.types.Operator):
    """Show every label but the background (value 0)"""

    bl_idname = "voxel_optics.show_all_labels"
    bl_label = "Show All"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        obj = active_volume(context)
        table = label_rows.table(obj)
        labels = {v: dataclasses.replace(lab, visible=v != 0) for v, lab in table.labels.items()}
        label_rows.store_table(obj, core_labels.LabelTable(labels, table.source))
        return {"FINISHED"}


_register, _unregister = bpy.utils.register_classes_factory(
    (VOXEL_OPTICS_OT_load_label_table, VOXEL_OPTICS_OT_apply_labels, VOXEL_OPTICS_OT_show_all_labels)
)


def register():
    _register()


def unregister():
    _unregister()
