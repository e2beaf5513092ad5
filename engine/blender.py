"""The "Voxel Optics" RenderEngine: renders the scene's Voxel Optics volume with the compiled kernel (engine.kernel).

F12, `blender --background -f N` and the batch CLI all go through `render()`; the viewport draws
a half-resolution pass, then the full one, where a window exists (Blender's `gpu` module is not
available in background mode). The kernel is compiled once per install by worker processes that start when the
extension is enabled (engine.compile_ahead) and cached in the extension's user folder: a render that comes
before they finish waits for them (F12 and batch renders say so in the status line), the viewport draws a note.
"""

import collections
import json
import os
import sys
import time

import bpy
import numpy as np

from ..adapter import channels as channel_rows
from ..adapter import grid_files
from ..adapter import labelled as label_colours
from ..adapter import labels as label_rows
from ..adapter.methods import check_method
from ..adapter.paths import ADDON_ID
from ..adapter.scene_camera import core_camera
from ..adapter.volume_object import cutting_planes
from ..core import cancel, composite, modes
from ..core import labels as core_labels
from ..core import vdb as core_vdb
from ..core.camera import Camera
from ..core.modes import RENDERER_BY_NAME
from ..core.transfer import TransferFunction
from ..core.transfer2d import TransferFunction2D
from ..nodes.modes import ModeError
from . import channels as engine_channels
from . import compile_ahead, kernel

STEP_VOXELS = {"DRAFT": 2.0, "STANDARD": 1.0, "FINAL": 0.5}
CLASSIFICATION = {"POST": "POST", "PREINTEGRATED": "PREINTEGRATED", "PARTIAL": "PARTIAL"}
_prepared = {}  # ((vdb path, offset, affine, voxel size), TF JSON, Opacity Scale) → KernelScene (four at most)
_jit_seconds = {}  # grid storage type → seconds its kernel took to compile (or load)
VIEWPORT_SECONDS = collections.deque(maxlen=8)
"""Seconds of the last viewport draws (the kernel's image, the tables rebuilt after a stop edit included): the
Classify panel reports their frame rate."""
LAST_RENDER = {}
"""How the last F12 render ended: {"ended": time.monotonic(), "cancelled": bool, "seconds": float} (a render's
scene is its evaluated copy: what the render writes there an F12 render in the window does not keep)."""


class EngineError(ValueError):
    """The scene cannot be rendered by the Voxel Optics engine (what is missing, what to do)."""


def _cache_dir():
    try:
        return bpy.utils.extension_path_user(ADDON_ID, path="numba-cache", create=True)
    except (ValueError, AttributeError):
        return None


def scene_volumes(scene):
    """The scene's renderable Voxel Optics volumes (not hidden from renders), the active one first."""
    volumes = [
        ob
        for ob in scene.objects
        if ob.type == "VOLUME" and ob.data.voxel_optics.is_voxel_optics and not ob.hide_render
    ]
    if not volumes:
        raise EngineError("the Voxel Optics engine found no Voxel Optics volume to render: import one first")
    active = bpy.context.view_layer.objects.active if bpy.context.view_layer else None
    return sorted(volumes, key=lambda ob: ob is not active)


class KernelCompiling(RuntimeError):
    """The kernel for this grid type is being compiled by a worker (engine.compile_ahead): draw a note, not wait."""


def prepared_scene(obj, status=None, cancelled=None, wait=True, frame=None):
    """The kernel's prepared grid and tables for `obj` (cached while its file, TF, offset and Opacity Scale stay).

    The first time after an install the kernel for this grid's type is compiled by a worker process
    (engine.compile_ahead, started when the extension was enabled): with ``wait`` this waits for it, telling
    ``status`` (a callable taking a line of text) how long, and stops when ``cancelled()`` says so; without,
    it raises KernelCompiling (the viewport's choice: Blender's UI must not freeze)."""
    settings = obj.data.voxel_optics
    path = grid_files.frame_values_path(obj, bpy.context.scene.frame_current if frame is None else frame)
    if path is None:
        return None  # a time series that shows nothing at this frame (Sequence Mode Clip)
    found_labels = label_rows.table(obj)  # a label map: renumbered labels, sampled nearest (adapter.labels)
    colour_source = label_colours.source(obj)  # another label map colours this intensity (adapter.labelled)
    colouring = None
    if colour_source is not None:
        colouring = (
            grid_files.frame_values_path(colour_source, bpy.context.scene.frame_current if frame is None else frame),
            colour_source.data.voxel_optics.label_table_json,
            settings.label_colouring_json,
        )
    grid = (
        path,
        settings.value_offset,
        settings.affine_json,
        settings.voxel_size,
        tuple(found_labels.values()) if found_labels else None,
        colouring,
    )
    classified = settings.label_table_json or settings.transfer_2d_json or settings.transfer_function_json
    key = (grid, classified, settings.opacity_scale)
    if key not in _prepared:
        if settings.transfer_2d_json and found_labels is None:  # value × gradient magnitude (core.transfer2d)
            tf = TransferFunction2D.from_dict(json.loads(settings.transfer_2d_json))
        elif found_labels is None:
            tf = TransferFunction.from_dict(json.loads(settings.transfer_function_json))
        else:
            tf = core_labels.transfer_function(found_labels)
        tf = tf.scaled(settings.opacity_scale)
        same_grid = next((scene for (g, _, _), scene in _prepared.items() if g == grid), None)
        if same_grid is not None:  # a new transfer function (a stop edited): new tables, the grid as it was
            scene = kernel.with_transfer_function(same_grid, tf)
        else:
            if grid_files.file_problem(path):  # gone or damaged: say which and what to do (Rebuild Grids)
                raise EngineError(grid_files.describe(obj))
            data = core_vdb.read_vdb(path, grid_name="density").data  # the data's own values (offset added back)
            index_to_scene = np.array(json.loads(settings.affine_json), dtype=np.float64)
            sampling = "LINEAR"
            if found_labels is not None:
                data, sampling = core_labels.indexed(data, found_labels)[0], "NEAREST"
            if colouring is not None:  # the label map's values, on this volume's voxels
                if colouring[0] is None or grid_files.file_problem(colouring[0]):
                    raise EngineError(grid_files.describe(colour_source))
                label_data = core_vdb.read_vdb(colouring[0], grid_name="density").data
                labelled = label_colours.engine_tf(obj, tf, label_data)
                scene = kernel.prepare_labelled(data, index_to_scene, labelled, voxel_size=settings.voxel_size)
            else:
                scene = kernel.prepare(data, index_to_scene, tf, voxel_size=settings.voxel_size, sampling=sampling)
        for old in [k for k in _prepared if k[0] == grid] + list(_prepared)[: max(0, len(_prepared) - 3)]:
            _prepared.pop(old, None)  # this grid's older tables, and all but the newest three other volumes'
        _prepared[key] = scene  # (a scene of several volumes keeps each prepared: at most four, memory bounded)
    prepared = _prepared[key]
    ready_kernel(prepared.data.dtype.name, status, cancelled, wait)
    return prepared


def ready_kernel(storage, status=None, cancelled=None, wait=True):
    """Make the kernel for grids stored as ``storage`` ready: compiled once per install (by a worker), then loaded
    from the cache; without ``wait`` KernelCompiling while a worker compiles it (see :func:`prepared_scene`)."""
    if storage in _jit_seconds:
        return
    started = time.perf_counter()
    cache = kernel.configure_cache_dir()
    if cache is not None and not compile_ahead.ready(cache, storage):
        if compile_ahead.wanted():  # a worker that died, or a cache cleared since enable: start another
            compile_ahead.start(cache, ADDON_ID, (storage,))
        if not wait and compile_ahead.pending(cache, storage):
            raise KernelCompiling(storage)
        if not compile_ahead.wait(cache, storage, status, cancelled):
            if cancelled is not None and cancelled():
                raise EngineError("cancelled while the render kernel was compiling")
            if status is not None:  # no worker: compiled here (VOXEL_OPTICS_COMPILE_AHEAD=0, or none could run)
                status(f"Voxel Optics: compiling the render kernel for {storage} grids (once per install)")
    kernel.warm_up((storage,))  # loads what the worker compiled (or compiles here if no worker could run)
    _jit_seconds[storage] = round(time.perf_counter() - started, 2)


def scene_planes(scene):
    """Cutting planes (and crop boxes as six planes) as (point, normal) in scene space."""
    from ..nodes.osl_material import scene_planes as expand

    return expand(cutting_planes(scene))


def sun_light(scene):
    """(direction, irradiance) of the scene's first visible Sun light: the direction it travels (its local −Z in
    world space) and its Strength (W/m², the irradiance Cycles gives it); (None, 1.0) without one: a headlight."""
    for ob in scene.objects:
        if ob.type == "LIGHT" and ob.data.type == "SUN" and not ob.hide_render:
            direction = -np.array(ob.matrix_world, dtype=np.float64)[:3, 2]
            return direction / np.linalg.norm(direction), float(ob.data.energy)
    return None, 1.0


ANISOTROPY_LIMIT = 0.999
"""|g| the engine scatters with at most (Henyey–Greenstein is singular at ±1, which the UI allows)."""


def render_volumes(scene, camera, volumes, tile_callback=None, status=None, cancelled=None, wait=True):
    """Render every volume of ``volumes`` as ``camera`` sees it, each with its own settings, composited into one
    image (core.composite.composite_layers: exact for X-ray and emission, front to back for the others); one
    volume is :func:`render_volume`. (image, alpha, report: the first volume's, with each volume's beside it)."""
    if len(volumes) == 1:
        return render_volume(scene, camera, volumes[0], tile_callback, status, cancelled, wait)
    modes = {obj.data.voxel_optics.mode for obj in volumes}
    mode = modes.pop() if len(modes) == 1 else "EMISSION_ABSORPTION"  # mixed: front to back
    origins, directions = camera.rays()
    layers, reports = [], []
    for n, obj in enumerate(volumes):

        def part(row_start, row_stop, image, alpha, n=n):  # the whole job's progress, volume after volume
            height = image.shape[0]
            done = (n * height + row_stop) // len(volumes)
            return tile_callback(row_start, done, image, alpha)

        image, alpha, report = render_volume(
            scene, camera, obj, part if tile_callback else None, status, cancelled, wait, background=(0.0, 0.0, 0.0)
        )
        reports.append(report)
        if report["cancelled"]:
            return image, alpha, dict(report, volumes=[r.get("volume") for r in reports])
        if report["mode"] == "XRAY" and mode != "XRAY":  # an absorber among other modes: its opacity, no colour
            image, alpha = np.zeros_like(image), 1.0 - image.mean(axis=-1)
        index_to_world = np.array(obj.matrix_world, dtype=np.float64) @ np.array(
            json.loads(obj.data.voxel_optics.affine_json), dtype=np.float64
        )
        depth = composite.entry_depths(origins, directions, index_to_world, tuple(obj.data.voxel_optics.grid_shape))
        layers.append((image, alpha, depth))
    image, alpha, rule = composite.composite_layers(layers, mode, _world_background(scene, mode))
    report = dict(reports[0], mode=mode, composited=rule, volumes=reports)
    report["samples"] = sum(r.get("samples") or 0 for r in reports)
    report["seconds"] = sum(r.get("seconds") or 0.0 for r in reports)
    return image.astype(np.float32), alpha.astype(np.float32), report


def _world_background(scene, mode):
    """The colour behind the volume: the world's Background node's (X-ray: white, its back-light)."""
    background = (1.0, 1.0, 1.0) if mode == "XRAY" else (0.0, 0.0, 0.0)
    world = scene.world
    if world is not None and world.node_tree and "Background" in world.node_tree.nodes:
        background = tuple(world.node_tree.nodes["Background"].inputs["Color"].default_value[:3])
    return background


def render_volume(scene, camera, obj, tile_callback=None, status=None, cancelled=None, wait=True, background=None):
    """Render `obj` as `camera` (core Camera) sees it with the volume's mode settings; (image, alpha, report).
    ``background``: the colour behind it (default: the world's; :func:`render_volumes` renders each over black)."""
    settings = obj.data.voxel_optics
    if settings.mode not in kernel.MODES:
        raise EngineError(
            f"the Voxel Optics engine renders {', '.join(kernel.MODES)}; mode {settings.mode!r} needs Cycles or EEVEE"
        )
    classify = obj.data.voxel_optics_classify
    if settings.mode == "LIT" and classify.phase not in RENDERER_BY_NAME["VOXEL_OPTICS"].phases:
        raise EngineError(
            f"the Voxel Optics engine scatters with {', '.join(RENDERER_BY_NAME['VOXEL_OPTICS'].phases)}; "
            f"the {classify.phase} phase function needs Cycles"
        )
    classification = CLASSIFICATION.get(settings.classification, "POST")
    if label_rows.is_label_map(obj) and classification != "POST":
        raise EngineError(
            f"{obj.name} is a label map: it is classified per sample (Post-classification); "
            f"{settings.classification.title()} would pass through the labels between two"
        )
    multichannel = channel_rows.is_multichannel(obj)
    if multichannel and classification != "POST":
        raise EngineError(f"{obj.name} has channels: each is classified per sample (Post-classification)")
    method = modes.method_used("VOXEL_OPTICS", settings.method)
    try:  # (what set_mode checked: the settings may have changed since)
        check_method(obj, settings.mode, "VOXEL_OPTICS", classification, method)
    except ModeError as error:
        raise EngineError(f"{obj.name}: {error}") from None
    if multichannel:  # its channels, together or each alone (engine/channels.py)
        prepared = engine_channels.prepared(
            obj, settings.mode, lambda storage: ready_kernel(storage, status, cancelled, wait)
        )
    else:
        prepared = prepared_scene(obj, status, cancelled, wait, frame=scene.frame_current)
    if prepared is None:  # a time series with nothing at this frame (Clip), as Cycles and EEVEE show it
        empty = _world_background(scene, settings.mode) if background is None else background
        image = np.empty((camera.resolution_y, camera.resolution_x, 3), dtype=np.float32)
        image[...] = empty
        alpha = np.zeros(image.shape[:2], dtype=np.float32)
        report = {"engine": "VOXEL_OPTICS", "mode": settings.mode, "volume": obj.name, "cancelled": False}
        return image, alpha, dict(report, frame=scene.frame_current, empty=True, samples=0, seconds=0.0)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    if not np.allclose(matrix, np.eye(4)):  # the object was moved: bring the camera into its frame instead
        inverse = np.linalg.inv(matrix)
        camera = Camera.from_dict({**camera.to_dict(), "matrix_world": (inverse @ camera.matrix_world).tolist()})
    to_object = np.linalg.inv(matrix)
    planes_scene = scene_planes(scene)
    planes = [(to_object @ np.append(p, 1.0))[:3] for p, _ in planes_scene]
    normals = [matrix[:3, :3].T @ n for _, n in planes_scene]  # n·(M x − M p) = (Mᵀ n)·(x − p)
    background = _world_background(scene, settings.mode) if background is None else background
    tf = prepared.tf
    light_direction, irradiance = sun_light(scene)
    if light_direction is not None:
        light_direction = np.linalg.inv(matrix[:3, :3]) @ light_direction
    iso = settings.iso_value if settings.use_iso_value else 0.5 * sum(tf.value_range)
    options = dict(
        step_voxels=STEP_VOXELS[settings.quality],
        cutting_planes=list(zip(planes, normals)),
        background=background,
        jitter=settings.jitter,
        early_termination=0.99,
        empty_space_skipping=True,
        classification=classification,
        iso_value=iso,
        light_direction=light_direction,
        threads=scene.render.threads if scene.render.threads_mode == "FIXED" else None,
        tile_callback=tile_callback,
        phase=classify.phase,
        anisotropy=float(np.clip(classify.anisotropy, -ANISOTROPY_LIMIT, ANISOTROPY_LIMIT)),
        light_irradiance=irradiance,
    )
    if multichannel:
        image, alpha, stats = engine_channels.render(prepared, camera, settings.mode, **options)
    elif method == "RAY_CASTING":
        image, alpha, stats = kernel.render(prepared, camera, settings.mode, **options)
    else:
        try:  # (a camera these methods cannot factor: inside the slab, too close)
            image, alpha, stats = kernel.render(prepared, camera, settings.mode, method=method, **options)
        except ValueError as error:
            raise EngineError(f"{obj.name}: {error}") from None
    report = {
        "engine": "VOXEL_OPTICS",
        "mode": settings.mode,
        "method": method,
        "quality": settings.quality,
        "classification": stats.get("classification"),
        "step_voxels": stats.get("step_voxels"),
        "samples": stats.get("samples"),
        "seconds": stats.get("seconds"),
        "threads": stats.get("threads"),
        "jit_seconds_first_render": dict(_jit_seconds),
        "cancelled": bool(stats.get("cancelled")),
        "volume": obj.name,
        "frame": scene.frame_current,
    }
    if multichannel:
        report.update(channels=stats.get("channels"), channel_blend=stats.get("blend"))
    if obj.data.is_sequence:  # which file of the time series this frame showed
        report["series_file"] = os.path.basename(grid_files.frame_values_path(obj, scene.frame_current))
    if settings.mode in ("LIT", "SHADOWS"):
        report["light"] = "headlight (no Sun in the scene)" if light_direction is None else "the scene's first Sun"
    if settings.mode == "LIT":
        report.update(phase=classify.phase, light_irradiance=irradiance, scattering="single")
    return image, alpha, report


class VoxelOpticsRenderEngine(bpy.types.RenderEngine):
    bl_idname = "VOXEL_OPTICS"
    bl_label = "Voxel Optics"
    bl_use_preview = False
    bl_use_shading_nodes_custom = False

    def render(self, depsgraph):
        scene = depsgraph.scene
        width = int(scene.render.resolution_x * scene.render.resolution_percentage / 100)
        height = int(scene.render.resolution_y * scene.render.resolution_percentage / 100)
        try:
            camera = core_camera(scene, scene.camera.evaluated_get(depsgraph) if scene.camera else None)
            volumes = [ob.evaluated_get(depsgraph) for ob in scene_volumes(scene)]
            started = time.perf_counter()

            def stop():  # Esc in the render window, or the cancel token in force (a script's, the batch SIGTERM)
                return self.test_break() or cancel.cancelled()

            def progress(row_start, row_stop, image, alpha):
                self.update_progress(row_stop / height)
                if bpy.app.background:
                    print(f"Voxel Optics: rendering rows {row_stop}/{height}", file=sys.stderr, flush=True)
                return stop()

            def status(text):
                self.update_stats("", text)
                if bpy.app.background:
                    print(text, file=sys.stderr, flush=True)

            image, alpha, report = render_volumes(
                scene, camera, volumes, tile_callback=progress, status=status, cancelled=stop
            )
        except (EngineError, ValueError, ImportError) as error:
            self.report({"ERROR"}, str(error))
            return
        LAST_RENDER.update(ended=time.monotonic(), cancelled=report["cancelled"], seconds=time.perf_counter() - started)
        if report["cancelled"]:  # the rows not yet rendered hold nothing: no image rather than a part of one
            self.report({"WARNING"}, "Voxel Optics render cancelled")
            return
        result = self.begin_result(0, 0, width, height)
        rgba = np.empty((height, width, 4), dtype=np.float32)
        rgba[..., :3], rgba[..., 3] = image, 1.0 if not scene.render.film_transparent else alpha
        result.layers[0].passes["Combined"].rect.foreach_set(np.ascontiguousarray(rgba[::-1]).reshape(-1))
        self.end_result(result)
        report["wall_seconds"] = round(time.perf_counter() - started, 4)
        scene["voxel_optics_last_render"] = json.dumps(report)

    def view_update(self, context, depsgraph):
        self._needs_full = True

    def view_draw(self, context, depsgraph):
        """Draw the kernel's image of the viewport (half resolution first, then full)."""
        import gpu
        from gpu_extras.presets import draw_texture_2d

        region = context.region
        full = getattr(self, "_needs_full", True)
        scale = 0.5 if full else 1.0
        width, height = max(1, int(region.width * scale)), max(1, int(region.height * scale))
        started = time.perf_counter()
        try:
            camera = viewport_camera(context, width, height)
            image, alpha, _ = render_volumes(depsgraph.scene, camera, scene_volumes(depsgraph.scene), wait=False)
        except KernelCompiling as compiling:
            _draw_note(region, f"Compiling the Voxel Optics render kernel for {compiling} grids (once per install)…")
            _redraw_later(self)
            return
        except (EngineError, ValueError, ImportError):
            return
        VIEWPORT_SECONDS.append(time.perf_counter() - started)
        rgba = np.empty((height, width, 4), dtype=np.float32)
        rgba[..., :3], rgba[..., 3] = image, 1.0
        buffer = gpu.types.Buffer("FLOAT", width * height * 4, np.ascontiguousarray(rgba[::-1]).ravel())
        texture = gpu.types.GPUTexture((width, height), format="RGBA32F", data=buffer)
        draw_texture_2d(texture, (0, 0), region.width, region.height)
        if full:
            self._needs_full = False
            self.tag_redraw()


def viewport_frame_rate():
    """Frames per second of the last viewport draws (None before the first)."""
    return len(VIEWPORT_SECONDS) / sum(VIEWPORT_SECONDS) if VIEWPORT_SECONDS and sum(VIEWPORT_SECONDS) > 0 else None


def _draw_note(region, text):
    """One line of text at the viewport's lower left (what the viewport is waiting for)."""
    import blf

    blf.size(0, 14)
    blf.color(0, 1.0, 1.0, 1.0, 0.9)
    blf.position(0, 16, 16, 0)
    blf.draw(0, text)


_redraws = set()  # engines with a redraw asked for: one timer each, however often the viewport draws meanwhile


def _redraw_later(engine, seconds=0.5):
    """Ask for another viewport draw in ``seconds`` (while a worker compiles: a note now, the image when ready)."""
    key = id(engine)
    if key in _redraws:
        return

    def redraw():
        _redraws.discard(key)
        try:
            engine.tag_redraw()
        except ReferenceError:  # the viewport stopped rendering
            pass

    _redraws.add(key)
    bpy.app.timers.register(redraw, first_interval=seconds)


def viewport_camera(context, width, height):
    """A core Camera for the 3D View (the scene camera in camera view; else the view with a 72 mm sensor)."""
    view = context.region_data
    if view.view_perspective == "CAMERA" and context.scene.camera is not None:
        camera = core_camera(context.scene)
        return Camera.from_dict({**camera.to_dict(), "resolution_x": width, "resolution_y": height})
    space = context.space_data
    fields = dict(
        matrix_world=np.array(view.view_matrix.inverted(), dtype=np.float64),
        resolution_x=width,
        resolution_y=height,
        lens_mm=space.lens,
        sensor_width_mm=72.0,
        sensor_height_mm=72.0,
        clip_start=space.clip_start,
        clip_end=space.clip_end,
    )
    if view.is_perspective:
        return Camera(type="PERSP", **fields)
    return Camera(type="ORTHO", ortho_scale=view.view_distance * 72.0 / space.lens, **fields)


def _panels():
    """Blender's own panels that make sense with this engine (render dimensions, output, colour management)."""
    names = (
        "RENDER_PT_format",
        "RENDER_PT_frame_range",
        "RENDER_PT_output",
        "RENDER_PT_color_management",
        "RENDER_PT_film",
        "DATA_PT_camera",
        "DATA_PT_lens",
        "DATA_PT_camera_display",
    )
    return [getattr(bpy.types, name) for name in names if hasattr(bpy.types, name)]


def register():
    # before anything imports engine.jit (kernel.available does, for set_mode's report): its functions take their
    # cache folder as they are made, and the extension's own folder is replaced by every update
    cache = kernel.configure_cache_dir(_cache_dir())
    if compile_ahead.wanted():  # compile in worker processes now, so that the first render need not wait
        compile_ahead.start(cache, ADDON_ID)
    bpy.utils.register_class(VoxelOpticsRenderEngine)
    for panel in _panels():
        panel.COMPAT_ENGINES.add(VoxelOpticsRenderEngine.bl_idname)


def unregister():
    compile_ahead.stop()  # a disabled extension leaves no compiler running
    for panel in _panels():
        panel.COMPAT_ENGINES.discard(VoxelOpticsRenderEngine.bl_idname)
    bpy.utils.unregister_class(VoxelOpticsRenderEngine)
    _prepared.clear()
