"""Operators of render specs: load a spec into the scene, save the scene as a spec, render a spec file, render the
scene as the panels set it. adapter/render_job.py does the work, the same code as `blender -c voxel_optics render`.
"""

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..adapter.render_job import (
    SPEC_ERRORS,
    build_scene,
    prepare_render,
    render_scene,
    render_spec_file,
    spec_from_scene,
)
from ..adapter.volume_object import active_volume, voxel_optics_volumes
from ..core import spec as core_spec
from ._base import finished, refusing


class _SpecFile:
    """A render spec file chooser (JSON)."""

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})


class VOXEL_OPTICS_OT_load_spec(_SpecFile, bpy.types.Operator, ImportHelper):
    """Build the scene a render spec (JSON) describes: volume, transfer function, mode, camera, cuts, lights, job"""

    bl_idname = "voxel_optics.load_spec"
    bl_label = "Load Spec"
    bl_options = {"REGISTER", "UNDO"}

    replace: BoolProperty(
        name="Replace",
        default=True,
        description="Remove the Voxel Optics volumes, planes and lights already in the scene",
    )

    @refusing(*SPEC_ERRORS)
    def execute(self, context):
        spec = core_spec.RenderSpec.load(bpy.path.abspath(self.filepath))
        build_scene(context, spec, with_histogram=True, replace=self.replace)
        prepare_render(context, active_volume(context), spec)
        return finished(self, f"Loaded {spec.source}")


class VOXEL_OPTICS_OT_save_spec(_SpecFile, bpy.types.Operator, ExportHelper):
    """Save the UI state (active volume, classification, mode, camera, cuts, render job) as a render spec (JSON)"""

    bl_idname = "voxel_optics.save_spec"
    bl_label = "Save Spec"
    bl_options = {"REGISTER"}

    @refusing(*SPEC_ERRORS)
    def execute(self, context):
        path = os.path.abspath(bpy.path.abspath(self.filepath))
        saved = spec_from_scene(context, os.path.dirname(path)).save(path)
        context.scene.voxel_optics.spec_path = saved.source
        return finished(self, f"Saved {saved.source}")


class VOXEL_OPTICS_OT_render_spec(_SpecFile, bpy.types.Operator, ImportHelper):
    """Render a spec file exactly as `blender -b -c voxel_optics render` does: build its scene, render, report"""

    bl_idname = "voxel_optics.render_spec"
    bl_label = "Render Spec"
    bl_options = {"REGISTER"}

    output: StringProperty(name="Output", subtype="FILE_PATH", description="Replaces the spec's output path")
    clear_scene: BoolProperty(
        name="Empty the Scene", default=False, description="Remove every object first (the batch command does)"
    )

    @refusing(*SPEC_ERRORS)
    def execute(self, context):
        reports = render_spec_file(
            context,
            bpy.path.abspath(self.filepath),
            bpy.path.abspath(self.output) if self.output else None,
            self.clear_scene,
        )
        self.report({"INFO"}, f"Rendered {len(reports)} frame(s) → {reports[-1]['image']}")
        return {"FINISHED"}


class VOXEL_OPTICS_OT_render(bpy.types.Operator):
    """Render the scene as the Voxel Optics panels set it (still or animation), with overlays and reports"""

    bl_idname = "voxel_optics.render"
    bl_label = "Render"
    bl_options = {"REGISTER"}

    quality: EnumProperty(
        name="Quality",
        items=[
            ("AS_SET", "As Set", "The volume's quality and the panel's sample count"),
            ("DRAFT", "Draft", "A quick look: nodes.modes.QUALITY['DRAFT']"),
            ("STANDARD", "Standard", "nodes.modes.QUALITY['STANDARD']"),
            ("FINAL", "Final", "Slow, low error: nodes.modes.QUALITY['FINAL']"),
        ],
        default="AS_SET",
    )

    @classmethod
    def poll(cls, context):
        return bool(voxel_optics_volumes(context.scene))

    @refusing(*SPEC_ERRORS)
    def execute(self, context):
        reports = render_scene(context, quality=None if self.quality == "AS_SET" else self.quality)
        path = reports[-1]["image"]
        if not bpy.data.filepath and context.scene.voxel_optics.output_path.startswith("//"):
            self.report(
                {"WARNING"},
                f"The .blend is not saved, so '//' is Blender's session temp folder: the render is {path}, removed "
                "when Blender quits (save the .blend, or set an absolute Output, to keep it)",
            )
        self.report({"INFO"}, f"Rendered {len(reports)} frame(s) → {path}")
        if not bpy.app.background:
            try:
                show_image(context, path)
            except (RuntimeError, OSError) as error:  # shown or not, the render is written and reported
                self.report({"WARNING"}, f"Could not show {path} in the render view: {error}")
        return {"FINISHED"}


def show_image(context, path):
    """Show the written image (overlays included) in Blender's render view, as F12 shows its result."""
    image = bpy.data.images.load(path, check_existing=True)
    image.reload()
    bpy.ops.render.view_show("INVOKE_DEFAULT")
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "IMAGE_EDITOR" and area.spaces.active.image is not None:
                if area.spaces.active.image.type == "RENDER_RESULT":
                    area.spaces.active.image = image


_CLASSES = (VOXEL_OPTICS_OT_load_spec, VOXEL_OPTICS_OT_save_spec, VOXEL_OPTICS_OT_render_spec, VOXEL_OPTICS_OT_render)
_register, _unregister = bpy.utils.register_classes_factory(_CLASSES)


def register():
    _register()


def unregister():
    _unregister()
