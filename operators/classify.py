"""Operators: classify the active volume — transfer-function preset and window, a TF file, editable stops, histogram."""

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from ..adapter.classification import apply_preset, store_transfer_function, sync_stops, tf_from_stops
from ..adapter.volume_object import (
    active_volume,
    grid_path,
    store_histogram,
    transfer_spec_tf,
    values_volume,
)
from ..addon.properties import TF_CHOICE_ITEMS
from ..core import spec as core_spec
from ..core import transfer as core_transfer
from ..nodes import modes
from ..nodes.osl_material import OSLBuildError
from ._base import OnVolume, refusing, unset_from

BUILD_ERRORS = (ValueError, OSError, modes.ModeError, OSLBuildError)


def _report_tf(operator, obj, tf):
    low, high = tf.value_range
    operator.report({"INFO"}, f"{obj.name}: transfer function {tf.name} over {low:.4g} … {high:.4g} {tf.units}")


class VOXEL_OPTICS_OT_apply_preset(OnVolume, bpy.types.Operator):
    """Give the active volume a transfer-function preset, over a value window or the automatic one"""

    bl_idname = "voxel_optics.apply_preset"
    bl_label = "Apply Preset"

    preset: EnumProperty(name="Transfer Function", items=TF_CHOICE_ITEMS, default="AUTOMATIC")
    use_window: BoolProperty(
        name="Window", default=False, description="Map the preset onto Minimum…Maximum (off: automatic)"
    )
    window_min: FloatProperty(name="Minimum")
    window_max: FloatProperty(name="Maximum", default=1.0)

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        unset_from(self, obj.data.voxel_optics_classify, ("preset", "use_window", "window_min", "window_max"))
        window = (self.window_min, self.window_max) if self.use_window else None
        _report_tf(self, obj, apply_preset(context, obj, self.preset, window))
        return {"FINISHED"}


class VOXEL_OPTICS_OT_window_from_data(OnVolume, bpy.types.Operator):
    """Set the window to percentiles of the volume's values and re-apply the preset over it"""

    bl_idname = "voxel_optics.window_from_data"
    bl_label = "Window from Data"

    low_percentile: FloatProperty(name="Low Percentile", default=1.0, min=0.0, max=100.0)
    high_percentile: FloatProperty(name="High Percentile", default=99.5, min=0.0, max=100.0)

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        if not self.low_percentile < self.high_percentile:
            self.report({"ERROR"}, f"Low percentile {self.low_percentile} must be below high {self.high_percentile}")
            return {"CANCELLED"}
        lo, hi = core_transfer.percentile_window(values_volume(obj).data, self.low_percentile, self.high_percentile)
        _report_tf(self, obj, apply_preset(context, obj, obj.data.voxel_optics_classify.preset, (lo, hi)))
        return {"FINISHED"}


class VOXEL_OPTICS_OT_load_transfer_function(OnVolume, bpy.types.Operator):
    """Give the active volume a transfer function from a 3D Slicer, ParaView or LUT file"""

    bl_idname = "voxel_optics.load_transfer_function"
    bl_label = "Load Transfer Function"

    filepath: StringProperty(name="File", subtype="FILE_PATH")
    name: StringProperty(name="Name", description="Preset or colour map in the file (empty: the first)")
    use_window: BoolProperty(name="Window", default=False)
    window_min: FloatProperty(name="Minimum")
    window_max: FloatProperty(name="Maximum", default=1.0)

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        path = bpy.path.abspath(self.filepath)
        window = (self.window_min, self.window_max) if self.use_window else None
        if os.path.splitext(path)[1].lower() not in core_spec.TF_FILE_KINDS:
            raise ValueError(
                f"{path!r}: expected a transfer-function file ending in {', '.join(core_spec.TF_FILE_KINDS)}"
            )
        if self.use_window and self.window_min == self.window_max:
            raise ValueError("the window is empty: give Minimum and Maximum different values")
        tf_spec = core_spec.TransferSpec(file=path, name=self.name or None, window=window)
        tf = transfer_spec_tf(obj, tf_spec)
        store_transfer_function(context, obj, tf)
        classify = obj.data.voxel_optics_classify
        classify.tf_file, classify.tf_file_name = self.filepath, self.name
        classify.preset = "CUSTOM"
        self.report({"INFO"}, f"{obj.name}: transfer function {tf.name} from {os.path.basename(path)}")
        return {"FINISHED"}


class VOXEL_OPTICS_OT_load_stops(OnVolume, bpy.types.Operator):
    """Fill the editable stops from the volume's transfer function (discarding unapplied edits)"""

    bl_idname = "voxel_optics.load_stops"
    bl_label = "Reset Stops"

    def execute(self, context):
        sync_stops(active_volume(context))
        return {"FINISHED"}


class VOXEL_OPTICS_OT_apply_stops(OnVolume, bpy.types.Operator):
    """Make the edited stops the volume's transfer function and rebuild its material"""

    bl_idname = "voxel_optics.apply_stops"
    bl_label = "Apply Stops"

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        store_transfer_function(context, obj, tf_from_stops(obj))
        obj.data.voxel_optics_classify.preset = "CUSTOM"
        return {"FINISHED"}


STOP_KINDS = [("COLOR", "Colour", ""), ("OPACITY", "Opacity", "")]


def _stops(classify, kind):
    if kind == "COLOR":
        return classify.color_stops, "active_color_stop"
    return classify.opacity_stops, "active_opacity_stop"


class _OnStops(OnVolume):
    kind: EnumProperty(name="Kind", items=STOP_KINDS)

    def stops(self, context):
        """(classify settings, the stops of ``kind``, the name of their active index, that index clamped)."""
        classify = active_volume(context).data.voxel_optics_classify
        stops, active_name = _stops(classify, self.kind)
        return classify, stops, active_name, min(max(getattr(classify, active_name), 0), len(stops) - 1)


class VOXEL_OPTICS_OT_add_stop(_OnStops, bpy.types.Operator):
    """Add a stop halfway between the active stop and the next (or after the last)"""

    bl_idname = "voxel_optics.add_stop"
    bl_label = "Add Stop"

    def execute(self, context):
        classify, stops, active_name, i = self.stops(context)
        if not stops:
            stops.add()
            setattr(classify, active_name, 0)
            return {"FINISHED"}
        here = stops[i]
        after = stops[i + 1] if i + 1 < len(stops) else None
        span = (after.value - here.value) if after else max(abs(here.value) * 0.1, 1.0)
        value = here.value + 0.5 * span if after else here.value + span
        new = stops.add()
        new.value = value
        if self.kind == "COLOR":
            new.color = tuple(0.5 * (a + b) for a, b in zip(here.color, after.color)) if after else tuple(here.color)
        else:
            new.alpha = 0.5 * (here.alpha + after.alpha) if after else here.alpha
        stops.move(len(stops) - 1, i + 1)
        setattr(classify, active_name, i + 1)
        return {"FINISHED"}


class VOXEL_OPTICS_OT_remove_stop(_OnStops, bpy.types.Operator):
    """Remove the active stop (one of each kind always stays)"""

    bl_idname = "voxel_optics.remove_stop"
    bl_label = "Remove Stop"

    def execute(self, context):
        classify, stops, active_name, i = self.stops(context)
        if len(stops) <= 1:
            self.report({"ERROR"}, "A transfer function keeps at least one stop of each kind")
            return {"CANCELLED"}
        stops.remove(i)
        setattr(classify, active_name, min(i, len(stops) - 1))
        return {"FINISHED"}


class VOXEL_OPTICS_OT_compute_histogram(OnVolume, bpy.types.Operator):
    """Count the active volume's values for the histogram under its transfer function"""

    bl_idname = "voxel_optics.compute_histogram"
    bl_label = "Compute Histogram"

    def execute(self, context):
        obj = active_volume(context)
        try:
            hist = store_histogram(obj)
        except (OSError, ValueError, RuntimeError) as error:
            self.report({"ERROR"}, f"{obj.name}: cannot read the voxel values of {grid_path(obj)}: {error}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"{obj.name}: {sum(hist['counts'])} voxels in {len(hist['counts'])} bins")
        return {"FINISHED"}


_CLASSES = (
    VOXEL_OPTICS_OT_apply_preset,
    VOXEL_OPTICS_OT_window_from_data,
    VOXEL_OPTICS_OT_load_transfer_function,
    VOXEL_OPTICS_OT_load_stops,
    VOXEL_OPTICS_OT_apply_stops,
    VOXEL_OPTICS_OT_add_stop,
    VOXEL_OPTICS_OT_remove_stop,
    VOXEL_OPTICS_OT_compute_histogram,
)
_register, _unregister = bpy.utils.register_classes_factory(_CLASSES)


def register():
    _register()


def unregister():
    _unregister()
