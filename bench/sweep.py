"""The standard speed-against-error sweep of one volume in one optical mode, across every built-in renderer.

Renderers (the ``renderer`` field of a row) and their settings axes:

  reference        core.reference (numpy float64) over step sizes (voxels); empty-space skipping on (exact)
  cycles           Cycles, biased ray marching (cycles.volume_biased = True, as nodes.modes sets it):
                   one curve per cycles.volume_step_rate, points over cycles.samples
  cycles-unbiased  Cycles' default unbiased null-scattering path (volume_biased = False), our material,
                   over samples
  eevee            EEVEE: one curve per volumetric_tile_size, points over volumetric_samples (slices);
                   render (TAA) samples fixed, first-render shader compilation excluded (warm-up render)
  baseline         what a user builds by hand: File › Import › OpenVDB of the same .vdb, a Principled Volume
                   whose Density (and Emission Strength) are fed from the grid through the same transfer
                   function, and Blender's default render settings (unbiased, step rate 1, adaptive
                   sampling, denoising) — over samples. EMISSION_ABSORPTION only.
  blender-default  the literal default: the same .vdb imported, Blender's default volume material
                   (Principled Volume, density = grid value, grey scattering), default world and light,
                   default settings but the sample count. No transfer function: shows what a user gets
                   without the extension. EMISSION_ABSORPTION only; one render.

Our renders and the baseline use a 0.01-px box pixel filter (context.PIXEL_FILTER_PX) so that all estimate the
pixel-centre image the reference computes; that is the only default the baseline does not keep (with the
resolution and the sample count). Our Cycles renders also turn adaptive sampling off (samples mean samples).
"""

import os

import numpy as np

from . import context as bench_context

FULL = {
    "reference_steps": (2.0, 1.0, 0.5, 0.25),
    "cycles": {2.0: (4, 16, 64), 1.0: (4, 16), 0.5: (4,)},
    "cycles_unbiased": (4, 64),
    "eevee_taa": 8,
    "eevee": {"8": (64,), "2": (32, 128)},
    "baseline": (16, 64, 256),
    "blender_default": 64,
}
QUICK = {
    "reference_steps": (2.0, 1.0),
    "cycles": {2.0: (4, 16), 1.0: (4,)},
    "cycles_unbiased": (),
    "eevee_taa": 2,
    "eevee": {"2": (32,)},
    "baseline": (16,),
    "blender_default": 0,
}
LIGHT = {  # the analytic cases' secondary modes (XRAY, EMISSION): fewer settings, no baseline
    "reference_steps": (2.0, 1.0, 0.5),
    "cycles": {2.0: (4, 16), 1.0: (4, 16)},
    "cycles_unbiased": (),
    "eevee_taa": 4,
    "eevee": {"2": (64,)},
    "baseline": (),
    "blender_default": 0,
}
LIGHT_QUICK = {
    "reference_steps": (1.0,),
    "cycles": {1.0: (4,)},
    "cycles_unbiased": (),
    "eevee_taa": 2,
    "eevee": {},
    "baseline": (),
    "blender_default": 0,
}

DEFAULT_WORLD_GREY = 0.050876088  # Blender's startup world colour (linear)
DEFAULT_LIGHT = {"energy": 1000.0, "location": (4.0762, 1.0055, 5.9039), "radius": 0.1}  # startup "Light"


def config(ctx, secondary=False):
    if secondary:
        return LIGHT_QUICK if ctx.quick else LIGHT
    return QUICK if ctx.quick else FULL


def _row(ctx, mode, renderer, curve, setting, params, seconds, err, **extra):
    row = {
        "case": ctx.case,
        "mode": mode,
        "renderer": renderer,
        "curve": curve,
        "setting": setting,
        "params": params,
        "seconds": seconds,
        "cpu_seconds": ctx.last_cpu_seconds,
        **err,
        "load_average": round(os.getloadavg()[0], 2),
    }
    row.update(extra)
    ctx.log(
        f"{mode[:8]:8s} {renderer:16s} {setting:34s} {seconds:7.2f} s (cpu {ctx.last_cpu_seconds or 0:6.1f} s)"
        f"  RMSE {err['rmse']:.2e}  max {err['max_error']:.2e}"
    )
    return row


class _Best:
    """Keeps the lowest-RMSE image per renderer (for the case's picture strip)."""

    def __init__(self):
        self.images = {}

    def offer(self, renderer, image, rmse, setting):
        if renderer not in self.images or rmse < self.images[renderer][1]:
            self.images[renderer] = (image, rmse, setting)


def speed_vs_error(ctx, obj, mode="EMISSION_ABSORPTION", secondary=False, renderers=None, strip=True, truth=None):
    """Run the sweep on ``obj`` (a Voxel Optics volume in ctx.scene with its camera set); returns rows.

    ``renderers`` limits the sweep to some of the renderer names above; ``secondary`` uses the lighter
    settings of the analytic cases' extra modes. Saves ``<case>_<mode>_renders.png`` (truth, then the
    most accurate image of each renderer, and the error map of the best Blender render) when ``strip``.
    ``truth``: (image, info) of ctx.converged, when the caller has it already.
    """
    cfg = config(ctx, secondary)
    want = set(renderers or ("reference", "cycles", "cycles-unbiased", "eevee", "baseline", "blender-default"))
    if mode != "EMISSION_ABSORPTION":
        want -= {"baseline", "blender-default"}
    scene = ctx.scene
    inputs = ctx.reference_inputs(obj)
    camera = ctx.core_camera(scene)
    truth, info = truth if truth is not None else ctx.converged(inputs, camera, mode)
    ctx.note(
        f"{mode}: ground truth {info['how']}; {info['seconds']:.1f} s, {inputs.data.shape} voxels, "
        f"{camera.resolution_x}×{camera.resolution_y} px"
    )
    if truth.max() - truth.min() < 0.05:
        ctx.note(
            f"WARNING {mode}: the ground truth is nearly flat (range {truth.min():.3f}…{truth.max():.3f}): "
            "errors against it say little"
        )
    # Blender's volumes follow Blender's boundary rule (values blend toward the grid's background past the last
    # voxel centres, docs/CONVENTIONS.md): they are measured against the reference under that rule, at the step
    # the ground truth converged at; the reference's own rows against the marchers' rule
    blender_truth, _ = ctx.reference(
        inputs, camera, mode, step_voxels=info["step_voxels"], outside=inputs.value_offset, empty_space_skipping=True
    )
    # Cycles 5.1+ also moves every volume object by up to 0.001 object units (compat.cycles_volume_offset) and its
    # volume reaches one voxel of background further on each axis's high side (compat.cycles_volume_reach): its
    # rows are measured against the reference where Cycles puts our object's grid and where its volume ends (the
    # baseline's object is named otherwise)
    compat = ctx.vo("compat")
    shift = np.array(compat.cycles_volume_offset(obj), dtype=np.float64)
    reach = compat.cycles_volume_reach()
    cycles_truth = blender_truth
    if np.any(shift) or reach is not None:
        moved = np.array(inputs.index_to_world, dtype=np.float64)
        moved[:3, 3] += shift
        cycles_inputs = type(inputs)(inputs.data, moved, inputs.tf, inputs.voxel_size, inputs.value_offset)
        cycles_truth, _ = ctx.reference(
            cycles_inputs, camera, mode, step_voxels=info["step_voxels"], outside=inputs.value_offset,
            empty_space_skipping=True, reach=reach or ctx.vo("core.reference").BLEND_REACH,
        )  # fmt: skip
        ctx.note(
            f"{mode}: Cycles' rows against the reference moved by Cycles' volume offset {shift.round(6).tolist()}, "
            f"ending {reach} voxels past the first and last voxel centres"
        )
    truths = {"reference": truth, "cycles": cycles_truth, "cycles-unbiased": cycles_truth}
    ctx.note(
        f"{mode}: Cycles and EEVEE rows against the reference under Blender's boundary rule (outside = "
        f"{inputs.value_offset:g}, RMSE {ctx.errors(blender_truth, truth)['rmse']:.1e} from the clamp-to-edge truth)"
    )
    rows, best = [], _Best()
    best.offer("truth", truth, 0.0, f"converged, step {info['step_voxels']:g} voxel")

    def measure(renderer, curve, setting, params, image, seconds, **extra):
        err = ctx.errors(image, truths.get(renderer, blender_truth))
        best.offer(renderer, image, err["rmse"], setting)
        rows.append(_row(ctx, mode, renderer, curve, setting, params, seconds, err, **extra))

    if "reference" in want:
        finer = [step for step in cfg["reference_steps"] if step <= info["step_voxels"]]
        if finer:
            ctx.note(
                f"{mode}: reference steps {', '.join(f'{s:g}' for s in finer)} voxel not listed: the ground truth "
                f"itself is the reference at {info['step_voxels']:g} voxel"
            )
        for step in (s for s in cfg["reference_steps"] if s > info["step_voxels"]):
            image, seconds = ctx.reference(inputs, camera, mode, step_voxels=step, empty_space_skipping=True)
            measure("reference", "numpy float64", f"step={step:g} voxel", {"step_voxels": step}, image, seconds)

    def render_and_measure(renderer, name, curve, setting, params):
        image, seconds = ctx.render_blender(name=name)
        measure(renderer, curve, setting, params, image, seconds)

    def sweep(renderer, name, grid, apply):
        """Render and measure each (outer, inner) of ``grid`` ({outer: [inner, …]}); ``apply`` sets the scene up
        and returns (curve, setting, params)."""
        for outer, inners in grid.items():
            for inner in inners:
                render_and_measure(renderer, name, *apply(outer, inner))

    def cycles_ready():
        ctx.set_mode(obj, mode, "CYCLES")
        ctx.pixel_centres()
        scene.cycles.use_adaptive_sampling = False

    if "cycles" in want and cfg["cycles"]:
        cycles_ready()
        ctx.render_blender(name="warmup")  # kernel and scene-sync warm-up, not timed

        def cycles_setting(rate, samples):
            scene.cycles.samples, scene.cycles.volume_step_rate = samples, rate
            params = {"samples": samples, "volume_step_rate": rate, "volume_biased": True}
            return f"step_rate={rate:g}", f"samples={samples} step_rate={rate:g}", params

        sweep("cycles", "cycles", cfg["cycles"], cycles_setting)

    if "cycles-unbiased" in want and cfg["cycles_unbiased"]:
        cycles_ready()
        scene.cycles.volume_biased = False
        scene.cycles.volume_step_rate = 1.0
        for samples in cfg["cycles_unbiased"]:
            scene.cycles.samples = samples
            settings = {"samples": samples, "volume_biased": False}
            label = f"samples={samples} unbiased"
            render_and_measure("cycles-unbiased", "unbiased", "null scattering", label, settings)

    if "eevee" in want and cfg["eevee"]:
        ctx.set_mode(obj, mode, "EEVEE")
        ctx.pixel_centres()
        scene.eevee.taa_render_samples = 1
        _, warmup = ctx.render_blender(name="eevee-warmup")  # shader compilation, not timed
        ctx.note(f"{mode}: EEVEE warm-up render (shader compilation) took {warmup:.1f} s, excluded from its times")
        taa = cfg["eevee_taa"]
        scene.eevee.taa_render_samples = taa

        def eevee_setting(tile, slices):
            scene.eevee.volumetric_tile_size, scene.eevee.volumetric_samples = tile, slices
            params = {"volumetric_samples": slices, "volumetric_tile_size": tile, "taa_render_samples": taa}
            return f"tile={tile}", f"slices={slices} tile={tile} taa={taa}", params

        sweep("eevee", "eevee", cfg["eevee"], eevee_setting)

    if ("baseline" in want and cfg["baseline"]) or ("blender-default" in want and cfg["blender_default"]):
        naive = NaiveScene(ctx, obj, inputs)
        try:
            if "baseline" in want:
                naive.hand_wired()
                for samples in cfg["baseline"]:
                    scene.cycles.samples = samples
                    image, seconds = ctx.render_blender(name="baseline")
                    measure(
                        "baseline",
                        "defaults",
                        f"samples={samples} (Blender defaults)",
                        {
                            "samples": samples,
                            "volume_biased": False,
                            "adaptive_sampling": True,
                            "denoising": scene.cycles.use_denoising,
                            "material": "Principled Volume + TF",
                        },
                        image,
                        seconds,
                    )
            if "blender-default" in want and cfg["blender_default"]:
                naive.default_material()
                scene.cycles.samples = cfg["blender_default"]
                image, seconds = ctx.render_blender(name="blender-default")
                measure(
                    "blender-default",
                    "defaults",
                    f"samples={cfg['blender_default']} (default material)",
                    {
                        "samples": cfg["blender_default"],
                        "material": "Blender's default volume material",
                        "world": "default grey",
                        "light": "default point light",
                    },
                    image,
                    seconds,
                )
        finally:
            naive.restore()

    if strip:
        items = [
            (name, image, f"{name}\n{setting}" + (f"\nRMSE {rmse:.1e}" if name != "truth" else ""))
            for name, (image, rmse, setting) in best.images.items()
        ]
        blender = [(rmse, name) for name, (_, rmse, _) in best.images.items() if name not in ("truth", "reference")]
        if blender:
            rmse, name = min(blender)
            error = np.abs(np.clip(best.images[name][0], 0, 1) - np.clip(truth, 0, 1)).max(axis=2)
            items.append(
                (
                    "error",
                    np.repeat(np.clip(10.0 * error, 0, 1)[..., None], 3, axis=2),
                    f"|{name} − truth| × 10\n(max over RGB)",
                )
            )
        picture = ctx.save_strip(f"{ctx.case}_{mode.lower()}_renders", items)
        for row in rows:
            row.setdefault("picture", picture)
    return rows


class NaiveScene:
    """The user's hand-made set-up beside the extension's: the same .vdb through Blender's own OpenVDB import."""

    def __init__(self, ctx, obj, inputs):
        self.ctx, self.obj, self.inputs = ctx, obj, inputs
        bpy = ctx.bpy
        self.scene = ctx.scene
        self.saved_world = self.scene.world
        obj.hide_render = True
        path = bpy.path.abspath(getattr(obj.data.voxel_optics, "values_path", "") or obj.data.filepath)
        before = set(bpy.data.objects)
        result = bpy.ops.object.volume_import(
            filepath=path,
            directory=os.path.dirname(path),
            files=[{"name": os.path.basename(path)}],
            align="WORLD",
            location=(0.0, 0.0, 0.0),
        )
        made = [o for o in bpy.data.objects if o not in before]
        if result != {"FINISHED"} or len(made) != 1:
            raise RuntimeError(f"File › Import › OpenVDB of {path} failed: {result}")
        self.naive = made[0]
        self.extra = []

    def _blender_defaults(self):
        """Blender's default render settings (Cycles, CPU), then only the pixel filter and resolution set."""
        scene, ctx = self.scene, self.ctx
        bench_context.reset_to_defaults(scene.cycles)
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        ctx.pixel_centres()

    def hand_wired(self):
        """A Principled Volume fed from the grid through the same TF: Density = Emission Strength = σ, Emission Colour =
        TF colour, Colour (scattering albedo) black: emission–absorption, as a careful user would wire it by hand."""
        bpy, ctx = self.ctx.bpy, self.ctx
        transfer = ctx.vo("nodes.transfer")
        material = bpy.data.materials.new("Baseline Principled Volume")
        tree = material.node_tree
        tree.nodes.clear()
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        principled = tree.nodes.new("ShaderNodeVolumePrincipled")
        info = tree.nodes.new("ShaderNodeVolumeInfo")
        tf_node = tree.nodes.new("ShaderNodeGroup")
        tf_node.node_tree = transfer.build_transfer_group(self.inputs.tf, "CYCLES")
        ext = tree.nodes.new("ShaderNodeGroup")
        ext.node_tree = transfer.build_extinction_group()
        ext.inputs["Reference Length"].default_value = self.inputs.tf.unit_distance_voxels * self.inputs.voxel_size
        links = tree.links
        if self.inputs.value_offset:  # the .vdb holds value − offset (see Context.reference_inputs): add it back
            to_values = tree.nodes.new("ShaderNodeMath")
            to_values.operation = "ADD"
            to_values.inputs[1].default_value = self.inputs.value_offset
            links.new(info.outputs["Density"], to_values.inputs[0])
            links.new(to_values.outputs[0], tf_node.inputs["Value"])
        else:
            links.new(info.outputs["Density"], tf_node.inputs["Value"])
        links.new(tf_node.outputs["Thickness"], ext.inputs["Thickness"])
        links.new(ext.outputs["Extinction"], principled.inputs["Density"])
        links.new(ext.outputs["Extinction"], principled.inputs["Emission Strength"])
        links.new(tf_node.outputs["Color"], principled.inputs["Emission Color"])
        principled.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        principled.inputs["Absorption Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        principled.inputs["Density Attribute"].default_value = ""  # the socket, not the grid, gives the density
        links.new(principled.outputs["Volume"], out.inputs["Volume"])
        self._assign(material)
        self.scene.world = self.saved_world  # the mode's world (black for emission–absorption)
        self._blender_defaults()

    def default_material(self):
        """Blender's default volume material (what Material › New gives a Volume object), default world and light."""
        bpy = self.ctx.bpy
        material = bpy.data.materials.new("Blender default volume material")
        tree = material.node_tree
        tree.nodes.clear()
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        principled = tree.nodes.new("ShaderNodeVolumePrincipled")  # defaults: grey, density 1 × grid "density"
        tree.links.new(principled.outputs["Volume"], out.inputs["Volume"])
        self._assign(material)
        world = bpy.data.worlds.new("Blender default world")
        background = world.node_tree.nodes.get("Background")
        background.inputs["Color"].default_value = (DEFAULT_WORLD_GREY,) * 3 + (1.0,)
        self.scene.world = world
        light_data = bpy.data.lights.new("Blender default light", "POINT")
        light_data.energy = DEFAULT_LIGHT["energy"]
        light_data.shadow_soft_size = DEFAULT_LIGHT["radius"]
        light = bpy.data.objects.new("Blender default light", light_data)
        light.location = DEFAULT_LIGHT["location"]
        self.scene.collection.objects.link(light)
        self.extra += [light, world]
        self._blender_defaults()

    def _assign(self, material):
        data = self.naive.data
        if data.materials:
            data.materials[0] = material
        else:
            data.materials.append(material)

    def restore(self):
        bpy = self.ctx.bpy
        self.scene.world = self.saved_world
        for item in self.extra:
            if isinstance(item, bpy.types.Object):
                bpy.data.objects.remove(item)
            else:
                bpy.data.worlds.remove(item)
        bpy.data.objects.remove(self.naive)
        self.obj.hide_render = False
