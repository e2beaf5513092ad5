"""One Blender version, end to end: the built zip installed by Blender's extension machinery, every shared
volume imported, every mode in every engine rendered at 64², one spec through the batch entry, uninstalled.

Run by tools/matrix.py in each version's venv; each render is saved as out/matrix/<version>/<engine>-<mode>.npy
(VOXEL_OPTICS_MATRIX_OUT) so that tools/matrix.py can compare the versions against the newest. Each test
asserts what it can on its own: the operator finished, the image shows the volume (not blank, not flat).
"""

import glob
import importlib
import json
import os
import time

import numpy as np
import pytest

from blender_env import ROOT, blender_session, bpy, built_zip, read_image

SHARED = os.path.join(ROOT, "..", "shared", "data", "volumes")
MRI = os.path.join(SHARED, "mri_head_colin27.nii.gz")
OUT = os.environ.get("VOXEL_OPTICS_MATRIX_OUT") or os.path.join(
    ROOT, "out", "matrix", bpy.app.version_string.split()[0]
)
SIZE = 64
KNOWN_FLAT = {}
"""Renders known to come out black, by Blender (major, minor) → {"ENGINE-MODE"}: none now. (4.3's EEVEE made the
whole frame opaque with a Volume object, so its X-ray was black: renders there go through a mesh stand-in,
compat.eevee_needs_mesh_proxy.) Listed, not hidden: the suite fails if such a render is NOT flat any more,
and set_mode must warn the user wherever one is listed."""


@pytest.fixture(scope="module")
def extension():
    os.environ["VOXEL_OPTICS_COMPILE_AHEAD"] = "1"  # the engine's kernel compiled ahead, on this Python and numba
    try:
        module = blender_session.install(built_zip())
    finally:
        os.environ["VOXEL_OPTICS_COMPILE_AHEAD"] = "0"
    yield module


def _empty_scene():
    for collection in (bpy.data.objects, bpy.data.volumes, bpy.data.materials, bpy.data.node_groups, bpy.data.lights):
        for item in list(collection):
            collection.remove(item)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    return scene


def _modes(extension):
    """{engine: modes} as the installed extension defines them (OSL's only where Cycles has OSL)."""
    modes = importlib.import_module(extension + ".nodes.modes")
    osl = importlib.import_module(extension + ".nodes.osl_material")
    kernel = importlib.import_module(extension + ".engine.kernel")
    compat = importlib.import_module(extension + ".compat")
    found = {
        "CYCLES": list(modes.NATIVE_MODES),
        "EEVEE": list(modes.NATIVE_MODES),
        "OSL": list(osl.MODES),
        "VOXEL_OPTICS": list(kernel.MODES),
    }
    if not compat.cycles_has_osl():
        del found["OSL"]  # a distribution build without OSL (test_osl_refused_clearly_without_osl)
    return found


def _render(scene, path):
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    return read_image(path)


@pytest.mark.parametrize(
    "name", sorted(os.path.basename(p) for p in glob.glob(os.path.join(SHARED, "*")) if not p.endswith("_labels.tif"))
)
def test_every_shared_volume_imports(extension, tmp_path, name):
    _empty_scene()
    bpy.context.preferences.addons[extension].preferences.cache_dir = str(tmp_path)
    result = bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, name))
    assert result == {"FINISHED"}, name
    obj = bpy.context.active_object
    assert obj.type == "VOLUME" and obj.data.voxel_optics.is_voxel_optics
    obj.data.grids.load()
    assert "density" in [g.name for g in obj.data.grids], [g.name for g in obj.data.grids]


def test_every_mode_in_every_engine(extension, tmp_path):
    os.makedirs(OUT, exist_ok=True)
    scene = _empty_scene()
    bpy.context.preferences.addons[extension].preferences.cache_dir = str(tmp_path / "cache")
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI, downsample=2) == {"FINISHED"}
    assert bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=15.0) == {"FINISHED"}
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    rendered, failures = {}, []
    for engine, modes in _modes(extension).items():
        for mode in modes:
            started = time.perf_counter()
            try:
                result = bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, quality="DRAFT", jitter=False)
            except RuntimeError as error:
                failures.append(f"{engine} {mode}: set_mode: {error}")
                continue
            if result != {"FINISHED"}:
                failures.append(f"{engine} {mode}: set_mode returned {result}")
                continue
            if engine == "CYCLES":
                scene.cycles.samples, scene.cycles.seed = 32, 0  # enough to compare versions beyond the noise
            if engine == "OSL":  # one ray through each pixel's centre: the same rays in every version
                osl = importlib.import_module(extension + ".nodes.osl_material")
                osl.apply_osl_render_settings(scene, samples=1, pixel_centres=True)
            if engine == "EEVEE":
                scene.eevee.taa_render_samples = 8  # 64 take minutes a render on a software GL (4.2, Mesa)
            image = _render(scene, str(tmp_path / f"{engine}-{mode}.exr"))[..., :3]
            np.save(os.path.join(OUT, f"{engine}-{mode}.npy"), image.astype(np.float32))
            rendered[f"{engine}-{mode}"] = {
                "mean": float(image.mean()),
                "std": float(image.std()),
                "seconds": round(time.perf_counter() - started, 2),
            }
            flat = not (np.isfinite(image).all() and image.std() > 1e-3)
            known = f"{engine}-{mode}" in KNOWN_FLAT.get(tuple(bpy.app.version[:2]), ())
            if known and engine == "EEVEE" and not importlib.import_module(extension + ".compat").eevee_volume_note():
                failures.append(f"{engine} {mode}: known to render black here, but set_mode gives no warning")
            if flat and not known:
                failures.append(f"{engine} {mode}: a flat image (mean {image.mean():.4g}, std {image.std():.2g})")
            elif known and not flat:
                failures.append(f"{engine} {mode}: renders now; remove it from KNOWN_FLAT")
    with open(os.path.join(OUT, "renders.json"), "w") as handle:
        json.dump({"blender": bpy.app.version_string, "renders": rendered, "failures": failures}, handle, indent=1)
    assert not failures, "\n".join(failures)


def test_osl_refused_clearly_without_osl(extension, tmp_path):
    """Where Cycles has no OSL (Debian 13's Blender) the OSL engine is refused with what to use instead, and the
    volume keeps its mode; elsewhere the OSL engine applies."""
    compat = importlib.import_module(extension + ".compat")
    _empty_scene()
    bpy.context.preferences.addons[extension].preferences.cache_dir = str(tmp_path)
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI, downsample=4) == {"FINISHED"}
    obj = bpy.context.active_object
    if compat.cycles_has_osl():
        assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="OSL") == {"FINISHED"}
        return
    with pytest.raises(RuntimeError, match="without OSL"):
        bpy.ops.voxel_optics.set_mode(mode="MIP", engine="OSL")
    assert obj.data.voxel_optics.engine != "OSL" and bpy.data.objects.get(f"VO OSL box {obj.name}") is None


def test_a_spec_through_the_batch_entry(extension, tmp_path):
    _empty_scene()
    cli = importlib.import_module(extension + ".addon.cli")
    spec = json.load(open(os.path.join(ROOT, "sample_data", "specs", "ct_chest_xray.json")))
    spec["input"]["path"] = os.path.join(SHARED, "ct_chest_lung1.nrrd")
    spec["output"]["path"] = str(tmp_path / "ct_chest_xray.png")
    spec["resolution"], spec["samples"] = [96, 96], 4
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    assert cli.main(["render", str(path)]) == 0
    image = read_image(str(tmp_path / "ct_chest_xray.png"))
    assert image.shape[:2] == (96, 96) and image[..., :3].std() > 0.02
    np.save(os.path.join(OUT, "SPEC-ct_chest_xray.npy"), image[..., :3].astype(np.float32))
    report = json.loads((tmp_path / "ct_chest_xray.report.json").read_text())
    assert report["spec"]["mode"] == "XRAY"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(dict(spec, mode="NO_SUCH_MODE")))
    assert cli.main(["render", str(bad)]) == 1


def test_eevee_renders_through_a_mesh_stand_in_only_where_it_must(extension, tmp_path):
    """Where EEVEE mis-draws Volume objects (4.3) set_mode renders EEVEE through a mesh stand-in and hides the
    volume from renders; elsewhere, and for every other engine, there is none and the volume renders itself."""
    compat = importlib.import_module(extension + ".compat")
    proxy = importlib.import_module(extension + ".nodes.eevee_proxy")
    _empty_scene()
    bpy.context.preferences.addons[extension].preferences.cache_dir = str(tmp_path)
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI, downsample=4) == {"FINISHED"}
    obj = bpy.context.active_object
    assert bpy.ops.voxel_optics.frame_camera() == {"FINISHED"}
    assert bpy.ops.voxel_optics.set_mode(mode="XRAY", engine="EEVEE", quality="DRAFT") == {"FINISHED"}
    stand_in = bpy.data.objects.get(proxy.proxy_name(obj))
    if compat.eevee_needs_mesh_proxy():
        assert stand_in is not None and stand_in.parent is obj and obj.hide_render and not stand_in.hide_render
        assert stand_in.modifiers["VO stand-in"].node_group is not None
    else:
        assert stand_in is None and not obj.hide_render
    assert bpy.ops.voxel_optics.set_mode(mode="XRAY", engine="CYCLES", quality="DRAFT") == {"FINISHED"}
    assert bpy.data.objects.get(proxy.proxy_name(obj)) is None and not obj.hide_render


def test_the_engine_kernel_was_compiled_ahead_on_this_python_and_numba(extension):
    """Enabling started the workers (engine/compile_ahead.py) on this Blender's Python and numba; the engine's
    renders above loaded what they installed from the zip or compiled (on 3.11 with numba 0.61.2 as on 3.13 with
    0.68.1)."""
    ahead = importlib.import_module(extension + ".engine.compile_ahead")
    kernel = importlib.import_module(extension + ".engine.kernel")
    cache = kernel.configure_cache_dir()
    assert ahead.wait(cache, "int16", interval=1.0), os.listdir(ahead.kernel_folder(cache))
    shipped = importlib.import_module(extension + ".engine.prebuilt")
    expected = shipped.this_platform() == "linux-x64" and not shipped.missing_features()
    with open(ahead._log(cache, "int16")) as handle:  # the linux zip's kernel (compiled at build) was installed
        assert ("installed the shipped int16 kernel" if expected else "compiled int16") in handle.read()


def test_uninstall_leaves_nothing_registered(extension):
    blender_session.uninstall()
    assert extension not in bpy.context.preferences.addons
    assert not hasattr(bpy.types.Volume, "voxel_optics")
    with pytest.raises(TypeError):
        bpy.context.scene.render.engine = "VOXEL_OPTICS"
