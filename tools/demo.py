"""`make demo`: installs the built extension in an isolated Blender user folder and renders sample volumes into
out/demo/.

Each image is rendered through the extension's own operators, exactly as a user would.
"""

import glob
import os
import shutil
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "out", "demo")
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
sys.path.insert(0, os.path.join(ROOT, "tools"))
import blender_session  # noqa: E402

USER_DIR = os.path.join(ROOT, "out", "blender-user")
shutil.rmtree(USER_DIR, ignore_errors=True)
bpy = blender_session.start(USER_DIR)


def reset_scene():
    for collection in (bpy.data.objects, bpy.data.volumes, bpy.data.materials, bpy.data.cameras, bpy.data.lights):
        for item in list(collection):
            collection.remove(item)


def render(name, mode, engine, resolution=384, samples=None, **options):
    """Set the mode through the operator, render the scene camera to out/demo/<name>.png; returns the path."""
    scene = bpy.context.scene
    result = bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, quality="STANDARD", **options)
    assert result == {"FINISHED"}, result
    scene.render.film_transparent = False
    if samples:
        scene.cycles.samples = samples
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = os.path.join(OUT, f"{name}.png")
    start = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(f"  {scene.render.filepath}  ({engine}, {mode}, {time.perf_counter() - start:.1f} s)", flush=True)
    return scene.render.filepath


def contact_sheet(rows, path, tile=256):
    """The images of `rows` (lists of (label, png path)) tiled into one PNG (labels need an OIIO with FreeType;
    Blender's has none, so the README's caption names the tiles)."""
    import OpenImageIO as oiio

    columns = max(len(r) for r in rows)
    sheet = oiio.ImageBuf(oiio.ImageSpec(columns * tile, len(rows) * tile, 3, oiio.UINT8))
    font = _font()
    for r, row in enumerate(rows):
        for c, (label, image_path) in enumerate(row):
            image = oiio.ImageBufAlgo.resize(oiio.ImageBuf(image_path), roi=oiio.ROI(0, tile, 0, tile, 0, 1, 0, 3))
            oiio.ImageBufAlgo.paste(sheet, c * tile, r * tile, 0, 0, image)
            if font:
                oiio.ImageBufAlgo.render_text(sheet, c * tile + 8, r * tile + 22, label, 16, font, (1.0, 1.0, 0.6))
    sheet.write(path)
    return path


def _font():
    """A TrueType font for labels (Debian's DejaVu if installed; Blender ships only WOFF2 fonts)."""
    for candidate in ("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf"):
        if os.path.exists(candidate):
            return candidate
    return None


def set_cut(obj, on, fraction=0.72):
    """A cutting plane that removes the top of `obj` above `fraction` of its height; off moves it out of the way."""
    import math

    from mathutils import Vector

    planes = [o for o in bpy.data.objects if o.voxel_optics_plane.is_cutting_plane]
    if not planes:
        bpy.context.view_layer.objects.active = obj
        bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE")
        planes = [o for o in bpy.data.objects if o.voxel_optics_plane.is_cutting_plane]
    plane = planes[-1]
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    low, high = min(c.z for c in corners), max(c.z for c in corners)
    plane.location.z = low + (fraction if on else 2.0) * (high - low)
    plane.rotation_euler = (math.pi, 0.0, 0.0)  # local +Z points down: the part below is kept


def add_sun(azimuth_deg=5.0, elevation_deg=50.0, energy=4.0):
    """A sun shining from (azimuth, elevation) around the volume, for the lit and shadowed modes."""
    import math

    from mathutils import Vector

    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    toward_sun = Vector((math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)))
    sun = bpy.data.objects.new("VO Demo Sun", bpy.data.lights.new("VO Demo Sun", "SUN"))
    sun.data.energy = energy
    sun.rotation_euler = toward_sun.to_track_quat("Z", "Y").to_euler()  # the light travels along its −Z
    bpy.context.scene.collection.objects.link(sun)


def use_preset(obj, name):
    """Classify `obj` with one of core.transfer's presets, windowed to the data's 1–99.5 percentile range."""
    import importlib
    import json

    transfer = importlib.import_module(blender_session.MODULE + ".core.transfer")
    settings = obj.data.voxel_optics
    current = transfer.TransferFunction.from_dict(json.loads(settings.transfer_function_json))
    tf = transfer.preset(name).windowed(*current.value_range)
    settings.transfer_function_json = json.dumps(tf.to_dict())


def use_colormap(obj, name, value_range):
    """Classify `obj` with a named colour map over `value_range` (data units)."""
    import importlib
    import json

    transfer = importlib.import_module(blender_session.MODULE + ".core.transfer")
    tf = transfer.named_colormap(name, value_range)
    obj.data.voxel_optics.transfer_function_json = json.dumps(tf.to_dict())


def use_slicer_preset(obj, name):
    """Classify `obj` with a preset from 3D Slicer's presets.xml (the real file in ../shared/data/presets)."""
    import importlib
    import json

    transfer = importlib.import_module(blender_session.MODULE + ".core.transfer")
    presets = transfer.load_slicer_presets(os.path.join(os.path.dirname(SHARED), "presets", "slicer_presets.xml"))
    obj.data.voxel_optics.transfer_function_json = json.dumps(presets[name].to_dict())


def main():
    os.makedirs(OUT, exist_ok=True)
    for old in glob.glob(os.path.join(OUT, "*.png")):
        os.remove(old)
    import build

    blender_session.install(build.zip_path())
    written = []
    print("Voxel Optics demo: rendering into", OUT, flush=True)

    reset_scene()
    bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=96, size_mm=200.0)
    bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=25.0)
    written.append(render("head_phantom_cycles", "EMISSION_ABSORPTION", "CYCLES", samples=16))

    reset_scene()
    bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, "mri_head_colin27.nii.gz"))
    head = bpy.context.active_object
    bpy.ops.voxel_optics.frame_camera(azimuth=35.0, elevation=20.0)
    add_sun(azimuth_deg=10.0, elevation_deg=45.0)
    settings = head.data.voxel_optics
    head_tf = settings.transfer_function_json
    gallery = {}

    def shot(label, name, mode, engine, tf=None, opacity_scale=1.0, cut=True, **options):
        settings.transfer_function_json = tf or head_tf
        settings.opacity_scale = opacity_scale
        set_cut(head, cut)
        bpy.context.view_layer.objects.active = head
        path = render(name, mode, engine, resolution=256, **options)
        gallery.setdefault(engine, []).append((label, path))
        written.append(path)

    use_preset(head, "xray")
    xray_tf = settings.transfer_function_json
    use_colormap(head, "gray", (settings.value_min, settings.value_max))
    mip_tf = settings.transfer_function_json
    for engine, samples in (("CYCLES", 16), ("EEVEE", None)):
        e = engine.lower()
        shot(f"{engine} emission-absorption", f"mri_{e}_ea_cut", "EMISSION_ABSORPTION", engine, samples=samples)
        shot(f"{engine} X-ray", f"mri_{e}_xray", "XRAY", engine, tf=xray_tf, cut=False, samples=samples)
        shot(
            f"{engine} emission",
            f"mri_{e}_emission",
            "EMISSION",
            engine,
            opacity_scale=0.01,
            cut=False,
            samples=samples,
        )
        shot(f"{engine} lit (scattering)", f"mri_{e}_lit_cut", "LIT", engine, samples=8 if samples else None)
    shot("OSL MIP", "mri_osl_mip", "MIP", "OSL", tf=mip_tf, cut=False)
    shot("OSL shaded", "mri_osl_shaded_cut", "SHADED", "OSL")
    shot("OSL isosurface", "mri_osl_iso", "ISOSURFACE", "OSL", cut=False)
    shot("OSL pre-integrated", "mri_osl_preint_cut", "EMISSION_ABSORPTION", "OSL", classification="PREINTEGRATED")
    shot("Engine MIP", "mri_engine_mip", "MIP", "VOXEL_OPTICS", tf=mip_tf, cut=False)
    shot("Engine emission-absorption", "mri_engine_ea_cut", "EMISSION_ABSORPTION", "VOXEL_OPTICS")
    shot("Engine shaded", "mri_engine_shaded_cut", "SHADED", "VOXEL_OPTICS")
    shot("Engine shadows", "mri_engine_shadows_cut", "SHADOWS", "VOXEL_OPTICS")
    sheet = contact_sheet(
        [gallery[e] for e in ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS")], os.path.join(OUT, "mri_modes.png")
    )
    written.append(sheet)

    reset_scene()
    bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, "ct_chest_lung1.nrrd"), max_voxels=4_000_000)
    chest = bpy.context.active_object
    use_slicer_preset(chest, "CT-Bone")
    bpy.ops.voxel_optics.frame_camera(azimuth=0.0, elevation=10.0)
    written.append(render("ct_chest_slicer_bone_cycles", "EMISSION_ABSORPTION", "CYCLES", samples=16))
    use_colormap(chest, "gray", (-300.0, 1300.0))  # MIP shows c(v_max): a grey ramp over a bone window
    written.append(render("ct_chest_mip_osl", "MIP", "OSL"))
    written.append(render("ct_chest_mip_engine", "MIP", "VOXEL_OPTICS"))

    reset_scene()  # a segmentation: imported as a label map (its name says so), a colour per nucleus
    bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, "microscopy_nuclei_labels.tif"))
    bpy.ops.voxel_optics.frame_camera(azimuth=35.0, elevation=30.0)
    written.append(render("nuclei_labels_engine_shaded", "SHADED", "VOXEL_OPTICS"))
    written.append(render("nuclei_labels_osl", "EMISSION_ABSORPTION", "OSL"))

    print("\nWrote:")
    for path in written:
        print("  " + path)


if __name__ == "__main__":
    main()
