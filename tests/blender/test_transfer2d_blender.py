"""2D transfer functions in Blender (core.transfer2d, adapter.transfer2d): the MRI head's joint histogram, Levoy's
boundaries from the Classify panel's iso value, rendered by the engine and OSL as the reference does; Cycles and
EEVEE refuse it, and bad input changes nothing."""

import importlib
import json
import os

import numpy as np
import pytest

from blender_env import ROOT, bpy, render_to_array, scene_state
from voxel_optics.core import reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer2d import TransferFunction2D

MRI = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes", "mri_head_colin27.nii.gz")


@pytest.fixture
def head(clean_scene, extension):
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI, downsample=4) == {"FINISHED"}
    obj = bpy.context.active_object
    assert bpy.ops.voxel_optics.histogram_2d() == {"FINISHED"}
    assert bpy.ops.voxel_optics.frame_camera(azimuth=-60.0, elevation=10.0) == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 48, 48
    return obj


def _reference(extension, obj, tf, mode="EMISSION_ABSORPTION", step_voxels=1.0):
    volume_object = importlib.import_module(extension + ".adapter.volume_object")
    scene = bpy.context.scene
    camera = Camera.from_dict(importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene).to_dict())
    settings = obj.data.voxel_optics
    return reference.render(
        volume_object.values_volume(obj).data,
        np.array(json.loads(settings.affine_json)),
        tf,
        camera,
        mode,
        step_voxels=step_voxels,
        voxel_size=settings.voxel_size,
        early_termination=0.99,
    ).image


def test_the_heads_joint_histogram_and_its_first_boundary(head):
    classify = head.data.voxel_optics_classify
    record = json.loads(classify.histogram2d_json)
    counts = np.asarray(record["counts"])
    assert counts.shape == (128, 64) and counts.sum() > 0.9 * np.prod(head.data.voxel_optics.grid_shape)
    low, high = record["value_range"]
    assert low < classify.boundary_values[0] < high  # Otsu's threshold: air against tissue
    assert bpy.ops.voxel_optics.apply_boundaries() == {"FINISHED"}
    tf2d = TransferFunction2D.from_dict(json.loads(head.data.voxel_optics.transfer_2d_json))
    assert tf2d.metadata["rule"].startswith("Levoy iso contours at")


@pytest.mark.parametrize("engine", ["VOXEL_OPTICS", "OSL"])
def test_the_marchers_render_the_boundaries_as_the_reference_does(head, extension, engine, tmp_path):
    """The engine and OSL classify each sample by its value and gradient magnitude: the reference's image within
    float32's error (OSL through pixel centres), and not the image of the 1D function alone."""
    assert bpy.ops.voxel_optics.apply_boundaries() == {"FINISHED"}
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine, jitter=False) == {"FINISHED"}
    scene = bpy.context.scene
    if engine == "OSL":
        importlib.import_module(extension + ".nodes.osl_material").apply_osl_render_settings(
            scene, samples=1, pixel_centres=True
        )
    image = render_to_array(scene, tmp_path / f"{engine}.exr")[..., :3].astype(np.float64)
    tf2d = TransferFunction2D.from_dict(json.loads(head.data.voxel_optics.transfer_2d_json))
    want = _reference(extension, head, tf2d)
    error = float(np.sqrt(np.mean((image - want) ** 2)))
    print(f"{engine} 2D: RMSE {error:.2e}, reference max {want.max():.3f}")
    assert want.max() > 0.1 and error < 3e-3
    one_d = _reference(
        extension, head, importlib.import_module(extension + ".adapter.volume_object").transfer_function(head)
    )
    assert float(np.sqrt(np.mean((one_d - want) ** 2))) > 10 * error


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_cycles_and_eevee_refuse_a_2d_transfer_function(head, tmp_path, engine):
    assert bpy.ops.voxel_optics.apply_boundaries() == {"FINISHED"}
    before = (scene_state(tmp_path / "cache"), head.data.voxel_optics.applied)
    with pytest.raises(RuntimeError, match="classifies by value only"):
        bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine)
    assert (scene_state(tmp_path / "cache"), head.data.voxel_optics.applied) == before
    assert bpy.ops.voxel_optics.clear_2d() == {"FINISHED"}
    assert head.data.voxel_optics.transfer_2d_json == ""
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine) == {"FINISHED"}


def test_iso_values_outside_the_volume_are_refused_and_change_nothing(head):
    classify = head.data.voxel_optics_classify
    classify.boundary_values[0] = 1e6
    with pytest.raises(RuntimeError, match="expected iso values within the volume's values"):
        bpy.ops.voxel_optics.apply_boundaries()
    assert head.data.voxel_optics.transfer_2d_json == ""


def test_a_spec_shows_boundaries_in_batch_and_save_spec_writes_them_back(clean_scene, extension, tmp_path):
    """transfer_function.boundaries (core.spec): the 2D function on top of the preset's colours, rendered by the
    engine through the batch command's code (the Render Spec operator); Save Spec writes the boundaries back."""
    from test_batch import read_pixels, write_spec

    spec = write_spec(
        tmp_path,
        input={"path": MRI, "downsample": 4},
        transfer_function={"preset": "mri_t1_head", "boundaries": {"iso_values": [40.0], "thickness": 2.0}},
        mode="EMISSION_ABSORPTION",
        engine="VOXEL_OPTICS",
        resolution=[32, 32],
        output={"path": "head.exr"},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    obj = bpy.context.active_object
    tf2d = TransferFunction2D.from_dict(json.loads(obj.data.voxel_optics.transfer_2d_json))
    assert tf2d.metadata["levoy"]["iso_values"] == [40.0] and tf2d.metadata["levoy"]["thickness"] == 2.0
    assert read_pixels(tmp_path / "head.exr")[..., :3].max() > 0.05
    assert bpy.ops.voxel_optics.save_spec(filepath=str(tmp_path / "saved.json")) == {"FINISHED"}
    saved = json.loads((tmp_path / "saved.json").read_text())["transfer_function"]["boundaries"]
    assert saved["iso_values"] == [40.0] and saved["thickness"] == 2.0
    bad = write_spec(
        tmp_path,
        input={"path": MRI, "downsample": 4},
        transfer_function={"preset": "mri_t1_head", "boundaries": {"iso_values": [9999.0]}},
        engine="VOXEL_OPTICS",
    )
    with pytest.raises(RuntimeError, match="transfer_function.boundaries: expected boundaries of the volume's values"):
        bpy.ops.voxel_optics.render_spec(filepath=bad)
