"""OME-Zarr in Blender (core.io.ome_zarr, adapter.ome_zarr): the shared MRI head written as an OME-Zarr pyramid by
zarr-python imports true to size and place and renders as its NIfTI does; the pyramid level follows the camera;
cutting planes leave the chunks they cut away unread and the render unchanged; a render spec reads it; bad input
changes nothing."""

import importlib
import json
import os
import shutil

import numpy as np
import pytest

from blender_env import ROOT, bpy, read_image, render_to_array, scene_state

pytest.importorskip("zarr")
import ome_zarr_writer  # noqa: E402  (tools/)

from voxel_optics.core import io as core_io  # noqa: E402
from voxel_optics.core.transfer import TransferFunction  # noqa: E402

MRI = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes", "mri_head_colin27.nii.gz")


@pytest.fixture(scope="module")
def head_zarr(tmp_path_factory):
    """The MRI head at 2 mm (91 × 109 × 91) as NGFF 0.5 (Zarr 3, sharded): 3 levels, chunks of 16³, in mm."""
    volume = core_io.read(MRI, downsample=2)
    path = str(tmp_path_factory.mktemp("zarr") / "head.ome.zarr")
    ome_zarr_writer.write_volume(path, volume, "0.5", levels=3, chunks=(16, 16, 16), shards=(32, 32, 32), name="head")
    return path, volume


def _import(path, **options):
    assert bpy.ops.voxel_optics.import_volume(filepath=path, **options) == {"FINISHED"}
    return bpy.context.active_object


def _small_camera(scene, width=48, height=40):
    scene.render.resolution_x, scene.render.resolution_y = width, height


def _engine_render(obj, tmp_path, name):
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.voxel_optics.set_mode(
        mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS", quality="STANDARD", jitter=False
    ) == {"FINISHED"}
    return render_to_array(bpy.context.scene, tmp_path / f"{name}.exr")


def test_level_zero_imports_true_to_size_and_place_and_renders_as_the_nifti(
    clean_scene, extension, head_zarr, tmp_path
):
    path, volume = head_zarr
    nifti = _import(MRI, downsample=2)
    zarr_obj = _import(path, level=0)
    corners = importlib.import_module(extension + ".compat").volume_world_corners
    assert np.allclose(corners(zarr_obj), corners(nifti), atol=1e-7)
    values = importlib.import_module(extension + ".adapter.volume_object").values_volume
    assert np.array_equal(values(zarr_obj).data, values(nifti).data)
    held = json.loads(zarr_obj.data.voxel_optics.pyramid_json)
    assert held["level"] == 0 and held["chunks_in_level"] == 6 * 7 * 6  # inner chunks of 16³
    assert held["chunks_read"] + held["chunks_missing"] == held["chunks_in_level"]  # (zarr writes no empty chunk)
    classification = importlib.import_module(extension + ".adapter.classification")
    tf = TransferFunction.from_dict(json.loads(nifti.data.voxel_optics.transfer_function_json))
    classification.store_transfer_function(bpy.context, zarr_obj, tf)  # (an OME-Zarr is taken as microscopy)
    scene = bpy.context.scene
    bpy.context.view_layer.objects.active = nifti
    assert bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=20.0) == {"FINISHED"}
    _small_camera(scene)
    zarr_obj.hide_render = True
    reference = _engine_render(nifti, tmp_path, "nifti")
    zarr_obj.hide_render, nifti.hide_render = False, True
    image = _engine_render(zarr_obj, tmp_path, "zarr")
    assert reference[..., :3].max() > 0.05, "the head is drawn"
    assert np.sqrt(np.mean((image - reference) ** 2)) < 1e-5
    for engine in ("CYCLES", "EEVEE"):  # Blender's own renderers load the same grid as from the NIfTI
        images = []
        for shown, hidden in ((nifti, zarr_obj), (zarr_obj, nifti)):
            shown.hide_render, hidden.hide_render = False, True
            bpy.context.view_layer.objects.active = shown
            assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine, quality="DRAFT") == {
                "FINISHED"
            }
            scene.cycles.samples = 4
            images.append(render_to_array(scene, tmp_path / f"{engine}_{shown.name}.exr"))
        assert images[0][..., :3].max() > 0.05, engine
        bound = {"CYCLES": 3e-3, "EEVEE": 1e-4}[engine]  # Cycles: its noise differs per object (measured 0.0012)
        assert np.sqrt(np.mean((images[0] - images[1]) ** 2)) < bound, engine


def test_the_level_follows_the_camera(clean_scene, extension, head_zarr, tmp_path):
    path, _ = head_zarr
    scene = bpy.context.scene
    _small_camera(scene, 24, 20)  # the import frames the camera: 24 pixels across want the coarsest level
    obj = _import(path)
    held = json.loads(obj.data.voxel_optics.pyramid_json)
    assert held["level"] == 2 and tuple(obj.data.voxel_optics.grid_shape) == tuple(held["levels"][2]["shape"])
    _small_camera(scene, 400, 300)  # 400 pixels across: level 0's 2 mm voxels are under a pixel wide
    assert bpy.ops.voxel_optics.match_pyramid_level() == {"FINISHED"}
    held = json.loads(obj.data.voxel_optics.pyramid_json)
    assert held["level"] == 0 and tuple(obj.data.voxel_optics.grid_shape) == (91, 109, 91)
    adapter = importlib.import_module(extension + ".adapter.ome_zarr")
    level, facts = adapter.camera_level(scene, obj)
    assert level == 0 and facts["footprint_px"] > 1.0  # still wider than a pixel: there is no finer level
    _small_camera(scene, 48, 40)
    assert bpy.ops.voxel_optics.match_pyramid_level() == {"FINISHED"}
    level, facts = adapter.camera_level(scene, obj)
    held = json.loads(obj.data.voxel_optics.pyramid_json)
    assert held["level"] == level == 1 and tuple(obj.data.voxel_optics.grid_shape) == (46, 55, 46)
    assert facts["footprints_px"][1] <= 1.0 < facts["footprints_px"][2]  # the coarsest under a pixel
    image = _engine_render(obj, tmp_path, "level")
    assert image[..., :3].max() > 0.05


def test_cut_away_chunks_stay_unread_and_the_render_does_not_change(clean_scene, extension, head_zarr, tmp_path):
    path, _ = head_zarr
    scene = bpy.context.scene
    _small_camera(scene)
    obj = _import(path, level=0)
    assert bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE") == {"FINISHED"}
    plane = bpy.context.active_object
    plane.rotation_euler = (0.0, np.pi / 2, 0.0)  # keeps +x: the half of the head on the camera's right
    plane.location.x += 0.02
    bpy.context.view_layer.update()
    bpy.context.view_layer.objects.active = obj
    full = _engine_render(obj, tmp_path, "full")  # level 0 read whole, the plane cutting in the renderer
    assert bpy.ops.voxel_optics.match_pyramid_level() == {"FINISHED"}
    held = json.loads(obj.data.voxel_optics.pyramid_json)
    assert held["level"] == 0 and held["chunks_skipped"] > 0 and held["planes"]
    assert held["chunks_read"] + held["chunks_skipped"] <= held["chunks_in_level"]
    cut = _engine_render(obj, tmp_path, "cut")
    assert full[..., :3].max() > 0.05
    assert np.sqrt(np.mean((cut - full) ** 2)) < 1e-5, "no chunk the plane keeps was left out"


def test_a_render_spec_reads_the_level_its_camera_needs(clean_scene, extension, head_zarr, tmp_path):
    path, _ = head_zarr
    spec = {
        "format": "voxel_optics.RenderSpec/1",
        "input": {"path": path},
        "transfer_function": {"preset": "mri_t1_head"},
        "mode": "EMISSION_ABSORPTION",
        "engine": "VOXEL_OPTICS",
        "resolution": [32, 24],
        "output": {"path": str(tmp_path / "spec.exr")},
    }
    spec_path = tmp_path / "spec.json"
    spec_path.write_text(json.dumps(spec))
    assert bpy.ops.voxel_optics.render_spec(filepath=str(spec_path), output=str(tmp_path / "spec.exr")) == {"FINISHED"}
    obj = next(o for o in bpy.context.scene.objects if o.type == "VOLUME")
    held = json.loads(obj.data.voxel_optics.pyramid_json)
    assert held["level"] == 2  # 32 pixels across the head
    image = read_image(tmp_path / "spec.exr")
    assert image[..., :3].max() > 0.05


def test_channels_and_time_points_import_as_one_volume(clean_scene, extension, tmp_path):
    head = np.transpose(core_io.read(MRI, downsample=4).data, (2, 1, 0))  # z, y, x: 46 × 55 × 46 at 4 mm
    common = {"units": "millimeter", "levels": 2, "version": "0.4", "chunks": (1, 16, 16, 16)}
    channels = str(tmp_path / "channels.ome.zarr")
    both = np.stack([head, 255 - head])
    ome_zarr_writer.write(channels, both, "czyx", scale=(1, 4, 4, 4), channel_names=["T1", "inverse"], **common)
    obj = _import(channels, level=0)
    rows = importlib.import_module(extension + ".adapter.channels")
    assert rows.is_multichannel(obj) and list(rows.channels(obj).names) == ["T1", "inverse"]
    values = rows.values(obj, importlib.import_module(extension + ".adapter.volume_object").grid_path(obj))
    assert np.array_equal(values[..., 1], np.transpose(255 - head, (2, 1, 0)))
    series = str(tmp_path / "series.ome.zarr")
    ome_zarr_writer.write(series, np.stack([head, head // 2, head // 4]), "tzyx", scale=(1, 4, 4, 4), **common)
    obj = _import(series, level=0)
    assert obj.data.is_sequence and obj.data.frame_duration == 3
    assert json.loads(obj.data.voxel_optics.pyramid_json)["level"] == 0


def test_a_broken_store_is_refused_and_nothing_changes(clean_scene, extension, head_zarr, tmp_path):
    path, _ = head_zarr
    broken = str(tmp_path / "broken.ome.zarr")
    shutil.copytree(path, broken)
    with open(os.path.join(broken, "zarr.json")) as handle:
        meta = json.load(handle)
    meta["attributes"]["ome"]["multiscales"][0]["axes"][0]["unit"] = "parsec"
    with open(os.path.join(broken, "zarr.json"), "w") as handle:
        json.dump(meta, handle)
    cache = importlib.import_module(extension + ".adapter.paths").cache_dir(bpy.context)
    before = scene_state(cache)
    with pytest.raises(RuntimeError, match=r"a length unit .*'parsec'"):
        bpy.ops.voxel_optics.import_volume(filepath=broken)
    assert scene_state(cache) == before
    obj = _import(path, level=1)
    shutil.rmtree(os.path.join(broken))
    obj.data.voxel_optics.source_path = broken  # its store gone
    held, filepath = obj.data.voxel_optics.pyramid_json, obj.data.filepath
    before = scene_state(cache)
    with pytest.raises(RuntimeError, match=r"is gone: nothing read again"):
        bpy.ops.voxel_optics.match_pyramid_level()
    assert scene_state(cache) == before and obj.data.voxel_optics.pyramid_json == held and obj.data.filepath == filepath
