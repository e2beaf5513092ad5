"""A RenderSpec and the scene: build the scene a spec describes, render its frames with overlays and reports, and
read the UI state back as a spec: one code path for the batch command and the UI's operators (operators/render.py).

build_scene(context, spec)          the scene a spec describes (import, TF, cuts, camera, mode, lights, …)
prepare_render(context, obj, spec)  render settings a spec fixes (mode settings, baseline, output format)
render_frames(context, spec, obj)   each frame → image (+ legend, scale bar) + a JSON report beside it
render_spec_file(context, path)     all three, for `blender -c voxel_optics render` and voxel_optics.render_spec
spec_from_scene(context)            the UI state as a RenderSpec (voxel_optics.save_spec, voxel_optics.render)
"""

import dataclasses
import json
import math
import os
import resource
import sys
import tempfile
import time

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core import atomic, cancel
from ..core import io as core_io
from ..core import modes as core_modes
from ..core import spec as core_spec
from ..core.spec import SpecError, apply_overrides, frame_done, report_path
from ..nodes import modes
from ..nodes.osl_material import OSLBuildError
from . import channels as channel_rows
from . import grid_files, grid_rebuild, importing, labelled, ome_zarr, staging
from . import labels as label_rows
from . import overlays as overlay_drawing
from . import transfer2d as two_d
from .backends import apply_mode
from .classification import store_transfer_function
from .paths import cache_dir
from .scene_camera import core_camera
from .volume_object import (
    active_volume,
    cutting_planes,
    grid_facts,
    grid_path,
    index_to_world,
    store_histogram,
    transfer_function,
    values_volume,
    voxel_optics_volumes,
)

REPORT_FORMAT = "voxel_optics.RenderReport/1"


CYCLES_BASELINE = {
    "shading_system": False,
    "use_adaptive_sampling": False,
    "seed": 0,
    "use_animated_seed": False,
    "sample_offset": 0,
    "pixel_filter_type": "BLACKMAN_HARRIS",
    "filter_width": 1.5,
    "sample_clamp_direct": 0.0,
    "sample_clamp_indirect": 10.0,
    "transparent_max_bounces": 8,
    "time_limit": 0.0,
    "volume_max_steps": 1024,
    "use_light_tree": True,
    "light_sampling_threshold": 0.01,
    "film_exposure": 1.0,
    "scrambling_distance": 1.0,
    "use_auto_scrambling_distance": False,
    "blur_glossy": 1.0,
    "caustics_reflective": True,
    "caustics_refractive": True,
    "min_light_bounces": 0,
    "min_transparent_bounces": 0,
    "use_layer_samples": "USE",
}


RENDER_BASELINE = {
    "resolution_percentage": 100,
    "pixel_aspect_x": 1.0,
    "pixel_aspect_y": 1.0,
    "use_border": False,
    "use_motion_blur": False,
    "dither_intensity": 0.0,
    "use_multiview": False,
    "use_file_extension": True,
}


class RenderError(RuntimeError):
    """A render that could not be done: the message says what failed and what to do."""


SPEC_ERRORS = (SpecError, RenderError, ValueError, OSError)
"""What a bad spec, file or scene raises: reported to the user, the scene left as it was."""


def _set(owner, values):
    for name, value in values.items():
        if hasattr(owner, name):
            setattr(owner, name, value)


def remove_voxel_optics_objects(scene):
    """Remove what a spec builds: Voxel Optics volumes, cutting planes and crop boxes, and rig lights (the camera is
    reused)."""
    for name in [ob.name for ob in scene.objects]:
        ob = bpy.data.objects.get(name)
        if ob is None:  # already gone with its parent
            continue
        if ob.type == "VOLUME" and ob.data.voxel_optics.is_voxel_optics:
            data = ob.data
            for child in ob.children_recursive:  # the OSL ray-marcher's box
                bpy.data.objects.remove(child)
            bpy.data.objects.remove(ob)
            if data.users == 0:  # the next import then gets the same datablock name (Cycles hashes names)
                bpy.data.volumes.remove(data)
        elif ob.type == "EMPTY" and ob.voxel_optics_plane.is_cutting_plane:
            bpy.data.objects.remove(ob)
    staging.remove_light_rig(scene)


def empty_scene(scene):
    """Remove every object of the scene (a batch render starts from nothing, whatever the startup file holds)."""
    for ob in list(scene.objects):
        bpy.data.objects.remove(ob)


def _import(context, spec):
    """The spec's input as a Volume object (adapter.importing, the Import and Add Sample operators' path), played as
    its input.time_series says (a SpecError, nothing made and no file left, when the input is no time series)."""
    sample = spec.input.sample
    try:
        if sample is not None:
            if spec.input.time_series is not None:
                raise _not_a_series(spec, "a sample volume")
            return importing.add_sample(context, *sample)
        options = importing.ImportOptions.of_spec(spec.input)
        options.label_table = spec.resolve(options.label_table) if options.label_table else ""
        path, converted = spec.input_path(), None
        if spec.input.time_series is not None and not core_io.series.is_series(path):  # a 4D file, or not?
            converted = importing.read_and_convert(path, options, cache_dir(context))
            volume, _, (_, written, _) = converted
            if volume.data.ndim != 4:
                for file in written:
                    os.remove(file)
                raise _not_a_series(spec, f"one 3D volume {volume.shape}")
        obj, _, volume = importing.import_file(context, path, options, converted)
        for warning in volume.metadata.get("warnings", []):
            _say(f"warning: {spec.input.path}: {warning}")
    except SpecError:
        raise
    except importing.IMPORT_ERRORS as error:
        raise SpecError(
            "input.path",
            "a volume Voxel Optics can import",
            found_text=f"{spec.input.path!r}: {error}",
            source=spec.source,
        ) from None
    series = spec.input.time_series
    if series is not None:
        data = obj.data
        data.frame_start, data.frame_offset, data.sequence_mode = series["start"], series["offset"], series["mode"]
    return obj


def _colour_by_labels(context, spec, obj):
    """The spec's label_colours: its label map imported beside the input with the input's scale, crop and
    downsampling (so that it lies on the same voxels), hidden, its ``hidden`` labels hidden, colouring the input
    (adapter.labelled); a SpecError naming the field when it cannot."""
    wanted = spec.label_colours
    options = importing.ImportOptions.of_spec(spec.input)
    options.labels, options.channel = "LABELS", -1
    options.label_table = spec.resolve(wanted.label_table) if wanted.label_table else ""
    path = spec.resolve(wanted.path)
    try:
        label_obj, _, _ = importing.import_file(context, path, options)
    except importing.IMPORT_ERRORS as error:
        raise SpecError(
            "label_colours.path",
            "a label map Voxel Optics can import",
            found_text=f"{wanted.path!r}: {error}",
            source=spec.source,
        ) from None
    table = label_rows.table(label_obj)
    for value in wanted.hidden:
        if value not in table:
            raise SpecError(
                "label_colours.hidden",
                f"label values of {wanted.path!r} ({', '.join(str(v) for v in table.values()[:12])}…)",
                value,
                spec.source,
            )
        table = table.with_label(dataclasses.replace(table[value], visible=False))
    label_rows.store_table(label_obj, table)
    try:
        labelled.store(obj, label_obj, wanted.strength, wanted.unlabelled)
    except labelled.LabelColourError as error:
        raise SpecError(
            "label_colours.path", "a label map on the input's voxels", found_text=str(error), source=spec.source
        ) from None
    labelled.adopt(obj, label_obj)
    context.view_layer.objects.active = obj


def _series_report(obj, frame):
    """A time series: its frame count, sequence settings and the file the scene's ``frame`` shows (None: no file,
    as Clip shows nothing past its ends); None for a single volume."""
    data = obj.data
    if not data.is_sequence:
        return None
    return {
        "frames": data.frame_duration,
        "start": data.frame_start,
        "offset": data.frame_offset,
        "mode": data.sequence_mode,
        "file": grid_files.frame_values_path(obj, frame),
    }


def _not_a_series(spec, found):
    return SpecError(
        "input.time_series",
        "a time series input (a 4D file, or a pattern of one file per frame)",
        found_text=f"{spec.input.path!r}, {found}",
        source=spec.source,
    )


def _add_planes(context, spec, obj):
    planes = []
    world = index_to_world(obj)
    shape = grid_facts(obj)["shape"]
    for index, plane_spec in enumerate(spec.cutting_planes):
        point, normal = plane_spec.scene_point_normal(world, shape)
        empty = staging.add_cutting_plane(context, "PLANE", plane_spec.inverted)
        rotation = Vector((0.0, 0.0, 1.0)).rotation_difference(Vector(normal)).to_matrix().to_4x4()
        empty.matrix_world = Matrix.Translation(Vector(point)) @ rotation
        empty.name = f"VO Cutting Plane {index}"
        planes.append(empty)
    return planes


def _add_boxes(context, spec, obj):
    """The spec's crop boxes as the Empties Cut › Crop Box makes, placed, turned and sized as the spec says."""
    boxes = []
    world = index_to_world(obj)
    shape = grid_facts(obj)["shape"]
    for index, box_spec in enumerate(spec.crop_boxes):
        center, rotation, half = box_spec.scene_box(world, shape, f"crop_boxes[{index}]", spec.source)
        empty = staging.add_cutting_plane(context, "BOX")
        empty.rotation_mode = "XYZ"
        empty.location, empty.rotation_euler, empty.scale = Vector(center), rotation, Vector(half)
        empty.name = f"VO Crop Box {index}"
        boxes.append(empty)
    return boxes


def build_scene(context, spec, with_histogram=False, replace=True):
    """Build the scene ``spec`` describes in ``context.scene``; returns the volume object. The mode (its
    material and render settings) is applied by :func:`prepare_render`, once everything it depends on is there:
    the planes (the material masks by them) and the camera (EEVEE's volume range comes from it).

    ``replace`` first removes the Voxel Optics volumes, planes and lights a previous spec made (other
    objects stay and render too). On failure, the objects made so far are removed again.
    """
    spec.check_files()
    tf_spec = spec.transfer_function
    tf = None if tf_spec.needs_data() else _transfer_function(spec)  # a bad TF file fails before the import
    scene = context.scene
    if replace:
        remove_voxel_optics_objects(scene)
    before = set(scene.objects)
    try:
        return _build(context, spec, tf, with_histogram)
    except BaseException:
        for name in [ob.name for ob in scene.objects if ob not in before]:  # no half-built scene is left behind
            if name in bpy.data.objects:
                bpy.data.objects.remove(bpy.data.objects[name])
        raise


def _transfer_function(spec, data=None):
    try:
        return spec.transfer_function.transfer_function(spec.base_dir, data, spec.source)
    except SpecError:
        raise
    except ValueError as error:
        raise SpecError(
            "transfer_function", "a transfer function that can be built", found_text=str(error), source=spec.source
        ) from None


def _build(context, spec, tf, with_histogram):
    scene, tf_spec = context.scene, spec.transfer_function
    obj = _import(context, spec)
    context.view_layer.objects.active = obj
    data = values_volume(obj).data if (with_histogram or tf is None) else None
    if tf is None:
        tf = _transfer_function(spec, data)
    classify = obj.data.voxel_optics_classify
    classify.phase, classify.anisotropy = spec.phase, spec.anisotropy
    if channel_rows.is_multichannel(obj):  # its channels (the spec's, else the import's), not one TF
        if spec.channels is not None:
            values = channel_rows.values(obj, grid_path(obj))
            chs = spec.channels.channels_for(values, channel_rows.channels(obj).names, spec.source)
            channel_rows.store(obj, chs)
        obj.data.voxel_optics.opacity_scale = tf_spec.opacity_scale
        data = None  # (its histogram is the first channel's, stored at import)
    elif spec.channels is not None:
        raise SpecError(
            "channels",
            "an input with a channel axis (a multichannel volume)",
            source=spec.source,
            found_text="a volume of one field",
        )
    else:
        store_transfer_function(context, obj, tf, opacity_scale=tf_spec.opacity_scale, rebuild=False)
        if tf_spec.boundaries is not None:  # a 2D function over the 1D one's colours (adapter.transfer2d)
            b, volume = tf_spec.boundaries, values_volume(obj)
            try:
                two_d.store_boundaries(
                    obj,
                    tf,
                    volume.data,
                    volume.spacing,
                    b["iso_values"],
                    b["opacity"],
                    b["thickness"],
                    b.get("gradient_max") or 0.0,
                )
            except ValueError as error:
                raise SpecError(
                    "transfer_function.boundaries",
                    "boundaries of the volume's values",
                    found_text=str(error),
                    source=spec.source,
                ) from None
        classify.preset = tf_spec.preset if tf_spec.preset is not None else "CUSTOM"  # (a file or inline points)
        classify.use_window = tf_spec.window is not None and tf_spec.window[0] != "percentile"
        classify.window_min, classify.window_max = tf.value_range
        if tf_spec.file is not None:
            classify.tf_file, classify.tf_file_name = spec.resolve(tf_spec.file), tf_spec.name or ""
    if with_histogram and data is not None:
        store_histogram(obj, data)
    if spec.label_colours is not None:
        _colour_by_labels(context, spec, obj)
    planes = _add_planes(context, spec, obj)
    _add_boxes(context, spec, obj)
    _set(scene.render, RENDER_BASELINE)  # the frame the camera is fitted to (prepare_render sets it again)
    scene.render.resolution_x, scene.render.resolution_y = spec.resolution
    camera = staging.place_camera(scene, obj, spec.camera)
    settings = obj.data.voxel_optics
    settings.mode, settings.engine, settings.quality = spec.mode, spec.engine, spec.quality
    settings.classification, settings.method = spec.classification, spec.method
    if ome_zarr.is_pyramid_volume(obj):  # the level this camera needs, the chunks these planes leave (not a sweep's)
        try:
            ome_zarr.match_camera(context, obj, use_planes=spec.animation.kind != "SWEEP", rebuild=False)
        except ValueError as error:
            raise SpecError(
                "input.level", "a pyramid level the camera can choose", found_text=str(error), source=spec.source
            ) from None
    context.view_layer.objects.active = obj
    staging.build_light_rig(scene, obj, spec.light_rig, camera)
    animation = spec.animation
    if animation.kind == "TURNTABLE":
        staging.keyframe_turntable(scene, camera, obj, animation.frames, animation.degrees)
    elif animation.kind == "SWEEP":
        staging.keyframe_sweep(scene, planes[animation.plane], obj, animation.frames, animation.start, animation.end)
    elif animation.kind == "FRAMES":
        scene.frame_start, scene.frame_end = animation.first, animation.last
    else:
        scene.frame_set(animation.frame)
    _record_scene_settings(scene, spec, camera, planes)
    return obj


def _record_scene_settings(scene, spec, camera, planes):
    """Show the spec in the UI's Render panel (so that Save Spec writes the same spec back)."""
    s = scene.voxel_optics
    s.output_path = spec.resolve(spec.output)
    s.samples = spec.samples or 0
    cam = spec.camera
    s.camera_type, s.camera_lens = cam.type, cam.lens_mm
    if cam.kind == "ORBIT":  # the scene is at the first frame: a turntable's camera at its base pose
        s.camera_azimuth, s.camera_elevation, s.camera_distance_factor = (
            cam.azimuth_deg,
            cam.elevation_deg,
            cam.distance_factor,
        )
        s.camera_orbit_json = staging.camera_matrix_json(camera)
    else:
        s.camera_orbit_json = ""
    s.light_rig = spec.light_rig
    s.transparent = spec.transparent
    s.use_background_color = spec.background_color is not None
    if spec.background_color is not None:
        s.background_color = spec.background_color
    o = spec.overlays
    s.legend, s.legend_labels, s.legend_position = o.legend, o.legend_labels, o.legend_position
    s.legend_units = o.legend_units or ""
    s.scale_bar, s.scale_bar_length_mm, s.scale_bar_position = (
        o.scale_bar,
        o.scale_bar_length_mm or 0.0,
        o.scale_bar_position,
    )
    s.font_path = spec.resolve(o.font) if o.font else ""
    a = spec.animation
    s.animation = a.kind
    if a.kind == "TURNTABLE":
        s.turntable_frames, s.turntable_degrees = a.frames, a.degrees
    elif a.kind == "SWEEP":
        s.sweep_frames, s.sweep_start, s.sweep_end, s.sweep_plane = a.frames, a.start, a.end, planes[a.plane]
    s.spec_path = spec.source or ""


def set_background(scene, spec):
    """Film transparency and, when the spec gives one, the world colour (after the mode set its own)."""
    scene.render.film_transparent = spec.transparent
    if spec.background_color is not None:
        world = scene.world
        background = world.node_tree.nodes.get("Background") if world and world.node_tree else None
        if background is None:
            raise RenderError("the world has no Background node to colour: apply a mode first")
        background.inputs["Color"].default_value = (*spec.background_color, 1.0)


def set_output_format(scene, spec):
    image = scene.render.image_settings
    if hasattr(image, "media_type"):  # Blender 5.0: the format list depends on the media type
        image.media_type = "IMAGE"
    image.file_format = spec.image_format
    image.color_mode = "RGB" if spec.image_format == "JPEG" else "RGBA"
    image.color_depth = spec.image_color_depth
    if spec.image_format == "OPEN_EXR":
        image.exr_codec = "ZIP"
    elif spec.image_format == "PNG":
        image.compression = 15
    elif spec.image_format == "JPEG":
        image.quality = 95


OSL_OWNED = ("shading_system", "use_adaptive_sampling", "pixel_filter_type", "filter_width", "transparent_max_bounces")


def prepare_render(context, obj, spec):
    """Apply the spec's mode (adapter.backends.apply_mode: material and the settings the mode needs), then every
    other render setting the spec decides; returns the settings report."""
    scene = context.scene
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    settings.mode, settings.engine, settings.quality = spec.mode, spec.engine, spec.quality
    settings.classification, settings.method = spec.classification, spec.method
    classify.phase, classify.anisotropy = spec.phase, spec.anisotropy
    try:
        report = apply_mode(
            context,
            obj,
            spec.mode,
            spec.engine,
            spec.quality,
            spec.classification,
            spec.phase,
            spec.anisotropy,
            method=spec.method,
        )
    except (modes.ModeError, OSLBuildError, OSError) as error:
        raise RenderError(f"{spec.source or 'spec'}: mode {spec.mode} on {spec.engine}: {error}") from None
    _set(scene.render, RENDER_BASELINE)
    scene.render.resolution_x, scene.render.resolution_y = spec.resolution
    if spec.engine in ("CYCLES", "OSL"):
        owned = OSL_OWNED if spec.engine == "OSL" else ()
        _set(scene.cycles, {k: v for k, v in CYCLES_BASELINE.items() if k not in owned})
        if spec.samples is not None:
            scene.cycles.samples = spec.samples
        report["samples"] = scene.cycles.samples
    elif spec.samples is not None:
        scene.eevee.taa_render_samples = spec.samples
        report["taa_render_samples"] = spec.samples
    scene.display_settings.display_device = "sRGB"
    set_background(scene, spec)
    set_output_format(scene, spec)
    report.update(
        resolution=list(spec.resolution),
        film_transparent=spec.transparent,
        background=None if spec.background_color is None else list(spec.background_color),
        light_rig=spec.light_rig,
        file_format=spec.image_format,
        color_depth=spec.image_color_depth,
    )
    return report


def peak_memory_mib():
    """Peak resident memory of this process so far (resource.getrusage), MiB."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0


def _say(text):
    print(f"Voxel Optics: {text}", flush=True)


def frames_to_render(spec, max_frames=None, only=None, skip_done=False):
    """[(position in the animation from 1, scene frame, image path)] of the frames to render: the first
    ``max_frames``, of those the scene frames in ``only`` (a list; each must be one of the spec's), and without
    the frames already done if ``skip_done`` (resuming a job)."""
    numbers, paths = spec.animation.frame_numbers(), spec.output_paths()
    chosen = list(zip(range(1, len(numbers) + 1), numbers, paths))[:max_frames]
    if only is not None:
        foreign = sorted(set(only) - set(numbers))
        if foreign:
            raise RenderError(
                f"{spec.source}: frames to render: expected frames of the spec "
                f"({core_spec.format_frame_list(numbers)}), found {core_spec.format_frame_list(foreign)}"
            )
        wanted = set(only)
        chosen = [entry for entry in chosen if entry[1] in wanted]
    if skip_done:
        chosen = [entry for entry in chosen if not frame_done(entry[2])]
    return chosen


def render_frames(
    context, spec, obj, settings_report, announce=True, max_frames=None, only=None, skip_done=False, before_frame=None
):
    """Render the spec's frames (the first ``max_frames``; of those the scene frames in ``only``; without those
    already done if ``skip_done``: :func:`frames_to_render`) to their images (+ overlays), each with a JSON report
    beside it; returns the reports of the frames rendered. ``before_frame()`` is called before each frame (a
    farm's worker stops there when it is no longer wanted)."""
    scene = context.scene
    try:  # a cache file gone or damaged since the scene was built (a farm's worker renders many tasks): mend it
        grid_rebuild.rebuild(context, obj)
    except (grid_rebuild.GridFileError, *importing.IMPORT_ERRORS) as error:
        raise RenderError(str(error)) from error
    job = {
        "spec": spec,
        "obj": obj,
        "settings": settings_report,
        "tf": transfer_function(obj),
        "facts": grid_facts(obj),
        "started": time.perf_counter(),
        "announce": announce,
        "text": (
            overlay_drawing.text_renderer(spec.resolve(spec.overlays.font) if spec.overlays.font else None)
            if (spec.overlays.legend or spec.overlays.scale_bar)
            else None
        ),
    }
    count = len(spec.animation.frame_numbers()[:max_frames])
    chosen = frames_to_render(spec, max_frames, only, skip_done)
    if spec.engine == "EEVEE" and scene.camera is not None and chosen:
        # over every frame of the spec, so that a part of an animation (a farm's task) renders the same pixels
        _eevee_volume_range(scene, obj, spec.animation.frame_numbers())
    persistent = scene.render.use_persistent_data
    # Cycles: later frames reuse the volume it loaded (same pixels). Not EEVEE: there every frame after the first
    # then took ten times longer (seen here, software GL).
    scene.render.use_persistent_data = len(chosen) > 1 and spec.engine != "EEVEE"
    reports = []
    try:
        for n, frame, path in chosen:
            cancel.checkpoint((n - 1) / max(1, count), f"frame {n} of {count}")
            if before_frame is not None:
                before_frame()
            reports.append(_render_frame(scene, job, n, count, frame, path))
        return reports
    finally:
        scene.render.use_persistent_data = persistent


def _eevee_volume_range(scene, obj, frames):
    """EEVEE's volume depth range over all frames (the camera moves in a turntable), set once: changing it between
    frames makes EEVEE compile its volume shaders again (a minute a frame on a software GL, seen here)."""
    current, near, far = scene.frame_current, math.inf, -math.inf
    for frame in frames:
        scene.frame_set(frame)
        a, b = modes.scene_depth_range(scene, obj, scene.camera)
        near, far = min(near, a), max(far, b)
    scene.frame_set(current)
    if (scene.eevee.volumetric_start, scene.eevee.volumetric_end) != (near, far):
        scene.eevee.volumetric_start, scene.eevee.volumetric_end = near, far


def _render_frame(scene, job, n, count, frame, path):

    spec, obj, tf, facts = job["spec"], job["obj"], job["tf"], job["facts"]
    scene.frame_set(frame)
    times, drawn = {}, {}

    def render_into(temporary):  # (core.atomic: the image is moved into place whole, overlays drawn, or not at all)
        scene.render.filepath = temporary
        times["start"] = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        times["rendered"] = time.perf_counter()
        cancel.checkpoint()  # a render stopped by a cancel wrote an empty or partial image: never moved into place
        if not os.path.isfile(temporary) or not os.path.getsize(temporary):
            raise RenderError(
                f"frame {frame}: Blender rendered but wrote no image for {path} "
                "(is the folder writable and the format available?)"
            )
        drawn.update(
            overlay_drawing.draw_overlays(temporary, spec.image_format, spec.overlays, obj, tf, scene, job["text"])
        )

    try:
        atomic.write_whole(path, render_into, fixed=True)  # (a killed worker leaves .<frame>.part.png, no more)
    finally:
        scene.render.filepath = path
    t0, t1, overlays = times["start"], times["rendered"], drawn
    t2 = time.perf_counter()
    settings = obj.data.voxel_optics
    report = {
        "format": REPORT_FORMAT,
        "image": path,
        "frame": frame,
        "frame_index": n,
        "frames": count,
        "spec_file": spec.source,
        "render_seconds": t1 - t0,
        "overlay_seconds": t2 - t1,
        "elapsed_seconds": t2 - job["started"],
        "peak_memory_mib": peak_memory_mib(),
        "settings": dict(job["settings"], frame=frame),
        "volume": {
            "name": obj.name,
            "source": settings.source_path,
            "shape": list(facts["shape"]),
            "voxel_count": facts["voxel_count"],
            "active_voxel_count": facts["active_voxel_count"],
            "voxel_size": settings.voxel_size,
            "units": settings.units,
            "value_range": [settings.value_min, settings.value_max],
            "scene_units_per_mm": facts["scene_units_per_mm"],
            "import_warnings": json.loads(settings.import_warnings_json or "[]"),
        },
        "time_series": _series_report(obj, frame),
        "transfer_function": {
            "name": tf.name,
            "value_range": list(tf.value_range),
            "units": tf.units,
            "opacity_scale": settings.opacity_scale,
            "rule": tf.metadata.get("rule"),  # how the automatic choice was made (None: a preset or a file's)
        },
        "camera": core_camera(scene).to_dict(),
        "overlays": overlays,
        "blender": bpy.app.version_string,
        "spec": spec.to_dict(),
    }
    atomic.write_text(report_path(path), json.dumps(report, indent=2))  # whole or absent: a killed render leaves none
    if job["announce"]:
        _say(
            f"frame {n}/{count} (scene frame {frame}) → {path}  {t1 - t0:.2f} s render, "
            f"Blender's peak memory {report['peak_memory_mib']:.0f} MiB (the whole process)"
        )
    return report


def render_spec_file(
    context,
    path,
    output=None,
    clear_scene=False,
    output_dir=None,
    resolution=None,
    samples=None,
    max_frames=None,
    only=None,
    skip_done=False,
    threads=None,
):
    """Load the spec at ``path``, build its scene, render it; returns the frame reports.

    ``output``/``output_dir``/``resolution``/``samples`` override the spec (:func:`apply_overrides`);
    ``max_frames``, ``only`` and ``skip_done`` choose the frames (:func:`frames_to_render`); ``threads`` fixes
    the render threads (:func:`set_threads`). Raises SpecError (a bad spec or a missing file) or RenderError.
    """
    spec = load_spec(path, output, output_dir, resolution, samples)
    if clear_scene:
        empty_scene(context.scene)
    set_threads(context.scene, threads)
    obj = build_scene(context, spec)
    report = prepare_render(context, obj, spec)
    return render_frames(context, spec, obj, report, max_frames=max_frames, only=only, skip_done=skip_done)


def load_spec(path, output=None, output_dir=None, resolution=None, samples=None):
    """The spec at ``path`` with the command line's overrides, its files checked; announced on the console."""
    spec = apply_overrides(core_spec.RenderSpec.load(path), output, output_dir, resolution, samples)
    spec.check_files()
    _say(
        f"rendering {spec.source}: {spec.mode} on {spec.engine}{_by_method(spec)} ({spec.quality}), "
        f"{len(spec.animation.frame_numbers())} frame(s) → {spec.output_path(spec.animation.frame_numbers()[0])}"
    )
    return spec


def _by_method(spec):
    return "" if spec.method == "AUTO" else f" by {core_modes.method(spec.method).label}"


def set_threads(scene, threads):
    """Render with ``threads`` threads (Cycles, EEVEE's CPU work and the Voxel Optics engine read
    scene.render.threads when its mode is FIXED); None leaves Blender's choice (all cores)."""
    if threads:
        scene.render.threads_mode, scene.render.threads = "FIXED", int(threads)


def _abspath(path, base_dir):
    if path.startswith("//") and not bpy.data.filepath:
        return os.path.normpath(os.path.join(base_dir, path[2:]))
    return os.path.normpath(os.path.abspath(bpy.path.abspath(path)))


def unsaved_base_dir():
    """What '//' means for the panel's paths: the .blend's folder, or — the file not saved yet — Blender's session
    temp folder (once the working directory, so an unsaved file's render landed in the user's home, unsaid)."""
    if bpy.data.filepath:
        return os.path.dirname(bpy.data.filepath)
    return bpy.app.tempdir or tempfile.gettempdir()


def spec_from_scene(context, base_dir=None, obj=None):
    """The UI state (active volume, its classification and mode, the scene's camera, planes, crop boxes and render
    job) as a validated RenderSpec with absolute paths; ``base_dir`` resolves '//' paths of an unsaved file."""
    scene = context.scene
    base_dir = base_dir or unsaved_base_dir()
    obj = obj or active_volume(context) or next(iter(voxel_optics_volumes(scene)), None)
    if obj is None:
        raise RenderError("no Voxel Optics volume in the scene: import one (or load a spec) first")
    settings, classify, s = obj.data.voxel_optics, obj.data.voxel_optics_classify, scene.voxel_optics
    source = settings.source_path
    if not source:
        raise RenderError(f"{obj.name}: its source file is not recorded, so a spec cannot re-import it")
    is_sample = source.startswith(core_spec.SAMPLE_PREFIX)
    input_spec = core_spec.InputSpec(
        path=source if is_sample else os.path.abspath(source), **importing.recorded_options(obj)
    )
    data = obj.data
    if data.is_sequence:
        series = {"start": data.frame_start, "offset": data.frame_offset, "mode": data.sequence_mode}
        input_spec.time_series = None if series == {"start": 1, "offset": 0, "mode": "CLIP"} else series
    tf_spec = core_spec.TransferSpec.describe(transfer_function(obj), opacity_scale=settings.opacity_scale)
    found_2d = two_d.transfer_2d(obj)
    if found_2d is not None and "levoy" in found_2d.metadata:
        tf_spec.boundaries = dict(found_2d.metadata["levoy"])
    animation = _animation_spec(scene, s)
    camera_spec, planes, plane_objects, boxes = _staged_specs(context, s)
    if s.animation == "SWEEP":
        if s.sweep_plane not in plane_objects:
            raise RenderError("the sweep's plane is not one of the scene's cutting planes: choose it in Cut › Sweep")
        animation.plane = plane_objects.index(s.sweep_plane)
    overlays = _overlay_spec(s, base_dir)
    render = scene.render
    scale = render.resolution_percentage / 100.0
    spec = core_spec.RenderSpec(
        input=input_spec,
        transfer_function=tf_spec,
        channels=(
            core_spec.ChannelsSpec.describe(channel_rows.channels(obj)) if channel_rows.is_multichannel(obj) else None
        ),
        label_colours=_label_colours_spec(obj, base_dir),
        mode=settings.mode,
        engine=settings.engine,
        classification=settings.classification,
        method=settings.method,
        quality=settings.quality,
        samples=s.samples or None,
        phase=classify.phase,
        anisotropy=classify.anisotropy,
        camera=camera_spec,
        resolution=(max(1, int(render.resolution_x * scale)), max(1, int(render.resolution_y * scale))),
        cutting_planes=planes,
        crop_boxes=boxes,
        light_rig=s.light_rig,
        background_color=tuple(s.background_color) if s.use_background_color else None,
        transparent=s.transparent,
        animation=animation,
        overlays=overlays,
        output=_abspath(s.output_path, base_dir),
        base_dir=base_dir,
    )
    return core_spec.RenderSpec.from_dict(spec.to_dict(), base_dir)  # validated as a loaded spec would be


def _label_colours_spec(obj, base_dir):
    """The label map colouring ``obj`` as a spec's label_colours (its file, table file, strength, hidden labels)."""
    found = labelled.colouring(obj)
    if found is None:
        return None
    label_obj = labelled.source(obj)
    options = json.loads(label_obj.data.voxel_optics.import_options_json or "{}")
    table = label_rows.table(label_obj)
    return core_spec.LabelColoursSpec(
        path=_abspath(label_obj.data.voxel_optics.source_path, base_dir),
        label_table=_abspath(options["label_table"], base_dir) if options.get("label_table") else "",
        strength=core_spec.float32_decimal(found["strength"]),
        unlabelled=found["unlabelled"],
        hidden=[v for v in table.values() if v != 0 and not table[v].visible],
    )


def _animation_spec(scene, s):
    """The scene's animation settings as an AnimationSpec (single-precision properties written as the numbers
    they hold)."""
    f32 = core_spec.float32_decimal
    animation = core_spec.AnimationSpec(s.animation)
    if s.animation == "STILL":
        animation.frame = scene.frame_current
    elif s.animation == "TURNTABLE":
        animation.frames, animation.degrees = s.turntable_frames, f32(s.turntable_degrees)
    elif s.animation == "SWEEP":
        animation.frames, animation.start, animation.end = s.sweep_frames, f32(s.sweep_start), f32(s.sweep_end)
    else:
        animation.first, animation.last = scene.frame_start, scene.frame_end
    return animation


def _staged_specs(context, s):
    """(camera spec, plane specs, the planes' Empties, box specs) as they stand at the animation's base pose
    (its first frame for a turntable or a sweep, whose keyframes start there; the current frame is restored)."""
    scene = context.scene
    frame = scene.frame_current
    if s.animation in ("TURNTABLE", "SWEEP"):
        scene.frame_set(scene.frame_start)
    context.view_layer.update()  # world matrices of Empties moved since the last update
    try:
        camera_spec = _camera_spec(scene, s)
        planes, plane_objects, boxes = [], [], []
        for empty, kind, inverted in cutting_planes(scene):
            if kind == "BOX":
                boxes.append(_box_spec(empty))
                continue
            normal = empty.matrix_world.to_3x3().col[2].normalized()
            point = tuple(float(v) for v in empty.matrix_world.translation)
            planes.append(core_spec.PlaneSpec(point, tuple(float(v) for v in normal), "SCENE", inverted))
            plane_objects.append(empty)
    finally:
        scene.frame_set(frame)
    return camera_spec, planes, plane_objects, boxes


def _overlay_spec(s, base_dir):
    """The scene's legend and scale bar settings as an OverlaySpec."""
    return core_spec.OverlaySpec(
        s.legend,
        s.legend_labels,
        s.legend_position,
        s.legend_units or None,
        None,
        s.scale_bar,
        s.scale_bar_length_mm or None,
        s.scale_bar_position,
        _abspath(s.font_path, base_dir) if s.font_path else None,
    )


def _box_spec(empty):
    """A crop box Empty as a SCENE BoxSpec: its world location, XYZ Euler rotation and edge lengths (2 × |scale|:
    the box is the Empty's local cube |x|, |y|, |z| ≤ 1, whatever its display size)."""
    location, rotation, scale = empty.matrix_world.decompose()
    euler = rotation.to_euler("XYZ")
    own = Matrix.LocRotScale(empty.location, empty.rotation_euler, empty.scale)
    if empty.rotation_mode == "XYZ" and _close(empty.matrix_world, own):  # no parent, constraint or delta moves it
        location, euler, scale = empty.location, empty.rotation_euler, empty.scale  # exactly what a spec sets again
    elif not _close(empty.matrix_world, Matrix.LocRotScale(location, euler, scale)):
        raise RenderError(
            f"crop box {empty.name} is sheared (by its parent's scale): a spec holds a box as centre, "
            "size and rotation; unparent it (Alt P › Clear and Keep Transformation)"
        )
    return core_spec.BoxSpec(
        tuple(float(v) for v in location),
        tuple(2.0 * abs(float(v)) for v in scale),
        tuple(math.degrees(float(a)) for a in euler),
        "SCENE",
    )


def _close(a, b):
    a, b = np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)
    return np.allclose(a, b, rtol=0.0, atol=1e-6 * max(1.0, np.abs(a).max()))


def _camera_spec(scene, s):
    camera = scene.camera
    if camera is None or camera.type != "CAMERA":
        raise RenderError("the scene has no camera: use Orbit Camera")
    lens = camera.data
    if lens.type not in core_spec.CAMERA_TYPES:
        raise RenderError(f"camera type {lens.type!r} is not in a spec: use Perspective or Orthographic")
    matrix = np.array(camera.matrix_world, dtype=np.float64)
    same_lens = lens.type == s.camera_type and (lens.type == "ORTHO" or abs(lens.lens - s.camera_lens) < 1e-6)
    if s.camera_orbit_json and same_lens and np.allclose(np.array(json.loads(s.camera_orbit_json)), matrix, atol=1e-6):
        f32 = core_spec.float32_decimal  # as staging.place_camera orbits
        return core_spec.CameraSpec(
            "ORBIT",
            f32(s.camera_azimuth),
            f32(s.camera_elevation),
            f32(s.camera_distance_factor),
            type=lens.type,
            lens_mm=f32(lens.lens),
        )
    return core_spec.CameraSpec(
        "MATRIX",
        matrix_world=tuple(tuple(r) for r in matrix.tolist()),
        type=lens.type,
        lens_mm=lens.lens,
        ortho_scale=lens.ortho_scale if lens.type == "ORTHO" else None,
        clip_start=lens.clip_start,
        clip_end=lens.clip_end,
    )


def render_scene(context, announce=True, quality=None):
    """Render the UI state as it stands (the spec "Save Spec" would write, without rebuilding the scene);
    ``quality`` (DRAFT, STANDARD, FINAL) renders at that preset instead, with its own sample count."""
    spec = spec_from_scene(context)
    if quality is not None:
        spec.quality, spec.samples = quality, None
    obj = active_volume(context) or voxel_optics_volumes(context.scene)[0]
    report = prepare_render(context, obj, spec)  # the mode as the panel shows it, even if Apply Mode was not pressed
    return render_frames(context, spec, obj, report, announce)
