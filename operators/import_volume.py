"""Operator: import a volume file (any format core.io reads) as a Blender Volume object with a default transfer
function."""

import functools
import os

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    StringProperty,
)
from bpy_extras.io_utils import ImportHelper

from ..adapter import ome_zarr
from ..adapter.importing import IMPORT_ERRORS, UNIT_ITEMS, ImportOptions, import_file, read_and_convert
from ..adapter.paths import cache_dir
from ..adapter.staging import frame_camera
from ..adapter.volume_object import overlapping_volumes, voxel_optics_volumes
from ..core import io as core_io
from ..core.cancel import Cancelled
from ..core.channels import MAX_CHANNELS
from ._base import InBackground


class VOXEL_OPTICS_OT_import_volume(InBackground, bpy.types.Operator, ImportHelper):
    """Import a CT, MRI, microscopy, cryo-EM or simulation volume as a Volume object"""

    bl_idname = "voxel_optics.import_volume"
    bl_label = "Import Volume"
    bl_options = {"REGISTER", "UNDO", "PRESET"}
    background_errors = IMPORT_ERRORS

    filter_glob: StringProperty(
        default="*.nii;*.nii.gz;*.nrrd;*.nhdr;*.dcm;*.tif;*.tiff;*.raw;*.npy;*.npz;*.mrc;*.map;*.ccp4;*.dx;*.dx.gz;*.vdb;zarr.json;.zattrs;.zgroup",
        options={"HIDDEN"},
    )
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    files: CollectionProperty(
        type=bpy.types.OperatorFileListElement,
        options={"HIDDEN", "SKIP_SAVE"},
        description="Several files selected: the frames of a time series, one file per frame",
    )
    unit_scale: EnumProperty(name="Scale", items=UNIT_ITEMS, default="AUTO")
    scene_units_per_mm: FloatProperty(name="Scene Units per mm", default=0.001, min=1e-9, precision=6)
    max_voxels: IntProperty(
        name="Maximum Voxels", description="Downsample until at most this many voxels (0: all)", default=0, min=0
    )
    downsample: IntProperty(name="Downsample", description="Integer block-mean factor", default=1, min=1, max=16)
    use_crop: BoolProperty(name="Crop", default=False)
    crop_min: IntVectorProperty(name="Crop Start", size=3, default=(0, 0, 0), min=0)
    crop_max: IntVectorProperty(
        name="Crop End", size=3, default=(0, 0, 0), min=0, description="Exclusive end index per axis (0: to the end)"
    )
    raw_shape: IntVectorProperty(name="Raw Shape", size=3, default=(0, 0, 0), min=0)
    raw_dtype: EnumProperty(
        name="Raw Type",
        items=[(t, t, "") for t in ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")],
        default="uint8",
    )
    raw_byte_order: EnumProperty(name="Byte Order", items=[("LITTLE", "Little Endian", ""), ("BIG", "Big Endian", "")])
    raw_offset: IntProperty(name="Header Bytes", default=0, min=0)
    raw_spacing: FloatVectorProperty(name="Raw Spacing (mm)", size=3, default=(1.0, 1.0, 1.0), min=1e-9)
    series_uid: StringProperty(name="DICOM Series UID", description="Empty: the largest series")
    in_background: BoolProperty(
        name="In the Background",
        description="Read and convert in a worker thread, the window live, Esc to cancel (set when invoked)",
        default=False,
        options={"HIDDEN", "SKIP_SAVE"},
    )
    prune_tolerance: FloatProperty(
        name="Prune Tolerance",
        default=0.0,
        min=0.0,
        description="Voxels within this of the outside value become inactive (data units)",
    )
    labels: EnumProperty(
        name="Label Map",
        items=[
            (
                "AUTO",
                "Automatic",
                "A label map when the file says so (NIfTI intent, Slicer segmentation), or an "
                "integer volume named *label*, *seg* or *mask* with few distinct values",
            ),
            ("LABELS", "Label Map", "A segmentation: each whole-number value a region, drawn in its own colour"),
            ("INTENSITY", "Intensity", "Values of a measurement, classified by a transfer function"),
        ],
        default="AUTO",
    )
    label_table: StringProperty(
        name="Label Colours",
        subtype="FILE_PATH",
        description="A 3D Slicer colour table (.ctbl, .txt) or an ITK-SNAP label file naming and colouring the labels "
        "(empty: distinct colours)",
    )

    channel: IntProperty(
        name="Channel",
        description="A file with channels (TIFF, OME-TIFF): −1 imports every channel as one multichannel volume, "
        "N channel N alone",
        default=-1,
        min=-1,
        max=MAX_CHANNELS - 1,
    )
    level: IntProperty(
        name="Pyramid Level",
        description="An OME-Zarr's resolution level: −1 the level the camera needs (at most Max Voxels, else 128 M "
        "voxels), N level N (0 the finest). Crop indices are level 0's voxels",
        default=-1,
        min=-1,
        max=32,
    )
    timepoint: IntProperty(
        name="Time Point",
        description="An OME-Zarr with a time axis: −1 every time point as a time series (time point 0 when it has "
        "channels too), N time point N",
        default=-1,
        min=-1,
    )
    fourth_axis: EnumProperty(
        name="4th Axis",
        items=[
            ("TIME", "Time", "A 4D NIfTI is a time series: one frame per index of its 4th axis"),
            ("CHANNELS", "Channels", "A 4D NIfTI's 4th axis holds channels: one multichannel volume"),
        ],
        default="TIME",
    )

    def draw(self, context):
        """Only the options that apply: raw layout for raw files, the series for DICOM, the custom scale when Custom
        (the dialog once listed every raw and DICOM option for a .nii, with their labels cut off)."""
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        kind = _file_kind(bpy.path.abspath(self.filepath))
        col = layout.column()
        col.prop(self, "unit_scale")
        if self.unit_scale == "CUSTOM":
            col.prop(self, "scene_units_per_mm", text="Units per mm")
        col = layout.column(heading="Size")
        col.prop(self, "max_voxels", text="Max Voxels")
        col.prop(self, "downsample")
        col.prop(self, "use_crop")
        if self.use_crop:
            col.prop(self, "crop_min", text="Start")
            col.prop(self, "crop_max", text="End")
        if kind in ("raw", "unknown"):
            col = layout.column(heading="Raw Layout")
            col.prop(self, "raw_shape", text="Shape")
            col.prop(self, "raw_dtype", text="Type")
            col.prop(self, "raw_byte_order", text="Byte Order")
            col.prop(self, "raw_offset", text="Header Bytes")
            col.prop(self, "raw_spacing", text="Spacing (mm)")
        if kind == "dicom":
            layout.prop(self, "series_uid", text="Series UID")
        if kind == "tiff":
            layout.prop(self, "channel")
        if kind == "ome_zarr":
            col = layout.column(heading="OME-Zarr")
            col.prop(self, "level", text="Level")
            col.prop(self, "channel")
            col.prop(self, "timepoint")
        if kind == "nifti":
            layout.prop(self, "fourth_axis")
        layout.prop(self, "prune_tolerance")
        col = layout.column(heading="Labels")
        col.prop(self, "labels", text="Kind")
        if self.labels != "INTENSITY":
            col.prop(self, "label_table", text="Colours")

    def invoke(self, context, event):
        """From the window: the file browser (unless a file is given: drag and drop, a script's INVOKE_DEFAULT),
        then the import in the background, Esc to cancel."""
        self.in_background = True
        given = bpy.path.abspath(self.filepath) if self.properties.is_property_set("filepath") else ""
        if given and (os.path.exists(given) or core_io.series.is_series(given)):  # (a series: its pattern)
            return self.execute(context)
        return ImportHelper.invoke(self, context, event)

    def import_options(self):
        """The operator's settings, its file paths made absolute (Blender's // paths)."""
        options = ImportOptions.of_operator(self)
        options.label_table = bpy.path.abspath(self.label_table) if self.label_table else ""
        return options

    def source_path(self):
        """The file to import, or with several selected the pattern of their time series (core.io.series; a
        VolumeReadError when the selection is not every frame of one)."""
        names = [f.name for f in self.files if f.name]
        if len(names) > 1:
            folder = bpy.path.abspath(self.directory) or os.path.dirname(bpy.path.abspath(self.filepath))
            return core_io.series.pattern_of([os.path.join(folder, name) for name in names])
        return bpy.path.abspath(self.filepath)

    def _match_camera(self, context, obj):
        """Read the level the scene camera needs (the import read the finest within the budget); a warning, the
        volume kept as read, when it cannot."""
        try:
            ome_zarr.match_camera(context, obj)
        except (ValueError, *IMPORT_ERRORS) as error:
            self.report({"WARNING"}, f"{obj.name}: kept the level read ({error})")

    def execute(self, context):
        try:
            path = self.source_path()
        except IMPORT_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        options = self.import_options()
        if self.in_background and self.in_window(context):
            cache = cache_dir(context)
            work = functools.partial(read_and_convert, path, options, cache)
            title = f"Importing {os.path.basename(path)}"
            return self.start_in_background(context, work, title, undo=_remove_written)
        try:
            converted = read_and_convert(path, options, cache_dir(context))
        except IMPORT_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        except Cancelled as stopped:  # a script's token (core.cancel), or the batch command's SIGTERM
            self.report({"WARNING"}, f"Import of {os.path.basename(path)} {stopped}: nothing was changed")
            return {"CANCELLED"}
        return self.finish(context, converted)

    def finish(self, context, converted):
        """The main thread's part: the Volume object from what was read and written, framed; the reports."""
        path = self.source_path()
        try:
            obj, report, volume = import_file(context, path, self.import_options(), converted)
            if voxel_optics_volumes(context.scene) == [obj]:  # the first volume: F12 shows it, framed
                frame_camera(context.scene, obj)
            _frame_view(context)
            if ome_zarr.is_pyramid_volume(obj):  # an OME-Zarr: the pyramid level this camera needs
                self._match_camera(context, obj)
        except IMPORT_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        for warning in volume.metadata.get("warnings", []):  # NaN or infinite voxels, a spacing the file lacks
            self.report({"WARNING"}, f"{os.path.basename(path)}: {warning}")
        overlapping = overlapping_volumes(context.scene, obj)
        if overlapping:  # placed where its file says: co-registered scans share their space
            self.report(
                {"INFO"},
                f"{obj.name} is placed where its file says and overlaps {', '.join(o.name for o in overlapping)} "
                "(co-registered scans share their space); to see it beside them, move it (G, or the Object "
                "properties' Location)",
            )
        others = volume.metadata.get("other_series") or []
        if others:
            chosen = "the one asked for" if self.series_uid else "the largest"
            self.report(
                {"WARNING"},
                f"{os.path.basename(path)} holds {len(others) + 1} DICOM series; imported "
                f"{chosen} ({volume.shape}); others: "
                + ", ".join(f"{o['series_uid']} ({o['images']} images, {o['description']!r})" for o in others),
            )
        held = ome_zarr.loaded(obj)
        if held is not None:
            self.report({"INFO"}, f"{obj.name}: " + "; ".join(ome_zarr.describe(obj)))
        classify = obj.data.voxel_optics_classify
        chose = f"; transfer function {classify.automatic_choice} ({classify.automatic_rule})"
        chose = chose if classify.preset == "AUTOMATIC" and classify.automatic_rule else ""
        self.report({"INFO"}, f"Imported {obj.name}: {volume.shape} voxels of {volume.data.dtype}{chose}")
        return {"FINISHED"}


def _remove_written(converted):
    """Take back what read_and_convert wrote (the cache files it made; files it found cached stay)."""
    for path in converted[2][1]:
        if os.path.exists(path):
            os.remove(path)


_KINDS = {}  # (path, size, mtime) → kind: the dialog redraws often, the file is read once


def _file_kind(path):
    """'raw', 'dicom', another format's name, or 'unknown' (nothing selected yet, or a file no reader detects)."""
    try:
        stat = os.stat(path)
    except OSError:
        return "unknown"
    key = (path, stat.st_size, stat.st_mtime)
    if key not in _KINDS:
        try:
            _KINDS[key] = core_io.detect(path)
        except (core_io.VolumeReadError, ValueError, OSError):
            _KINDS[key] = "unknown"
    return _KINDS[key]


def _frame_view(context):
    """Frame the selection in every 3D View (nothing to do in background mode)."""
    if bpy.app.background or context.window is None:
        return
    for area in context.window.screen.areas:
        if area.type == "VIEW_3D":
            region = next((r for r in area.regions if r.type == "WINDOW"), None)
            with context.temp_override(area=area, region=region):
                bpy.ops.view3d.view_selected()


def menu_import(self, context):
    self.layout.operator(VOXEL_OPTICS_OT_import_volume.bl_idname, text="Volume (Voxel Optics)")


_register, _unregister = bpy.utils.register_classes_factory((VOXEL_OPTICS_OT_import_volume,))


def register():
    _register()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    _unregister()
