"""The Voxel Optics render engine in Blender: F12 through bpy, a saved .blend rendered in a fresh process, and its
images against the reference."""

import importlib
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from blender_env import ROOT, USER_DIR, bpy, built_zip, render_to_array
from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer import TransferFunction

MRI = f"{ROOT}/../shared/data/volumes/mri_head_colin27.nii.gz"
GREY = TransferFunction(
    name="grey",
    color_points=np.array([[0.0, 0, 0, 0], [255.0, 1, 1, 1]]),
    opacity_points=np.array([[0.0, 0.0], [40.0, 0.0], [120.0, 0.2], [255.0, 0.4]]),
)


def _mri_scene(scene, extension):
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI, downsample=4) == {"FINISHED"}
    obj = bpy.context.active_object
    obj.data.voxel_optics.transfer_function_json = json.dumps(GREY.to_dict())
    assert bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=15.0) == {"FINISHED"}
    scene.render.resolution_x, scene.render.resolution_y = 48, 40
    return obj


def _reference(scene, extension, obj, mode, step_voxels=1.0):
    volume_object = importlib.import_module(extension + ".adapter.volume_object")
    camera = importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene)
    index_to_scene = np.array(json.loads(obj.data.voxel_optics.affine_json))
    return reference.render(
        volume_object.values_volume(obj).data,
        index_to_scene,
        GREY,
        Camera.from_dict(camera.to_dict()),
        mode,
        step_voxels=step_voxels,
        voxel_size=obj.data.voxel_optics.voxel_size,
        early_termination=0.99,
        iso_value=0.5 * sum(GREY.value_range),
    ).image


@pytest.mark.parametrize("mode", ["MIP", "EMISSION_ABSORPTION", "SHADED", "XRAY"])
def test_f12_render_matches_the_reference(clean_scene, extension, tmp_path, mode):
    obj = _mri_scene(clean_scene, extension)
    assert bpy.ops.voxel_optics.set_mode(mode=mode, engine="VOXEL_OPTICS", jitter=False) == {"FINISHED"}
    assert clean_scene.render.engine == "VOXEL_OPTICS"
    image = render_to_array(clean_scene, tmp_path / f"{mode}.exr")[..., :3]
    want = _reference(clean_scene, extension, obj, mode)
    assert want.max() > 0.2
    rmse = float(np.sqrt(np.mean((image - want) ** 2)))
    assert rmse <= 1e-3, f"{mode}: RMSE {rmse}"
    report = json.loads(clean_scene["voxel_optics_last_render"])
    assert report["engine"] == "VOXEL_OPTICS" and report["mode"] == mode


def test_the_kernel_is_cached_in_the_extensions_user_folder(clean_scene, extension, tmp_path):
    """numba caches the compiled kernel under extension_path_user("numba-cache"), which survives updates, not inside
    the extension's own folder, which an update replaces (kernel.prepare once imported the kernel first, so numba
    settled on engine/jit/__pycache__)."""
    _mri_scene(clean_scene, extension)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    render_to_array(clean_scene, tmp_path / "cached.exr")
    jit = importlib.import_module(extension + ".engine.jit")
    user_folder = bpy.utils.extension_path_user(extension, path="numba-cache")
    assert os.path.commonpath([jit.CACHE_DIR, user_folder]) == user_folder, jit.CACHE_DIR
    assert any(name.endswith(".nbi") for _, _, names in os.walk(jit.CACHE_DIR) for name in names)
    own = os.path.join(os.path.dirname(jit.__file__), "__pycache__")
    assert not (os.path.isdir(own) and any(name.startswith("voxel-optics-kernel-") for name in os.listdir(own)))


def test_the_kernel_is_compiled_by_workers_that_start_at_enable(clean_scene, extension, tmp_path):
    """Enabling the extension starts one worker per grid storage type (engine.compile_ahead); a render waits for
    the one it needs and then loads its kernel from the cache, and says how long that took in its report."""
    ahead = importlib.import_module(extension + ".engine.compile_ahead")
    kernel = importlib.import_module(extension + ".engine.kernel")
    cache = kernel.configure_cache_dir()
    folder = ahead.kernel_folder(cache)
    for storage in ahead.STORAGE:  # each started at enable: compiling now, or done already
        assert ahead.ready(cache, storage) or ahead.compiling(cache, storage), os.listdir(folder)
    _mri_scene(clean_scene, extension)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    render_to_array(clean_scene, tmp_path / "after_workers.exr")
    storage = json.loads(clean_scene["voxel_optics_last_render"])["jit_seconds_first_render"]
    assert set(storage) <= set(ahead.STORAGE) and storage, storage
    shipped = importlib.import_module(extension + ".engine.prebuilt")
    expected = shipped.TARGET if shipped.this_platform() == "linux-x64" and not shipped.missing_features() else None
    for name in storage:
        assert ahead.ready(cache, name)
        with open(ahead._marker(cache, name)) as handle:
            marker = json.load(handle)
        assert marker["seconds"] > 0 and marker["prebuilt"] == expected, marker
        with open(ahead._log(cache, name)) as handle:
            said = handle.read()
        assert (f"installed the shipped {name} kernel" if expected else f"compiled {name}") in said, said


def test_the_linux_zip_carries_the_kernel_compiled_for_each_python():
    """tools/build.py compiles the kernel into the linux-x64 zip (engine/prebuilt.py): a manifest and numba's
    cache files for each storage type, for this Python at least and 3.11 where the build found one."""
    import platform
    import zipfile

    if (platform.system(), platform.machine()) != ("Linux", "x86_64"):
        pytest.skip("only the linux-x64 zip is built with its kernel (tools/prebuilt_kernel.py)")

    names = zipfile.ZipFile(built_zip()).namelist()
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}-"
    manifests = [n for n in names if n.startswith("engine/prebuilt/") and n.endswith("/manifest.json")]
    assert any(n.split("/")[2].startswith(tag) for n in manifests), manifests
    for manifest in manifests:
        folder = manifest.rsplit("/", 1)[0]
        for storage in ("int16", "float32"):
            assert any(n.startswith(f"{folder}/{storage}/trace.run-") and n.endswith(".nbi") for n in names), folder


def test_saved_blend_renders_in_a_fresh_background_process(clean_scene, extension, tmp_path):
    """The equivalent of `blender --background scene.blend -f 1` with the bpy module."""
    _mri_scene(clean_scene, extension)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    out = tmp_path / "frame.png"
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {os.path.join(ROOT, "tools")!r})
        import blender_session as s
        bpy = s.start({USER_DIR!r})
        s.install({built_zip()!r})
        bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
        scene = bpy.context.scene
        scene.render.filepath = {str(out)!r}
        scene.render.image_settings.file_format = "PNG"
        bpy.ops.render.render(write_still=True)
        print("ENGINE", scene.render.engine)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "ENGINE VOXEL_OPTICS" in result.stdout
    import OpenImageIO as oiio

    pixels = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)
    assert pixels.shape[:2] == (40, 48) and pixels[..., :3].max() > 0.2


def test_engine_lit_scatters_the_scenes_sun_and_refuses_a_phase_it_lacks(clean_scene, extension, tmp_path):
    """LIT in the engine: the scene's Sun (direction, strength) scattered once with the volume's phase function,
    as core.reference renders it; a phase function only Cycles has is refused, naming who has it, and the
    scene's engine stays as it was."""
    obj = _mri_scene(clean_scene, extension)
    classify = obj.data.voxel_optics_classify
    classify.phase = "DRAINE"
    before = clean_scene.render.engine
    with pytest.raises(RuntimeError, match="scatters with HENYEY_GREENSTEIN, RAYLEIGH, SCHLICK.*DRAINE needs Cycles"):
        bpy.ops.voxel_optics.set_mode(mode="LIT", engine="VOXEL_OPTICS")
    assert clean_scene.render.engine == before
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 20.0
    clean_scene.collection.objects.link(sun)
    sun.rotation_euler = (0.6, 0.3, 0.0)
    bpy.context.view_layer.update()
    classify.phase, classify.anisotropy = "HENYEY_GREENSTEIN", 0.4
    assert bpy.ops.voxel_optics.set_mode(mode="LIT", engine="VOXEL_OPTICS", jitter=False) == {"FINISHED"}
    image = render_to_array(clean_scene, tmp_path / "lit.exr")[..., :3]
    import importlib

    volume_object = importlib.import_module(extension + ".adapter.volume_object")
    camera = importlib.import_module(extension + ".adapter.scene_camera").core_camera(clean_scene)
    want = reference.render(
        volume_object.values_volume(obj).data,
        np.array(json.loads(obj.data.voxel_optics.affine_json)),
        GREY,
        Camera.from_dict(camera.to_dict()),
        "LIT",
        step_voxels=1.0,
        voxel_size=obj.data.voxel_optics.voxel_size,
        early_termination=0.99,
        light_direction=-np.array(sun.matrix_world)[:3, 2],
        light_irradiance=20.0,
        phase="HENYEY_GREENSTEIN",
        anisotropy=0.4,
    ).image
    assert want.max() > 0.05
    rmse = float(np.sqrt(np.mean((image - want) ** 2)))
    assert rmse <= 1e-3, f"LIT: RMSE {rmse}"
    report = json.loads(clean_scene["voxel_optics_last_render"])
    assert report["mode"] == "LIT" and report["phase"] == "HENYEY_GREENSTEIN" and report["light_irradiance"] == 20.0


def _two_samples(scene, mode, apart):
    """Two head phantoms, the second moved ``apart`` (scene units) along x, both on the engine in ``mode``."""
    volumes = []
    for n in range(2):
        assert bpy.ops.voxel_optics.add_sample_volume(resolution=24, size_mm=200.0) == {"FINISHED"}
        obj = bpy.context.active_object
        obj.location.x = n * apart
        assert bpy.ops.voxel_optics.set_mode(mode=mode, engine="VOXEL_OPTICS", jitter=False) == {"FINISHED"}
        volumes.append(obj)
    bpy.context.view_layer.objects.active = volumes[0]
    bpy.ops.object.select_all(action="SELECT")
    assert bpy.ops.voxel_optics.frame_camera(azimuth=0.0, elevation=0.0, orthographic=True) == {"FINISHED"}
    scene.render.resolution_x, scene.render.resolution_y = 64, 32
    return volumes


def _alone(scene, volumes, keep, path):
    for obj in volumes:
        obj.hide_render = obj is not keep
    try:
        return render_to_array(scene, path)[..., :3]
    finally:
        for obj in volumes:
            obj.hide_render = False


def test_the_engine_draws_every_volume_of_the_scene(clean_scene, tmp_path):
    """Two volumes side by side (none in front of the other): the engine's image of both is, pixel for pixel, each
    one's image alone where it lies (it drew only the active one); its report names both."""
    volumes = _two_samples(clean_scene, "EMISSION_ABSORPTION", apart=0.25)
    both = render_to_array(clean_scene, tmp_path / "both.exr")[..., :3]
    report = json.loads(clean_scene["voxel_optics_last_render"])
    assert [r["volume"] for r in report["volumes"]] == [o.name for o in volumes] and report["composited"] == "over"
    first, second = (_alone(clean_scene, volumes, obj, tmp_path / f"{obj.name}.exr") for obj in volumes)
    assert first.max() > 0.05 and second.max() > 0.05
    np.testing.assert_allclose(both, first + second, atol=1e-5)  # (each is black where the other lies)
    assert np.abs(first - second).max() > 0.05  # two places, not one image twice


@pytest.mark.parametrize("mode", ["XRAY", "EMISSION"])
def test_overlapping_volumes_add_their_optics_exactly(clean_scene, tmp_path, mode):
    """Two identical volumes in one place: optical depths add, so X-ray transmittance is one volume's at twice its
    Opacity Scale; emissions add, so the emission is twice one volume's (closed forms of the overlap, not of the
    compositing code)."""
    volumes = _two_samples(clean_scene, mode, apart=0.0)
    both = render_to_array(clean_scene, tmp_path / "both.exr")[..., :3]
    volumes[1].hide_render = True
    one = render_to_array(clean_scene, tmp_path / "one.exr")[..., :3]
    if mode == "XRAY":
        volumes[0].data.voxel_optics.opacity_scale = 2.0
        doubled = render_to_array(clean_scene, tmp_path / "doubled.exr")[..., :3]
        assert one.min() < 0.9 and np.abs(doubled - one).max() > 0.05
        np.testing.assert_allclose(both, doubled, atol=1e-5)
    else:
        assert one.max() > 0.05
        np.testing.assert_allclose(both, 2.0 * one, atol=1e-5)
