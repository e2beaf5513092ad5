"""Multichannel volumes in Blender (core.channels, adapter.channels): a two-channel OME-TIFF imports as one Volume
object holding a grid per channel, with a row per channel; Cycles and EEVEE draw both channels from one material
as core.reference_channels does; an edited row changes the picture; what a multichannel volume cannot be set to is
refused and changes nothing."""

import importlib
import json

import numpy as np
import pytest

from blender_env import bpy, render_to_array, scene_state
from voxel_optics import compat
from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.channels import Channels
from voxel_optics.core.reference_channels import render_channels

SHAPE = (28, 20, 16)  # x, y, z


def two_blobs():
    """(x, y, z, 2) uint16: channel 0 a blob left of centre, channel 1 one right of it, overlapping in the middle."""
    x, y, z = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in SHAPE), indexing="ij")
    blobs = []
    for cx in (10.0, 17.0):
        r2 = (x - cx) ** 2 + (y - 9.5) ** 2 + (z - 7.5) ** 2
        blobs.append(1000.0 * np.exp(-r2 / (2 * 3.5**2)))
    return np.stack(blobs, axis=-1).astype(np.uint16)


@pytest.fixture
def two_channel(clean_scene, extension, tmp_path):
    import tifffile

    data = two_blobs()
    path = tmp_path / "cells.ome.tif"
    stack = np.transpose(data, (2, 3, 1, 0))  # z, c, y, x
    sizes = {f"PhysicalSize{a}": 1000.0 for a in "XYZ"}  # 1 mm voxels (in µm, OME's default unit)
    tifffile.imwrite(
        str(path), stack, ome=True, metadata={"axes": "ZCYX", "Channel": {"Name": ["DAPI", "GFP"]}, **sizes}
    )
    state = scene_state(tmp_path / "cache")
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path), unit_scale="MM") == {"FINISHED"}
    obj = bpy.context.active_object
    assert bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=20.0) == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 48, 36
    return obj, data, state


def _reference(extension, scene, obj, data, mode="EMISSION_ABSORPTION", engine="CYCLES", **changes):
    settings = obj.data.voxel_optics
    stored = json.loads(settings.channels_json)
    chs = Channels.from_dict(stored["channels"])
    for key, value in changes.items():
        setattr(chs, key, value)
    index_to_scene = np.array(json.loads(settings.affine_json))
    if engine == "CYCLES":
        index_to_scene[:3, 3] += np.array(compat.cycles_volume_offset(obj))
    camera = Camera.from_dict(importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene).to_dict())
    reach = (compat.cycles_volume_reach() if engine == "CYCLES" else None) or reference.BLEND_REACH
    return render_channels(
        data,
        index_to_scene,
        chs,
        camera,
        mode,
        step_voxels=0.1,
        voxel_size=settings.voxel_size,
        outside=stored["offsets"],
        reach=reach,
    ).image


def test_a_two_channel_stack_imports_as_one_object_with_a_grid_and_a_row_per_channel(two_channel):
    obj, data, _ = two_channel
    assert [o.type for o in bpy.data.objects].count("VOLUME") == 1
    names = {grid.name for grid in obj.data.grids}
    assert {"density", "channel_1"} <= names
    classify = obj.data.voxel_optics_classify
    assert [row.name for row in classify.channels] == ["DAPI", "GFP"]
    assert [row.colour for row in classify.channels] == ["GREEN", "MAGENTA"]
    assert classify.channels[0].high > classify.channels[0].low
    # each grid holds its own channel
    from voxel_optics.core import vdb as core_vdb

    path = bpy.path.abspath(obj.data.voxel_optics.values_path)
    for c, name in enumerate(("density", "channel_1")):
        np.testing.assert_allclose(core_vdb.read_vdb(path, grid_name=name).data, data[..., c], atol=1e-3)


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_cycles_and_eevee_draw_both_channels_as_the_reference_does(two_channel, extension, engine, tmp_path):
    """One material reads both grids: Σσ_c, Σσ_c·c_c (green and magenta; white where they overlap). Cycles within
    RMSE 0.005 of the reference at 64 samples, EEVEE's froxels within 0.02 (measured: 5.0 and 5.3 0.0032, 0.017;
    4.2 and 4.5 the same, with the grids written half a voxel back for them: compat.grid_render_shift_voxels)."""
    obj, data, _ = two_channel
    scene = bpy.context.scene
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine, quality="FINAL") == {"FINISHED"}
    scene.cycles.samples = 64
    image = render_to_array(scene, tmp_path / f"{engine}.exr")[..., :3].astype(np.float64)
    want = _reference(extension, scene, obj, data, engine=engine)
    error = float(np.sqrt(np.mean((image - want) ** 2)))
    print(f"{engine}: RMSE {error:.4f}, reference max {want.max():.3f}")
    assert want[..., 1].max() > 0.2 and want[..., 0].max() > 0.2  # green and magenta both seen
    assert error < (0.005 if engine == "CYCLES" else 0.02)


def test_a_hidden_or_recoloured_channel_changes_the_picture(two_channel, extension, tmp_path):
    obj, data, _ = two_channel
    scene = bpy.context.scene
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES") == {"FINISHED"}
    scene.cycles.samples = 16
    classify = obj.data.voxel_optics_classify
    assert importlib.import_module(extension + ".adapter.channels").describe(obj).startswith("DAPI green ")
    classify.channels[1].visible = False  # magenta hidden: green alone, no red or blue anywhere
    assert bpy.ops.voxel_optics.apply_channels() == {"FINISHED"}
    image = render_to_array(scene, tmp_path / "green.exr")[..., :3]
    assert image[..., 1].max() > 0.2 and image[..., 0].max() < 1e-4 and image[..., 2].max() < 1e-4
    classify.channels[1].visible = True
    classify.channels[1].colour = "CYAN"  # green and cyan: still no red
    assert bpy.ops.voxel_optics.apply_channels() == {"FINISHED"}
    image = render_to_array(scene, tmp_path / "cyan.exr")[..., :3]
    assert image[..., 2].max() > 0.2 and image[..., 0].max() < 1e-4
    stored = Channels.from_dict(json.loads(obj.data.voxel_optics.channels_json)["channels"])
    assert stored.tfs[1].metadata["channel_color"] == "CYAN" and stored.visible == [True, True]


@pytest.mark.parametrize(
    "mode, engine, blend, said",
    [
        ("SHADED", "CYCLES", "ADDITIVE", "renders"),
        ("SHADED", "VOXEL_OPTICS", "ADDITIVE", "multichannel volume renders in EMISSION_ABSORPTION"),
        ("MIP", "CYCLES", "ADDITIVE", "renders"),
        ("EMISSION_ABSORPTION", "CYCLES", "INDEPENDENT", "Independent blending needs a marcher"),
    ],
)
def test_what_a_multichannel_volume_cannot_be_set_to_is_refused(two_channel, tmp_path, mode, engine, blend, said):
    obj, _, _ = two_channel
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES") == {"FINISHED"}
    obj.data.voxel_optics_classify.channel_blend = blend
    before = (scene_state(tmp_path / "cache"), obj.data.voxel_optics.applied, obj.active_material.name)
    with pytest.raises(RuntimeError, match=said):
        bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine)
    assert (scene_state(tmp_path / "cache"), obj.data.voxel_optics.applied, obj.active_material.name) == before


def test_pre_integration_of_a_multichannel_volume_is_refused(two_channel, tmp_path):
    obj, _, _ = two_channel
    before = scene_state(tmp_path / "cache")
    with pytest.raises(RuntimeError, match="post-classified"):
        bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS", classification="PREINTEGRATED")
    assert scene_state(tmp_path / "cache") == before and obj.data.voxel_optics.applied == ""


@pytest.mark.parametrize("engine", ["VOXEL_OPTICS", "OSL"])
@pytest.mark.parametrize(
    "mode, blend",
    [
        ("EMISSION_ABSORPTION", "ADDITIVE"),
        ("EMISSION_ABSORPTION", "INDEPENDENT"),
        ("MIP", "ADDITIVE"),
        ("EMISSION", "ADDITIVE"),
        ("AVERAGE", "ADDITIVE"),
    ],
)
def test_the_marchers_render_the_channels_as_the_reference_does(two_channel, extension, tmp_path, engine, mode, blend):
    """The engine: additive emission–absorption and emission march the channels together (kernel.prepare_channels);
    the projections and Independent blending render each channel and add them (core.channels.combine). OSL: one
    shader marches every channel (its slots), projecting each on its own. Both in float32 against the reference's
    float64 at the same step (the marchers' clamp-to-edge rule, no jitter; OSL's rays through pixel centres)."""
    obj, data, _ = two_channel
    scene = bpy.context.scene
    obj.data.voxel_optics_classify.channel_blend = blend
    assert bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, jitter=False) == {"FINISHED"}
    if engine == "OSL":
        importlib.import_module(extension + ".nodes.osl_material").apply_osl_render_settings(
            scene, samples=1, pixel_centres=True
        )
    image = render_to_array(scene, tmp_path / "engine.exr")[..., :3].astype(np.float64)
    if engine == "VOXEL_OPTICS":
        report = json.loads(scene["voxel_optics_last_render"])
        assert report["channels"] == 2 and report["channel_blend"] == blend
    settings = obj.data.voxel_optics
    chs = Channels.from_dict(json.loads(settings.channels_json)["channels"])
    camera = Camera.from_dict(importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene).to_dict())
    want = render_channels(
        data,
        np.array(json.loads(settings.affine_json)),
        chs,
        camera,
        mode,
        step_voxels=1.0,
        voxel_size=settings.voxel_size,
        early_termination=0.99,
    ).image
    error = float(np.sqrt(np.mean((image - want) ** 2)))
    print(f"{engine} {mode} {blend}: RMSE {error:.2e}, reference max {want.max():.3f}")
    assert want.max() > 0.1 and error < 2e-3


def test_one_channel_of_the_stack_imports_alone(clean_scene, tmp_path):
    import tifffile

    path = tmp_path / "two.ome.tif"
    tifffile.imwrite(str(path), np.transpose(two_blobs(), (2, 3, 1, 0)), ome=True, metadata={"axes": "ZCYX"})
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path), channel=1) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.data.voxel_optics.channels_json == "" and len(obj.data.voxel_optics_classify.channels) == 0


def test_a_stack_of_too_many_channels_is_refused_and_makes_nothing(clean_scene, tmp_path):
    import tifffile

    path = tmp_path / "nine.tif"
    tifffile.imwrite(str(path), np.zeros((4, 9, 5, 6), np.uint8), imagej=True, metadata={"axes": "ZCYX"})
    before = scene_state(tmp_path / "cache")
    with pytest.raises(RuntimeError, match="at most 8 channels"):
        bpy.ops.voxel_optics.import_volume(filepath=str(path))
    assert scene_state(tmp_path / "cache") == before


def test_a_spec_renders_a_multichannel_stack_with_its_channels_and_saves_them_back(clean_scene, extension, tmp_path):
    """A render spec's `channels` (core.spec.ChannelsSpec) colour the stack's channels: red shown, the second
    hidden, so the engine's image has red and nothing else; Save Spec writes the channels back. (Through the Render
    Spec operator: the batch command's code, adapter.render_job.)"""
    import tifffile

    from test_batch import read_pixels, write_spec

    tifffile.imwrite(
        str(tmp_path / "cells.ome.tif"), np.transpose(two_blobs(), (2, 3, 1, 0)), ome=True, metadata={"axes": "ZCYX"}
    )
    spec = write_spec(
        tmp_path,
        input={"path": "cells.ome.tif"},
        channels={"channels": [{"color": "RED", "window": [0, 800]}, {"color": "BLUE", "visible": False}]},
        mode="EMISSION_ABSORPTION",
        engine="VOXEL_OPTICS",
        resolution=[32, 24],
        output={"path": "cells.exr"},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    image = read_pixels(tmp_path / "cells.exr")[..., :3]
    assert image[..., 0].max() > 0.2 and image[..., 1].max() < 1e-6 and image[..., 2].max() < 1e-6
    assert bpy.ops.voxel_optics.save_spec(filepath=str(tmp_path / "saved.json")) == {"FINISHED"}
    saved = json.loads((tmp_path / "saved.json").read_text())["channels"]
    assert [c["color"] for c in saved["channels"]] == ["RED", "BLUE"]
    assert saved["channels"][0]["window"] == [0.0, 800.0] and saved["channels"][1]["visible"] is False


def test_a_spec_whose_channels_do_not_fit_the_input_is_refused(clean_scene, extension, tmp_path):
    import tifffile

    from test_batch import write_spec

    tifffile.imwrite(
        str(tmp_path / "cells.ome.tif"), np.transpose(two_blobs(), (2, 3, 1, 0)), ome=True, metadata={"axes": "ZCYX"}
    )
    np.savez(tmp_path / "one.npz", volume=np.ones((8, 8, 8), np.float32), affine=np.eye(4))
    for path, said in (("cells.ome.tif", "one entry per channel of the input \\(2\\)"), ("one.npz", "a channel axis")):
        spec = write_spec(tmp_path, input={"path": path}, channels={"channels": [{"color": "RED"}]})
        with pytest.raises(RuntimeError, match=said):
            bpy.ops.voxel_optics.render_spec(filepath=spec)


def test_one_transfer_function_for_a_multichannel_volume_is_refused(two_channel):
    """A preset (or a file, or stops) is one transfer function: a multichannel volume has one per channel, edited in
    its rows. Refused, saying so, the channels as they were."""
    obj, _, _ = two_channel
    before = obj.data.voxel_optics.channels_json
    with pytest.raises(RuntimeError, match="each with its own colour map"):
        bpy.ops.voxel_optics.apply_preset(preset="grey_ramp")
    assert obj.data.voxel_optics.channels_json == before


def test_with_its_grids_gone_the_engine_says_what_to_do(two_channel, extension):
    """A multichannel volume whose cache file was removed: the engine names the missing file and Rebuild Grids
    (adapter.grid_files.describe), as for one field, instead of failing in the reader."""
    import os

    obj, _, _ = two_channel
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    os.remove(bpy.path.abspath(obj.data.voxel_optics.values_path))
    engine_channels = importlib.import_module(extension + ".engine.channels")
    engine_channels._prepared.clear()
    with pytest.raises(ValueError, match="Rebuild Grids"):
        engine_channels.prepared(obj, "EMISSION_ABSORPTION", lambda storage: None)
