"""The context every bench case gets: a bpy session with the built extension installed, and the helpers cases share.

See bench/README.md for the plugin interface. Everything Blender-side goes through the *installed* extension
(``bl_ext.user_default.voxel_optics``), exactly as a user's Blender runs it; core modules are taken from
the installed copy too (``ctx.vo("core.reference")``), so the reference and the Blender renders see the same code.
"""

import importlib
import json
import os
import time

import numpy as np

from . import metrics

# What every Blender render of the bench shares unless a case says otherwise.
PIXEL_FILTER_PX = 0.01
"""Cycles' box filter width and EEVEE's filter size, in pixels: rays (nearly) through pixel centres, as
core.reference casts them, so every renderer estimates the same image. Blender's default (1.5 px
Blackman–Harris) would blur the volume's edges against the point-sampled reference."""


class ReferenceInputs:
    """What core.reference needs to render what Blender renders: the grid Blender loaded (float32, as stored in the
    .vdb), its index → scene matrix, the transfer function and the voxel size (scene units)."""

    def __init__(self, data, index_to_world, tf, voxel_size, value_offset=0.0):
        self.data, self.index_to_world, self.tf, self.voxel_size = data, index_to_world, tf, voxel_size
        self.value_offset = value_offset
        """What the extension subtracted from the data before writing the grid (the material adds it back)."""

    @property
    def voxels(self):
        return int(np.prod(self.data.shape))


class Context:
    """Handed to each case's ``run(ctx)``. Attributes:

    quick        True for ``--quick`` (development: tiny settings, < 3 minutes for the whole bench).
    bpy          the bpy module (Blender 5.0 as a Python module), with the extension installed and enabled.
    module       the installed extension's module name, ``bl_ext.user_default.voxel_optics``.
    work_dir     a scratch folder for this run (EXR files, .vdb cache, generated volumes).
    results_dir  where results go (bench/results, or bench/results/quick for --quick).
    resolution   image size (square) the standard cases render at.
    case         the name of the case being run (set by the runner).
    data_dir     ../shared/data/volumes (the shared real volumes); tmp_dir: the same as work_dir.
    """

    def __init__(self, bpy, module, work_dir, results_dir, quick=False, resolution=None):
        self.bpy, self.module, self.work_dir, self.results_dir, self.quick = bpy, module, work_dir, results_dir, quick
        self.resolution = resolution or (64 if quick else 128)
        self.case = None
        self.notes = []
        self.tmp_dir = work_dir
        self.data_dir = os.path.join(
            os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "shared", "data", "volumes"
        )
        self._counter = 0
        self._scene_settings = None
        """The scene's settings as the session started (scene_settings_snapshot), restored by clean_scene."""
        self.last_cpu_seconds = None
        """CPU seconds (all threads of this process) of the last render_blender or reference call: with other
        work on the machine, wall time rises while this stays; rows record both."""
        self.converge_tol = 5e-4 if quick else 1e-4
        self.converge_min_step = 1.0 / 8.0 if quick else 1.0 / 32.0
        os.makedirs(work_dir, exist_ok=True)
        os.makedirs(results_dir, exist_ok=True)

    # -- the installed extension --------------------------------------------------------------------

    def vo(self, name):
        """A submodule of the installed extension, e.g. ``ctx.vo("core.reference")``."""
        return importlib.import_module(f"{self.module}.{name}")

    @property
    def scene(self):
        return self.bpy.context.scene

    # -- messages -----------------------------------------------------------------------------------

    def log(self, message):
        print(f"[bench {self.case or ''}] {message}", flush=True)

    def note(self, message):
        """A sentence stored in the case's JSON (``notes``) and printed; say how a number was obtained."""
        self.notes.append(message)
        self.log(message)

    # -- scene --------------------------------------------------------------------------------------

    def clean_scene(self):
        """Remove every object and datablock a case may have made; the scene's settings go back to what they were
        when the session started (Blender's factory settings), so one case's settings never leak into the next."""
        bpy = self.bpy
        for collection in (
            bpy.data.objects,
            bpy.data.volumes,
            bpy.data.materials,
            bpy.data.cameras,
            bpy.data.lights,
            bpy.data.node_groups,
            bpy.data.images,
            bpy.data.meshes,
            bpy.data.worlds,
        ):
            for item in list(collection):
                if not (collection is bpy.data.images and item.name in ("Render Result", "Viewer Node")):
                    collection.remove(item)
        scene = self.scene
        if self._scene_settings is None:
            self._scene_settings = scene_settings_snapshot(scene)
        restore_scene_settings(scene, self._scene_settings)
        scene.render.engine = "CYCLES"
        scene.render.resolution_x = scene.render.resolution_y = self.resolution
        scene.render.resolution_percentage = 100
        scene.view_settings.view_transform = "Standard"
        scene.view_settings.look = "None"
        scene.view_settings.exposure = 0.0
        scene.view_settings.gamma = 1.0
        scene.camera = None
        return scene

    def import_volume(self, path, **options):
        """Import a volume file through the extension's operator (File › Import › Volume); returns the object."""
        result = self.bpy.ops.voxel_optics.import_volume(filepath=str(path), **options)
        if result != {"FINISHED"}:
            raise RuntimeError(f"importing {path} failed: {result}")
        return self.bpy.context.active_object

    def import_array(self, name, data, affine_mm, **options):
        """Write ``data`` (nx, ny, nz) and its 4×4 index → mm affine to an .npz in the work folder and import it
        through the operator, as a user importing a NumPy file would."""
        path = os.path.join(self.work_dir, f"{name}.npz")
        np.savez(path, volume=np.asarray(data, dtype=np.float32), affine=np.asarray(affine_mm, dtype=np.float64))
        return self.import_volume(path, **options)

    def frame_camera(self, azimuth=30.0, elevation=20.0, orthographic=False):
        """Aim the scene camera at the active volume with the extension's operator (Camera to Volume)."""
        result = self.bpy.ops.voxel_optics.frame_camera(azimuth=azimuth, elevation=elevation, orthographic=orthographic)
        if result != {"FINISHED"}:
            raise RuntimeError(f"frame_camera failed: {result}")
        self.scene.render.resolution_x = self.scene.render.resolution_y = self.resolution
        return self.scene.camera

    def set_transfer_function(self, obj, tf):
        """Store ``tf`` (a core.transfer.TransferFunction of the installed module) on the volume; set_mode rebuilds."""
        obj.data.voxel_optics.transfer_function_json = json.dumps(tf.to_dict())

    def set_mode(self, obj, mode, engine, quality="STANDARD"):
        """The extension's Set Mode operator on ``obj`` (material + the render settings the mode needs)."""
        self.bpy.context.view_layer.objects.active = obj
        result = self.bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, quality=quality)
        if result != {"FINISHED"}:
            raise RuntimeError(f"set_mode({mode}, {engine}) failed: {result}")

    def pixel_centres(self, scene=None):
        """Narrow pixel filters in Cycles and EEVEE (see PIXEL_FILTER_PX)."""
        scene = scene or self.scene
        scene.cycles.pixel_filter_type = "BOX"
        scene.cycles.filter_width = PIXEL_FILTER_PX
        scene.render.filter_size = PIXEL_FILTER_PX

    # -- rendering ----------------------------------------------------------------------------------

    def render_blender(self, scene=None, name=None):
        """Render the scene's camera to a 32-bit EXR and read it back: (RGB float32 (H, W, 3), row 0 at the top,
        wall seconds of the render call). The EXR holds linear values (no view transform)."""
        import OpenImageIO as oiio

        scene = scene or self.scene
        self._counter += 1
        path = os.path.join(self.work_dir, f"{name or 'render'}-{self._counter:04d}.exr")
        scene.render.image_settings.file_format = "OPEN_EXR"
        scene.render.image_settings.color_depth = "32"
        scene.render.filepath = path
        started, cpu_started = time.perf_counter(), time.process_time()
        self.bpy.ops.render.render(write_still=True, scene=scene.name)
        seconds = time.perf_counter() - started
        self.last_cpu_seconds = time.process_time() - cpu_started
        buffer = oiio.ImageBuf(path)
        pixels = buffer.get_pixels(oiio.FLOAT)
        if pixels is None:
            raise RuntimeError(f"reading {path}: {buffer.geterror()}")
        os.remove(path)
        return np.array(pixels[..., :3], dtype=np.float32), seconds

    def core_camera(self, scene=None):
        """The scene camera as a core.camera.Camera, read by the installed extension's adapter.scene_camera."""
        return self.vo("adapter.scene_camera").core_camera(scene or self.scene)

    def reference_inputs(self, obj):
        """The values Blender's material sees for ``obj``, its index → scene matrix, TF and voxel size: what
        core.reference needs to render the same thing.

        The grid is read back from the object's values .vdb (``values_path`` while a pre-classified file is in
        use) by core.vdb.read_vdb, as float32: the extension stores value − the scan's outside value and its
        material adds the offset back, so the values are the data's own, as the TF expects."""
        settings = obj.data.voxel_optics
        path = self.bpy.path.abspath(getattr(settings, "values_path", "") or obj.data.filepath)
        # the extension's own reader: the stored value − offset plus the offset, and a grid written with an index
        # axis reversed (a mirroring affine, core.vdb.mirrored_axis) turned back to the affine's order
        data = np.asarray(self.vo("core.vdb").read_vdb(path, grid_name="density").data, dtype=np.float32)
        offset = float(getattr(settings, "value_offset", 0.0))
        index_to_world = np.array(json.loads(settings.affine_json), dtype=np.float64)
        tf = self.vo("adapter.volume_object").transfer_function(obj)
        return ReferenceInputs(data, index_to_world, tf, float(settings.voxel_size), offset)

    def reference(self, inputs, camera, mode, step_voxels=0.5, **options):
        """core.reference.render of ``inputs`` (ReferenceInputs) → (RGB float64 (H, W, 3), wall seconds).

        The background is black, XRAY's back-light white, as nodes.modes' worlds; ``options`` go to render()."""
        ref = self.vo("core.reference")
        options.setdefault("voxel_size", inputs.voxel_size)
        started, cpu_started = time.perf_counter(), time.process_time()
        result = ref.render(
            inputs.data, inputs.index_to_world, inputs.tf, camera, mode, step_voxels=step_voxels, **options
        )
        seconds = time.perf_counter() - started
        self.last_cpu_seconds = time.process_time() - cpu_started
        return result.image, seconds

    def converged(self, inputs, camera, mode, tol=None, min_step_voxels=None, **options):
        """The ground truth: core.reference.converged (step halved from 1 voxel until the RMSE between successive
        images < tol). Returns (RGB float64 image, info) with info = {tol, step_voxels, rmse_change, converged,
        seconds, how}."""
        ref = self.vo("core.reference")
        tol = self.converge_tol if tol is None else tol
        min_step = self.converge_min_step if min_step_voxels is None else min_step_voxels
        options.setdefault("voxel_size", inputs.voxel_size)
        options.setdefault("empty_space_skipping", True)
        started = time.perf_counter()
        result, step = ref.converged(
            inputs.data,
            inputs.index_to_world,
            inputs.tf,
            camera,
            mode,
            tol=tol,
            step_voxels=1.0,
            min_step_voxels=min_step,
            **options,
        )
        info = {
            "tol": tol,
            "step_voxels": step,
            "rmse_change": result.stats["rmse_change"],
            "converged": result.stats["converged"],
            "seconds": time.perf_counter() - started,
        }
        info["how"] = (
            f"core.reference.converged: step halved from 1 voxel until the RMSE between successive images "
            f"< {tol:g} ({'reached' if info['converged'] else 'NOT reached, stopped'} at "
            f"{step:g} voxel, last change {info['rmse_change']:.1e}; empty-space skipping on, exact)"
        )
        return result.image, info

    # -- measuring and writing ----------------------------------------------------------------------

    @staticmethod
    def errors(image, truth):
        """{'rmse', 'max_error', 'mean_error'} on [0, 1] pixel values (see bench.metrics.errors)."""
        return metrics.errors(image, truth)

    def save_image(self, name, image):
        """Write ``image`` (linear RGB) as an sRGB-encoded 8-bit PNG in the results folder; returns its file name."""
        file_name = f"{name}.png"
        write_png(os.path.join(self.results_dir, file_name), image)
        return file_name

    def save_strip(self, name, items):
        """A PNG of images side by side, items = [(key, linear RGB image, caption)]; returns its file name."""
        from . import plot

        file_name = f"{name}.png"
        plot.image_strip(os.path.join(self.results_dir, file_name), items)
        return file_name

    def plot(self, name, rows, title=None, error_key="rmse"):
        """A speed-against-error plot of ``rows`` (see bench.plot.speed_error_plot); returns its file name or None.
        The runner draws ``<case>.png`` from a case's rows by itself; call this for extra plots."""
        from . import plot

        file_name = f"{name}.png"
        written = plot.speed_error_plot(os.path.join(self.results_dir, file_name), rows, title or name, error_key)
        return file_name if written else None


def reset_to_defaults(settings):
    """property_unset every writable property of an RNA struct defined in Python (scene.cycles): its defaults.
    (property_unset leaves a C-defined struct such as scene.eevee as it is: see scene_settings_snapshot.)"""
    for prop in settings.bl_rna.properties:
        if prop.identifier == "rna_type" or prop.is_readonly or prop.type in ("POINTER", "COLLECTION"):
            continue
        try:
            settings.property_unset(prop.identifier)
        except (TypeError, AttributeError, RuntimeError):
            pass


SCENE_SETTINGS = (
    "render",
    "render.image_settings",
    "cycles",
    "eevee",
    "view_settings",
    "display_settings",
    "voxel_optics",
)
"""The scene's settings structs a render or an operator may change (the world is a datablock: clean scenes
remove it)."""


def _struct(scene, path):
    for name in path.split("."):
        scene = getattr(scene, name, None)
    return scene


def scene_settings_snapshot(scene):
    """The writable plain properties (numbers, flags, enums, strings) of the scene's settings structs, as they are
    now: taken once at the start of a session, restored by restore_scene_settings before each test or case, so
    that what one leaves behind never reaches the next. (property_unset would not do: on a struct defined in C —
    scene.eevee, scene.render — it changes nothing.)"""
    snapshot = {}
    for path in SCENE_SETTINGS:
        struct = _struct(scene, path)
        if struct is None:
            continue
        values = {}
        for prop in struct.bl_rna.properties:
            if prop.identifier == "rna_type" or prop.is_readonly or prop.type in ("POINTER", "COLLECTION"):
                continue
            try:
                value = getattr(struct, prop.identifier)
            except AttributeError:
                continue
            values[prop.identifier] = tuple(value) if getattr(prop, "array_length", 0) else value
        snapshot[path] = values
    return snapshot


def restore_scene_settings(scene, snapshot):
    """Put back what scene_settings_snapshot took (a property that refuses its old value — a context-dependent
    enum — is left as it is)."""
    for path, values in snapshot.items():
        struct = _struct(scene, path)
        if struct is None:
            continue
        for name, value in values.items():
            try:
                now = getattr(struct, name)
                if (tuple(now) != tuple(value)) if isinstance(value, tuple) else (now != value):
                    setattr(struct, name, value)
            except (TypeError, AttributeError, ValueError, RuntimeError):
                pass


def srgb_encode(linear):
    linear = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1.0 / 2.4) - 0.055)


def write_png(path, image):
    """Linear RGB (H, W, 3) → sRGB 8-bit PNG with OpenImageIO (no matplotlib needed)."""
    import OpenImageIO as oiio

    pixels = np.ascontiguousarray(np.round(srgb_encode(image[..., :3]) * 255.0).astype(np.uint8))
    height, width = pixels.shape[:2]
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise RuntimeError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
    out.open(path, oiio.ImageSpec(width, height, 3, oiio.UINT8))
    out.write_image(pixels)
    out.close()
