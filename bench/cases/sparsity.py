"""Bench case "sparsity": what modelling only what the scene needs (issue 8) buys, per dataset.

For each volume in ../shared/data/volumes/ under a realistic preset:

- TF sparsity: active voxels before/after, the time of the per-volume cell ranges and of the per-TF
  mask (what a TF edit costs), the .vdb file size and OpenVDB's grid.memUsage() before (the plain
  write_vdb every import does today) and after (write_vdb with the active mask);
- the reference renderer (core.reference, float64 numpy) at ``size``² in EMISSION_ABSORPTION:
  truth = level 0 at step ¼ voxel (and a pixel-filtered truth, 3×3 supersampled: a level of detail
  is a low-pass, so it is closer to an anti-aliased image than to point samples); baseline = level 0 on the original
  array, steps ½, 1, 2 voxels
  (its time-against-error curve); then the masked level 0 (must equal the baseline to 1e-6) and
  each level of detail (masked) at step ½ of its own voxels — time, RMSE against the truth, and the
  speed-up at equal error over the baseline curve (bench.metrics); and the reference's own
  macrocell skipping on the masked array. The reference's cost is per step and per ray, so the
  mask alone does not speed it up (Blender's does: the topology);
- optionally Blender Cycles (bpy, CPU): the plain and the sparse .vdb rendered with the same
  material and seed, time and the RMSE between them next to the RMSE between two seeds of the
  plain file (the noise floor).

Plugin interface: NAME and run(ctx) -> rows (a list of dicts). ``ctx`` is read defensively:
ctx.quick (smaller renders, fewer datasets' LOD levels), ctx.data_dir, ctx.tmp_dir,
ctx.cycles (bool: run the Cycles comparison). Standalone:
``.venv/bin/python bench/cases/sparsity.py [--quick] [--cycles] [--json out.json]``.
"""

import json
import os
import sys
import tempfile
import time

import numpy as np

NAME = "sparsity"

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DATA_DIR = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
S = 0.001  # scene units per mm (Blender's metre scene)


def _package():
    """The project's core modules by name, imported from the source tree (tools/source_package.py)."""
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import source_package

    names = ("io", "lod", "prepare", "reference", "sparsity", "transfer", "vdb", "camera", "volume")
    return dict(zip(names, source_package.modules(*(f"core.{name}" for name in names))))


# -- datasets and their presets -------------------------------------------------------------------------


def dataset_tf(name, volume, core):
    """(tf, description) of the realistic preset for each shared dataset."""
    transfer = core["transfer"]
    data = volume.data
    if name.startswith("ct_"):
        return transfer.preset("ct_bone"), "ct_bone (HU)"
    if name.startswith("mri_"):
        window = transfer.percentile_window(data)
        return transfer.preset("mri_t1_head", window), f"mri_t1_head, percentile window {window}"
    if name.startswith("microscopy_"):
        window = transfer.percentile_window(data)
        return transfer.preset("microscopy_green", window), f"microscopy_green, percentile window {window}"
    if name.startswith("protein_potential"):
        return transfer.preset("potential_shells", (-1.0, 1.0)), "potential_shells at ±1 kT/e"
    # a density map: grey ramp from the 1σ contour (mean + 1 sd, the usual display level) to the 99.5 percentile
    sample = np.asarray(data, dtype=np.float64)
    lo = float(sample.mean() + sample.std())
    hi = transfer.percentile_window(data, 1.0, 99.5)[1]
    return transfer.preset("grey_ramp", (lo, hi)), f"grey_ramp over ({lo:.3g}, {hi:.3g}) (1σ contour upward)"


def datasets(data_dir=DATA_DIR):
    names = sorted(f for f in os.listdir(data_dir) if not f.startswith(".")) if os.path.isdir(data_dir) else []
    return [os.path.join(data_dir, f) for f in names]


def scene_scale(volume):
    """Scene units per mm so that OpenVDB accepts the voxels (Å / µm data need more than 0.001)."""
    spacing = float(np.min(volume.spacing))
    scale = S
    while spacing * scale < 1e-4:
        scale *= 1000.0
    return scale


def orbit_camera(volume, core, size, scale):
    centre = volume.corners_mm().mean(axis=0) * scale
    diagonal = float(np.linalg.norm(volume.extent_mm())) * scale
    return core["camera"].Camera.orbit(
        centre,
        1.9 * diagonal,
        30,
        20,
        resolution_x=size,
        resolution_y=size,
        clip_start=1e-3 * diagonal,
        clip_end=10 * diagonal,
    )


# -- measurements -----------------------------------------------------------------------------------------


def measure_sparsity(volume, tf, core, tmp_dir, scale, levels=(1, 2)):
    """Mask timings (per volume: cell ranges; per TF edit: the mask), active voxels, .vdb size and memUsage
    before (the import's write today) and after (write_prepared); returns (row, Sparsity, files)."""
    sparsity = core["sparsity"]
    started = time.perf_counter()
    ranges = sparsity.CellRanges(volume.data)
    ranges_seconds = time.perf_counter() - started
    times = []
    for _ in range(3):
        started = time.perf_counter()
        found = sparsity.tf_sparsity(volume.data, tf, ranges=ranges, prefer=volume.outside_value())
        times.append(time.perf_counter() - started)
    files = write_files(volume, tf, core, tmp_dir, scale, levels)
    plain, sparse = files["plain"][4], files["sparse"][4]
    row = {
        "voxels": int(volume.data.size),
        "background": found.background,
        "outside_value": volume.outside_value(),
        "zero_interval": None if found.interval is None else list(found.interval),
        "active_mask": found.active_count,
        "active_fraction": found.active_fraction,
        "ranges_seconds": ranges_seconds,
        "mask_seconds": min(times),
        "active_before": plain["active_voxel_count"],
        "vdb_bytes_before": plain["file_bytes"],
        "mem_bytes_before": plain["mem_bytes"],
        "write_seconds_before": plain["seconds"],
        "active_after": sparse["active_voxel_count"],
        "vdb_bytes_after": sparse["file_bytes"],
        "mem_bytes_after": sparse["mem_bytes"],
        "write_seconds_after": sparse["seconds"],
        "prepare_seconds": sparse["prepare_seconds"],
        "lod_files": {
            name: {k: files[name][4][k] for k in ("active_voxel_count", "file_bytes", "mem_bytes")}
            for name in files
            if name.startswith("lod")
        },
    }
    return row, found, files


def _timed(render, repeat):
    """The render of the fastest of ``repeat`` runs (stats['seconds'] its time)."""
    best = None
    for _ in range(max(1, repeat)):
        result = render()
        if best is None or result.stats["seconds"] < best.stats["seconds"]:
            best = result
    return best


def measure_renders(volume, tf, found, core, size, scale, max_level=3, repeat=2):
    """Reference renders: truth, baseline curve, the masked level 0 and each LOD level; speed-up at equal error."""
    from bench import metrics

    reference, lod, sparsity = core["reference"], core["lod"], core["sparsity"]
    base_render = reference.render

    class _Reference:
        @staticmethod
        def render(*args, **kwargs):
            return _timed(lambda: base_render(*args, **kwargs), repeat)

    reference = _Reference
    camera = orbit_camera(volume, core, size, scale)
    to_scene = np.diag([scale, scale, scale, 1.0])
    matrix = to_scene @ volume.affine
    mode = "EMISSION_ABSORPTION"
    truth = base_render(volume.data, matrix, tf, camera, mode, step_voxels=0.25)
    # the pixel-filtered truth: 3×3 supersampled (box filter), what an anti-aliased image converges to
    fine_camera = orbit_camera(volume, core, 3 * size, scale)
    fine = base_render(volume.data, matrix, tf, fine_camera, mode, step_voxels=0.25).image
    filtered = fine.reshape(size, 3, size, 3, 3).mean(axis=(1, 3))
    rows = []
    baseline = []
    _last_images = {}
    for step in (0.5, 1.0, 2.0):
        result = reference.render(volume.data, matrix, tf, camera, mode, step_voxels=step)
        _last_images[f"baseline step {step}"] = result.image
        error = metrics.errors(result.image, truth.image)["rmse"]
        baseline.append((result.stats["seconds"], error))
        rows.append(
            {
                "config": f"baseline level 0, step {step}",
                "level": 0,
                "step_voxels": step,
                "seconds": result.stats["seconds"],
                "rmse": error,
                "samples": result.stats["samples"],
                "rmse_filtered": metrics.errors(result.image, filtered)["rmse"],
            }
        )
    masked0 = volume.data if found.background is None else sparsity.masked(volume.data, found.mask, found.background)
    candidates = [("level 0 sparse, step 0.5", 0, masked0, volume.affine, tf, 0.5)]
    levels = lod.build_pyramid(volume.data, volume.affine, levels=max_level)
    for level in levels[1:]:
        level_tf = lod.tf_for_level(tf, lod.spacing_ratio(level, volume.affine))
        part = sparsity.tf_sparsity(level.data, level_tf)
        data = level.data if part.background is None else sparsity.masked(level.data, part.mask, part.background)
        candidates.append(
            (f"LOD {level.level} {tuple(level.shape)} sparse, step 0.5", level.level, data, level.affine, level_tf, 0.5)
        )
    for label, level, data, affine, level_tf, step in candidates:
        result = reference.render(data, to_scene @ affine, level_tf, camera, mode, step_voxels=step)
        _last_images[label] = result.image
        error = metrics.errors(result.image, truth.image)["rmse"]
        speed = metrics.speedup_at_equal_error(result.stats["seconds"], error, baseline)
        rows.append(
            {
                "config": label,
                "level": level,
                "step_voxels": step,
                "seconds": result.stats["seconds"],
                "rmse": error,
                "samples": result.stats["samples"],
                "speedup_at_equal_error": speed,
                "rmse_filtered": metrics.errors(result.image, filtered)["rmse"],
            }
        )
    # the reference's own empty-space skipping (macrocells; their setup included) on the masked array
    skip = base_render(masked0, matrix, tf, camera, mode, step_voxels=0.5, empty_space_skipping=True)
    rows.append(
        {
            "config": "level 0 sparse + reference macrocell skipping (setup included), step 0.5",
            "level": 0,
            "step_voxels": 0.5,
            "rmse_filtered": metrics.errors(skip.image, filtered)["rmse"],
            "seconds": skip.stats["seconds"],
            "rmse": metrics.errors(skip.image, truth.image)["rmse"],
            "samples": skip.stats["samples"],
        }
    )
    unchanged = float(np.abs(_last_images["level 0 sparse, step 0.5"] - _last_images["baseline step 0.5"]).max())
    chosen = {
        quality: core["lod"].choose_level(
            volume.shape, matrix, camera, lod.level_geometry(volume.shape, volume.affine), quality
        )[0]
        for quality in ("DRAFT", "STANDARD", "FINAL")
    }
    return {
        "size": size,
        "truth_seconds": truth.stats["seconds"],
        "rows": rows,
        "sparse_vs_plain_max_abs": unchanged,
        "chosen_level": chosen,
    }


# -- Blender (Cycles, EEVEE) ----------------------------------------------------------------------------


def _blender_camera(bpy, camera):
    from mathutils import Matrix

    data = bpy.data.cameras.new("bench_cam")
    data.type = camera.type
    data.lens, data.sensor_width, data.sensor_height = camera.lens_mm, camera.sensor_width_mm, camera.sensor_height_mm
    data.sensor_fit, data.ortho_scale = camera.sensor_fit, camera.ortho_scale
    data.shift_x, data.shift_y = camera.shift_x, camera.shift_y
    data.clip_start, data.clip_end = camera.clip_start, camera.clip_end
    obj = bpy.data.objects.new("bench_cam", data)
    obj.matrix_world = Matrix(camera.matrix_world.tolist())
    return obj


def blender_render(
    vdb_path, tf, camera, voxel_size_scene, samples=16, seed=0, value_offset=0.0, engine="CYCLES", depth_range=None
):
    """(image (H, W, 3), seconds) of Cycles (CPU) or EEVEE rendering the .vdb with the EMISSION_ABSORPTION
    material of nodes.modes (Volume Info density + value offset → TF → extinction; Absorption + Emission),
    with the import's volume settings (full precision, no clipping). Seconds: bpy.ops.render.render (file
    load, sync and render)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    from voxel_optics.nodes import transfer as node_transfer  # imports bpy: only here

    scene = bpy.context.scene
    volume = bpy.data.volumes.new("bench")
    volume.filepath = vdb_path
    volume.render.precision = "FULL"
    volume.render.clipping = 0.0
    volume.grids.load()
    obj = bpy.data.objects.new("bench", volume)
    scene.collection.objects.link(obj)
    material = bpy.data.materials.new("bench")
    tree = material.node_tree
    tree.nodes.clear()
    nodes, links = tree.nodes, tree.links
    info = nodes.new("ShaderNodeVolumeInfo")
    to_data = nodes.new("ShaderNodeMath")
    to_data.operation = "ADD"
    to_data.inputs[1].default_value = float(value_offset)
    group = nodes.new("ShaderNodeGroup")
    group.node_tree = node_transfer.build_transfer_group(tf, engine)
    ext = nodes.new("ShaderNodeGroup")
    ext.node_tree = node_transfer.build_extinction_group()
    ext.inputs["Reference Length"].default_value = tf.unit_distance_voxels * voxel_size_scene
    absorb = nodes.new("ShaderNodeVolumeAbsorption")
    absorb.inputs["Color"].default_value = (0, 0, 0, 1)
    emit = nodes.new("ShaderNodeEmission")
    add = nodes.new("ShaderNodeAddShader")
    out = nodes.new("ShaderNodeOutputMaterial")
    links.new(info.outputs["Density"], to_data.inputs[0])
    links.new(to_data.outputs[0], group.inputs["Value"])
    links.new(group.outputs["Thickness"], ext.inputs["Thickness"])
    links.new(ext.outputs["Extinction"], absorb.inputs["Density"])
    links.new(ext.outputs["Extinction"], emit.inputs["Strength"])
    links.new(group.outputs["Color"], emit.inputs["Color"])
    links.new(emit.outputs[0], add.inputs[0])
    links.new(absorb.outputs[0], add.inputs[1])
    links.new(add.outputs[0], out.inputs["Volume"])
    volume.materials.append(material)
    cam = _blender_camera(bpy, camera)
    scene.collection.objects.link(cam)
    scene.camera = cam
    world = bpy.data.worlds.new("bench")
    background = world.node_tree.nodes.get("Background") if world.node_tree else None
    if background is not None:
        background.inputs["Color"].default_value = (0, 0, 0, 1)
    world.color = (0, 0, 0)
    scene.world = world
    scene.render.resolution_x, scene.render.resolution_y = camera.resolution_x, camera.resolution_y
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    if engine == "CYCLES":
        scene.render.engine = "CYCLES"
        cycles = scene.cycles
        cycles.device, cycles.samples, cycles.seed = "CPU", samples, seed
        cycles.use_denoising = False
        cycles.volume_biased = True
        cycles.volume_step_rate = 1.0
        cycles.volume_bounces = cycles.max_bounces = 0
        cycles.use_adaptive_sampling = False
    else:
        scene.render.engine = "BLENDER_EEVEE"
        eevee = scene.eevee
        eevee.volumetric_samples, eevee.volumetric_tile_size = 128, "2"
        eevee.use_volume_custom_range = True
        eevee.volumetric_start, eevee.volumetric_end = depth_range or (camera.clip_start, camera.clip_end)
        eevee.taa_render_samples = samples
    path = os.path.join(os.path.dirname(vdb_path), f"render_{engine}_{os.path.basename(vdb_path)}_{seed}.exr")
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = path
    started = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    seconds = time.perf_counter() - started
    import OpenImageIO as oiio

    pixels = oiio.ImageBuf(path).get_pixels(oiio.FLOAT)
    return np.asarray(pixels)[..., :3].astype(np.float64), seconds


def _depth_range(volume, camera, scale):
    corners = volume.corners_mm() * scale
    local = (corners - camera.location) @ camera.rotation
    depth = -local[:, 2]
    near = max(float(depth.min()), camera.clip_start)
    return near, max(float(depth.max()), near + 1e-6)


def write_files(volume, tf, core, tmp_dir, scale, levels=(1, 2)):
    """The .vdb files Blender compares: {name: (path, tf, mean spacing mm, value offset, report)}.

    'plain'  what the import writes today: values − the scan's outside value, background 0 (voxels
             exactly at the outside value inactive), every other voxel active;
    'sparse' core.vdb.write_prepared of core.prepare.prepare(volume, tf, 'EMISSION_ABSORPTION'): the
             same offset when the TF is zero there, inactive voxels 0;
    'lod<l>' the same for pyramid level l (prepare(level=l)).
    """
    prepare, vdb, volume_mod = core["prepare"], core["vdb"], core["volume"]
    files = {}
    offset = volume.outside_value()
    relative = volume_mod.Volume(
        np.asarray(volume.data, dtype=np.float32) - np.float32(offset),
        volume.affine,
        volume.name,
        volume.units,
        volume.modality,
    )
    path = os.path.join(tmp_dir, "plain.vdb")
    files["plain"] = (path, tf, volume.mean_spacing, offset, vdb.write_vdb(relative, path, scene_units_per_mm=scale))
    cache = {}
    for level in (0,) + tuple(levels):
        prepared = prepare.prepare(
            volume, tf, "EMISSION_ABSORPTION", level=level, scene_units_per_mm=scale, cache=cache
        )
        if prepared.level != level:
            continue
        name = "sparse" if level == 0 else f"lod{level}"
        path = os.path.join(tmp_dir, f"{name}.vdb")
        report = vdb.write_prepared(prepared, path)
        report["prepare_seconds"] = prepared.report["seconds"]["total"]
        report["active_fraction"] = prepared.report["active_fraction"]
        files[name] = (
            path,
            prepared.tf,
            float(np.mean(np.linalg.norm(prepared.affine[:3, :3], axis=0))),
            prepared.value_offset,
            report,
        )
    return files


def measure_blender(volume, tf, core, tmp_dir, size, scale, samples=32, engine="CYCLES", levels=(1, 2), files=None):
    """Blender on 'plain', 'sparse' and the LOD files of :func:`write_files`: seconds (the faster of two
    seeds), RMSE sparse vs plain at the same seed next to the noise floor (seed 0 vs 1 of each), and each
    level's RMSE vs the seed-averaged level-0 image."""
    files = files or write_files(volume, tf, core, tmp_dir, scale, levels)
    camera = orbit_camera(volume, core, size, scale)
    depth_range = _depth_range(volume, camera, scale)

    def render(name, seed, spp=samples):
        path, render_tf, spacing, offset, _ = files[name]
        return blender_render(path, render_tf, camera, spacing * scale, spp, seed, offset, engine, depth_range)

    render("plain", 0, 1)  # warm-up: kernels, shaders and file caches
    images, seconds = {}, {}
    seeds = (0, 1) if engine == "CYCLES" else (0,)
    for name in ["plain", "sparse"] + [n for n in files if n.startswith("lod")]:
        for seed in seeds if name in ("plain", "sparse") else (0,):
            images[name, seed], seconds[name, seed] = render(name, seed)

    def rmse(a, b):
        return float(np.sqrt(np.mean((np.clip(a, 0, 1) - np.clip(b, 0, 1)) ** 2)))

    def best(name):
        return min(t for (n, _), t in seconds.items() if n == name)

    level0 = np.mean([images["sparse", seed] for seed in seeds], axis=0)
    reference = (
        core["reference"]
        .render(
            volume.data,
            np.diag([scale, scale, scale, 1.0]) @ volume.affine,
            tf,
            camera,
            "EMISSION_ABSORPTION",
            step_voxels=0.5,
        )
        .image
    )
    result = {
        "engine": engine,
        "size": size,
        "samples": samples,
        "value_offset_plain": files["plain"][3],
        "value_offset_sparse": files["sparse"][3],
        "seconds": {f"{name}_seed{seed}": t for (name, seed), t in seconds.items()},
        "seconds_plain": best("plain"),
        "seconds_sparse": best("sparse"),
        "speedup_sparse_over_plain": best("plain") / best("sparse"),
        "rmse_sparse_vs_plain_same_seed": rmse(images["sparse", 0], images["plain", 0]),
        "rmse_plain_vs_reference": rmse(images["plain", 0], reference),
        "rmse_sparse_vs_reference": rmse(images["sparse", 0], reference),
        "mean": {f"{name}_seed{seed}": float(image.mean()) for (name, seed), image in images.items()},
        "active_voxels": {name: files[name][4]["active_voxel_count"] for name in files},
        "mem_bytes": {name: files[name][4]["mem_bytes"] for name in files},
        "file_bytes": {name: files[name][4]["file_bytes"] for name in files},
        "lod": {},
    }
    if len(seeds) > 1:
        result["rmse_noise_floor_plain"] = rmse(images["plain", 0], images["plain", 1])
        result["rmse_noise_floor_sparse"] = rmse(images["sparse", 0], images["sparse", 1])
        result["rmse_mean_sparse_vs_mean_plain"] = rmse(level0, 0.5 * (images["plain", 0] + images["plain", 1]))
    for name in files:
        if name.startswith("lod"):
            result["lod"][name] = {
                "active_fraction": files[name][4]["active_fraction"],
                "seconds": best(name),
                "rmse_vs_level0": rmse(images[name, 0], level0),
                "speedup_over_plain": best("plain") / best(name),
            }
    return result


# -- the case ---------------------------------------------------------------------------------------------


def run_dataset(
    path, core, tmp_dir, size=96, cycles=False, max_level=3, blender_size=96, cycles_samples=32, eevee=False
):
    name = os.path.basename(path).split(".")[0]
    volume = core["io"].read(path)
    if volume.data.ndim != 3:
        volume = core["volume"].Volume(
            volume.data[..., 0], volume.affine, volume.name, volume.units, volume.modality, volume.metadata
        )
    tf, description = dataset_tf(name, volume, core)
    scale = scene_scale(volume)
    row = {
        "dataset": name,
        "shape": list(volume.shape),
        "dtype": volume.data.dtype.name,
        "preset": description,
        "scene_units_per_mm": scale,
    }
    sparse_row, found, files = measure_sparsity(volume, tf, core, tmp_dir, scale)
    row.update(sparse_row)
    row["renders"] = measure_renders(volume, tf, found, core, size, scale, max_level)
    if cycles:
        row["cycles"] = measure_blender(
            volume, tf, core, tmp_dir, blender_size, scale, cycles_samples, "CYCLES", files=files
        )
    if eevee:
        row["eevee"] = measure_blender(volume, tf, core, tmp_dir, blender_size, scale, 1, "EEVEE", files=files)
    return row


def _options(quick):
    return {
        "size": 48 if quick else 96,
        "max_level": 2 if quick else 3,
        "blender_size": 64 if quick else 96,
        "cycles_samples": 8 if quick else 32,
    }


def run(ctx=None):
    """Rows, one per dataset (see the module docstring)."""
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    core = _package()
    quick = bool(getattr(ctx, "quick", False))
    data_dir = getattr(ctx, "data_dir", None) or DATA_DIR
    cycles, eevee = bool(getattr(ctx, "cycles", False)), bool(getattr(ctx, "eevee", False))
    rows = []
    base_tmp = getattr(ctx, "tmp_dir", None)
    for path in datasets(data_dir):
        with tempfile.TemporaryDirectory(dir=base_tmp) as tmp_dir:
            rows.append(run_dataset(path, core, tmp_dir, cycles=cycles, eevee=eevee, **_options(quick)))
    return rows


def _blender_lines(label, c):
    from bench import metrics

    line = (
        f"{label} {c['size']}², {c['samples']} spp: plain {metrics.format_seconds(c['seconds_plain'])}, "
        f"sparse {metrics.format_seconds(c['seconds_sparse'])} ({c['speedup_sparse_over_plain']:.2f}×); "
        f"RMSE sparse vs plain (same seed) {c['rmse_sparse_vs_plain_same_seed']:.2e}"
    )
    if "rmse_noise_floor_plain" in c:
        line += (
            f", noise floor (seed 0 vs 1) plain {c['rmse_noise_floor_plain']:.2e} / sparse "
            f"{c['rmse_noise_floor_sparse']:.2e}"
        )
    line += (
        f"; vs the reference renderer: plain {c['rmse_plain_vs_reference']:.2e}, sparse "
        f"{c['rmse_sparse_vs_reference']:.2e}"
    )
    lines = [line]
    for name, info in c["lod"].items():
        lines.append(
            f"  {name}: {metrics.format_seconds(info['seconds'])} ({info['speedup_over_plain']:.2f}× over "
            f"plain), RMSE vs level 0 {info['rmse_vs_level0']:.2e}"
        )
    return lines


def summary(rows):
    """Markdown tables of the rows (sparsity, then renders per dataset)."""
    from bench import metrics

    lines = [
        metrics.markdown_table(
            [
                "dataset",
                "preset",
                "voxels",
                "active before (import today)",
                "active after",
                "mask (per TF edit)",
                "ranges (per volume)",
                ".vdb before → after",
                "memUsage before → after",
            ],
            [
                [
                    r["dataset"],
                    r["preset"],
                    r["voxels"],
                    r["active_before"],
                    f"{r['active_after']} ({100 * r['active_after'] / r['voxels']:.1f} %)",
                    metrics.format_seconds(r["mask_seconds"]),
                    metrics.format_seconds(r["ranges_seconds"]),
                    f"{r['vdb_bytes_before'] / 1e6:.1f} → {r['vdb_bytes_after'] / 1e6:.1f} MB",
                    f"{r['mem_bytes_before'] / 1e6:.1f} → {r['mem_bytes_after'] / 1e6:.1f} MB",
                ]
                for r in rows
            ],
        )
    ]
    for r in rows:
        renders = r["renders"]
        lines.append(
            f"\n{r['dataset']}: reference EMISSION_ABSORPTION {renders['size']}², truth step ¼ "
            f"({metrics.format_seconds(renders['truth_seconds'])}); sparse vs plain max |Δ| "
            f"{renders['sparse_vs_plain_max_abs']:.1e}; chosen level {renders['chosen_level']}"
        )
        lines.append(
            metrics.markdown_table(
                ["config", "seconds", "RMSE vs truth", "RMSE vs filtered truth", "samples", "speed-up at equal error"],
                [
                    [
                        x["config"],
                        metrics.format_seconds(x["seconds"]),
                        metrics.format_error(x["rmse"]),
                        metrics.format_error(x.get("rmse_filtered")),
                        x["samples"],
                        metrics.format_speedup(x.get("speedup_at_equal_error")),
                    ]
                    for x in renders["rows"]
                ],
            )
        )
        if "cycles" in r:
            lines += _blender_lines("Cycles CPU", r["cycles"])
        if "eevee" in r:
            lines += _blender_lines("EEVEE", r["eevee"])
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--cycles", action="store_true", help="also render the .vdb files in Cycles (bpy, CPU)")
    parser.add_argument("--eevee", action="store_true", help="also render the .vdb files in EEVEE (bpy)")
    parser.add_argument("--only", help="only datasets whose file name contains this")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args()
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    if args.cycles or args.eevee:
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import blender_session  # noqa: E402

        blender_session.start(tempfile.mkdtemp(prefix="voxel-optics-bench-user-"))
    core = _package()
    rows = []
    for path in datasets():
        if args.only and args.only not in os.path.basename(path):
            continue
        with tempfile.TemporaryDirectory() as tmp:
            rows.append(run_dataset(path, core, tmp, cycles=args.cycles, eevee=args.eevee, **_options(args.quick)))
        print(json.dumps(rows[-1], default=float)[:300], file=sys.stderr)
    print(summary(rows))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=1, default=float)
