"""Panels: the "Voxel Optics" sidebar tab of the 3D View and a panel in the Volume's data properties; they only draw."""
import bpy


def _draw_workflow(layout, context):
    obj = context.active_object
    col = layout.column(align=True)
    col.label(text="1. Import", icon="IMPORT")
    col.operator("voxel_optics.import_volume", icon="FILE_VOLUME")
    col.operator("voxel_optics.add_sample_volume", icon="MESH_ICOSPHERE")
    if obj is None or obj.type != "VOLUME" or not obj.data.voxel_optics.is_voxel_optics:
        layout.label(text="Select a Voxel Optics volume", icon="INFO")
        return
    settings = obj.data.voxel_optics
    box = layout.box()
    box.label(text="2. Classify", icon="COLOR")
    box.label(text=f"Values {settings.value_min:.4g} … {settings.value_max:.4g} {settings.units}")
    box.prop(settings, "classification")
    box.prop(settings, "density_scale")
    box = layout.box()
    box.label(text="3. Mode", icon="SHADING_RENDERED")
    box.prop(settings, "mode")
    box.prop(settings, "engine")
    box.prop(settings, "quality")
    op = box.operator("voxel_optics.set_mode", text="Apply Mode")
    op.mode, op.engine, op.quality = settings.mode, settings.engine, settings.quality
    box = layout.box()
    box.label(text="4. Cut", icon="MOD_BOOLEAN")
    row = box.row(align=True)
    row.operator("voxel_optics.add_cutting_plane", text="Plane").kind = "PLANE"
    row.operator("voxel_optics.add_cutting_plane", text="Crop Box").kind = "BOX"
    box = layout.box()
    box.label(text="5. Render", icon="RENDER_STILL")
    box.operator("voxel_optics.frame_camera", icon="CAMERA_DATA")


class VIEW3D_PT_voxel_optics(bpy.types.Panel):
    bl_label = "Voxel Optics"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Voxel Optics"

    def draw(self, context):
        _draw_workflow(self.layout, context)


class DATA_PT_voxel_optics(bpy.types.Panel):
    bl_label = "Voxel Optics"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "data"

    @classmethod
    def poll(cls, context):
        return context.volume is not None

    def draw(self, context):
        _draw_workflow(self.layout, context)


class OBJECT_PT_voxel_optics_plane(bpy.types.Panel):
    bl_label = "Voxel Optics Cutting Plane"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == "EMPTY"

    def draw(self, context):
        plane = context.object.voxel_optics_plane
        self.layout.prop(plane, "is_cutting_plane")
        self.layout.prop(plane, "inverted")


_CLASSES = (VIEW3D_PT_voxel_optics, DATA_PT_voxel_optics, OBJECT_PT_voxel_optics_plane)
_register, _unregister = bpy.utils.register_classes_factory(_CLASSES)


def register():
    _register()


def unregister():
    _unregister()
