"""Operator: choose the optical model and renderer for the active Voxel Optics volume (adapter/backends.py applies
them)."""

import json
import os

import bpy
from bpy.app.handlers import persistent
from bpy.props import BoolProperty, EnumProperty, FloatProperty

from ..adapter import labels as label_rows
from ..adapter.backends import ModeRequest, apply_mode, check_volume, follow_series_osl, prepare_inputs
from ..adapter.backends import get as get_backend
from ..adapter.volume_object import active_volume, cutting_planes, voxel_optics_volumes
from ..addon.properties import (
    CLASSIFICATION_ITEMS,
    ENGINE_ITEMS,
    METHOD_ITEMS,
    MODE_ITEMS,
    PHASE_ITEMS,
    QUALITY_ITEMS,
)
from ..core import labels as core_labels
from ..core.cancel import Cancelled
from ..nodes import modes, osl_material
from ._base import InBackground, refusing, unset_from


class VOXEL_OPTICS_OT_set_mode(InBackground, bpy.types.Operator):
    """Set the optical model (and renderer) of the active volume and the render settings it needs (what is not
    given: the volume's Mode panel settings)"""

    bl_idname = "voxel_optics.set_mode"
    bl_label = "Set Mode"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="EMISSION_ABSORPTION")
    engine: EnumProperty(name="Engine", items=ENGINE_ITEMS, default="CYCLES")
    quality: EnumProperty(name="Quality", items=QUALITY_ITEMS, default="STANDARD")
    classification: EnumProperty(name="Classification", items=CLASSIFICATION_ITEMS, default="POST")
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default="AUTO")
    phase: EnumProperty(name="Phase Function", items=PHASE_ITEMS)
    anisotropy: FloatProperty(name="Anisotropy", default=0.0, min=-1.0, max=1.0)
    jitter: BoolProperty(name="Jitter", description="Random start per pixel against wood-grain (OSL)", default=True)
    eevee_shadows: BoolProperty(
        name="EEVEE Volumetric Shadows",
        default=False,
        description="Self-shadowing in EEVEE's lit mode (darkens dense volumes to a rim)",
    )

    in_background: BoolProperty(
        name="In the Background",
        description="Make the grids in a worker thread, the window live, Esc to cancel (set when invoked)",
        default=False,
        options={"HIDDEN", "SKIP_SAVE"},
    )
    background_errors = (modes.ModeError, osl_material.OSLBuildError, OSError, ValueError)

    @classmethod
    def poll(cls, context):
        return active_volume(context) is not None

    def invoke(self, context, event):
        """From the window (Apply Mode): the grids Cycles and EEVEE need are made in the background, Esc cancels."""
        self.in_background = True
        return self.execute(context)

    @refusing(modes.ModeError, osl_material.OSLBuildError, OSError)
    def execute(self, context):
        obj = active_volume(context)
        unset_from(self, obj.data.voxel_optics, ("mode", "engine", "quality", "classification", "method", "jitter"))
        unset_from(self, obj.data.voxel_optics_classify, ("phase", "anisotropy"))
        get_backend(self.engine).check(ModeRequest(self.mode, self.quality, self.classification))
        if label_rows.is_label_map(obj) and self.classification != "POST":
            raise modes.ModeError(
                f"{obj.name} is a label map: classification must be Post (per sample), found "
                f"{self.classification.title()}, which would pass through the labels between two"
            )
        check_volume(obj, self.mode, self.engine, self.classification, self.method)  # (before a worker writes)
        work = prepare_inputs(context, obj, self.mode, self.engine, self.quality, self.classification)
        if work is not None and self.in_background and self.in_window(context):
            self._volume_name = obj.name
            mode = bpy.types.UILayout.enum_item_name(self, "mode", self.mode)
            return self.start_in_background(context, work, f"Applying {mode} to {obj.name}", _undo)
        try:  # the long, cancellable part first, before anything in the scene changes
            prepared = work() if work is not None else None
        except Cancelled as stopped:  # a script's token (core.cancel)
            self.report({"WARNING"}, f"Apply Mode {stopped}: nothing was changed")
            return {"CANCELLED"}
        return self.finish(context, prepared)

    @refusing(modes.ModeError, osl_material.OSLBuildError, OSError)
    def finish(self, context, prepared):
        """Apply the mode (with the grids a worker made, or making them now) and report."""
        obj = active_volume(context)
        if prepared is not None and (obj is None or obj.name != getattr(self, "_volume_name", obj.name)):
            _undo(prepared)
            self.report({"WARNING"}, "Apply Mode: the volume is no longer active; nothing was changed")
            return {"CANCELLED"}
        report = apply_mode(
            context,
            obj,
            self.mode,
            self.engine,
            self.quality,
            self.classification,
            self.phase,
            self.anisotropy,
            self.jitter,
            self.eevee_shadows,
            prepared,
            self.method,
        )
        settings = obj.data.voxel_optics
        settings.mode, settings.engine, settings.quality = self.mode, self.engine, self.quality
        settings.classification, settings.jitter = self.classification, self.jitter
        if "device_note" in report and not osl_material.osl_supported(context.scene)[0]:
            self.report({"WARNING"}, report["device_note"])
        if "eevee_note" in report:
            self.report({"WARNING"}, report["eevee_note"])
        if label_rows.is_label_map(obj) and self.engine in ("CYCLES", "EEVEE"):
            engine = bpy.types.UILayout.enum_item_name(self, "engine", self.engine)
            if label_rows.indicator_labels(obj) is None:
                report["labels_note"] = (
                    f"{obj.name} draws more than {core_labels.MAX_INDICATOR_LABELS} labels: {engine} reads their "
                    "values through the table and interpolates between voxels, so where two labels meet it can show "
                    "the colour of a label whose value lies between theirs; hide labels, or use the Voxel Optics "
                    "engine or the OSL ray-marcher, which sample the nearest voxel"
                )
                self.report({"WARNING"}, report["labels_note"])
            else:
                report["labels"] = (
                    f"{engine} draws the labels from indicator grids (labels that touch in different grids, each "
                    "label's boundary where its indicator is ½)"
                )
        context.scene["voxel_optics_mode_report"] = json.dumps(report, default=str)  # every detail, for scripts
        print("Voxel Optics: set_mode", json.dumps(report, default=str))  # and the console
        self.report({"INFO"}, self.summary(report))
        return {"FINISHED"}

    def summary(self, report):
        """The line a person reads: mode, engine, quality and the transfer function (details: the console)."""

        def label(name):
            return bpy.types.UILayout.enum_item_name(self, name, getattr(self, name))

        return (
            f"{label('mode')} with {label('engine')}, {label('quality')} quality; transfer function "
            f"{report.get('transfer_function', '?')} (details in the system console)"
        )


def _undo(prepared):
    """Take back the prepared grids' file a cancelled Apply Mode wrote (one it found cached stays)."""
    _, path, wrote = prepared
    if wrote and os.path.exists(path):
        os.remove(path)


@persistent
def follow_cutting_planes(scene, depsgraph=None):
    """Keep OSL plane inputs in step with their Empties (node-based modes follow them by themselves)."""
    updates = getattr(depsgraph, "updates", None)
    if updates is not None and not any(isinstance(u.id, bpy.types.Object) and u.is_updated_transform for u in updates):
        return
    planes = cutting_planes(scene)
    for obj in voxel_optics_volumes(scene):
        if bpy.data.materials.get(osl_material.material_name(obj.name)) is not None:
            osl_material.update_osl_planes(obj.name, planes)


@persistent
def follow_series(scene, depsgraph=None):
    """OSL's time series follow the frame (adapter.backends.follow_series_osl); before the frame renders."""
    follow_series_osl(scene)


_register, _unregister = bpy.utils.register_classes_factory((VOXEL_OPTICS_OT_set_mode,))


def register():
    _register()
    bpy.app.handlers.depsgraph_update_post.append(follow_cutting_planes)
    bpy.app.handlers.frame_change_post.append(follow_cutting_planes)
    bpy.app.handlers.frame_change_pre.append(follow_series)


def unregister():
    bpy.app.handlers.frame_change_pre.remove(follow_series)
    bpy.app.handlers.frame_change_post.remove(follow_cutting_planes)
    bpy.app.handlers.depsgraph_update_post.remove(follow_cutting_planes)
    _unregister()
