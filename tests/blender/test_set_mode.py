"""set_mode through the operator: every engine's path, the OSL MIP against the reference, and clear refusals."""

import json

import numpy as np
import pytest

from blender_env import ROOT, bpy, render_to_array
from voxel_optics.core import reference
from voxel_optics.core.transfer import TransferFunction

MRI = f"{ROOT}/../shared/data/volumes/mri_head_colin27.nii.gz"


def _scene_with_mri(scene):
    assert bpy.ops.voxel_optics.import_volume(filepath=MRI, downsample=4) == {"FINISHED"}
    obj = bpy.context.active_object
    assert bpy.ops.voxel_optics.frame_camera(azimuth=20.0, elevation=10.0) == {"FINISHED"}
    scene.render.resolution_x, scene.render.resolution_y = 40, 36
    return obj


def _core_camera(scene, extension):
    import importlib

    from voxel_optics.core.camera import Camera

    installed = importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene)
    return Camera.from_dict(installed.to_dict())  # the installed package's class → this source tree's


def test_osl_mip_of_a_real_volume_matches_the_reference(clean_scene, extension, tmp_path):
    obj = _scene_with_mri(clean_scene)
    grey = TransferFunction(
        name="grey",
        color_points=np.array([[0.0, 0, 0, 0], [255.0, 1, 1, 1]]),
        opacity_points=np.array([[0.0, 1.0], [255.0, 1.0]]),
    )
    obj.data.voxel_optics.transfer_function_json = json.dumps(grey.to_dict())
    result = bpy.ops.voxel_optics.set_mode(mode="MIP", engine="OSL", quality="STANDARD", jitter=False)
    assert result == {"FINISHED"}
    assert obj.hide_render and bpy.data.objects.get(f"VO OSL box {obj.name}") is not None
    clean_scene.cycles.filter_width = 0.01  # pixel centres, as the reference samples
    image = render_to_array(clean_scene, tmp_path / "mip.exr")[..., :3]
    import importlib

    volume_object = importlib.import_module(extension + ".adapter.volume_object")
    data = volume_object.values_volume(obj).data
    index_to_scene = np.array(json.loads(obj.data.voxel_optics.affine_json))
    want = reference.render(
        data,
        index_to_scene,
        grey,
        _core_camera(clean_scene, extension),
        "MIP",
        step_voxels=1.0,
        voxel_size=obj.data.voxel_optics.voxel_size,
    ).image
    rmse = float(np.sqrt(np.mean((image - want) ** 2)))
    assert want.max() > 0.5, "the reference MIP should show the head"
    assert rmse <= 2e-3, rmse


def test_switching_back_to_cycles_removes_the_osl_box(clean_scene):
    obj = _scene_with_mri(clean_scene)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="OSL") == {"FINISHED"}
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES") == {"FINISHED"}
    assert not obj.hide_render and bpy.data.objects.get(f"VO OSL box {obj.name}") is None
    assert clean_scene.render.engine == "CYCLES" and clean_scene.cycles.volume_bounces == 0


def test_lit_mode_sets_scattering_settings(clean_scene):
    _scene_with_mri(clean_scene)
    assert bpy.ops.voxel_optics.set_mode(mode="LIT", engine="CYCLES", phase="RAYLEIGH") == {"FINISHED"}
    assert clean_scene.cycles.volume_bounces > 0
    material = bpy.context.active_object.data.materials[0]
    scatter = next(n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeVolumeScatter")
    assert scatter.phase == "RAYLEIGH"


@pytest.mark.parametrize(
    "mode, engine, says",
    [("MIP", "CYCLES", "OSL"), ("SHADED", "EEVEE", "OSL"), ("LIT", "OSL", "OSL ray-marcher renders")],
)
def test_impossible_combinations_are_refused_clearly(clean_scene, mode, engine, says):
    obj = _scene_with_mri(clean_scene)
    before = obj.data.materials[0].name if obj.data.materials else None
    with pytest.raises(RuntimeError, match=says):
        bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine)
    assert obj.data.voxel_optics.mode == "EMISSION_ABSORPTION"
    assert (obj.data.materials[0].name if obj.data.materials else None) == before


def test_transfer_function_lut_holds_the_optical_thickness(clean_scene):
    """The TF group's LUT holds −ln(1 − α) per reference length, computed in float64 when it is made (the
    node tree only divides by Δ0): α = 3e-8, which ln(1 − α) in float32 once made σ = 0, keeps its σ."""
    obj = _scene_with_mri(clean_scene)
    settings = obj.data.voxel_optics
    faint = TransferFunction("faint", [[0.0, 1, 1, 1], [255.0, 1, 1, 1]], [[0.0, 3e-8], [255.0, 0.9]])
    settings.transfer_function_json = json.dumps(faint.to_dict())
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES") == {"FINISHED"}
    group = bpy.data.node_groups[f"VO TF {obj.data.name}"]
    assert "Thickness" in group.interface.items_tree
    lut = next(n for n in group.nodes if n.bl_idname == "ShaderNodeTexImage").image
    thickness = np.array(lut.pixels[:]).reshape(-1, 4)[:, 3]
    assert thickness[0] == pytest.approx(3e-8, rel=1e-6)
    assert thickness[-1] == pytest.approx(-np.log1p(-0.9), rel=1e-6)


def test_transfer_function_group_is_rebuilt_in_place(clean_scene):
    """Editing the TF rebuilds its node group and LUT in place: the same datablocks, new values."""
    obj = _scene_with_mri(clean_scene)
    settings = obj.data.voxel_optics
    tf = TransferFunction.from_dict(json.loads(settings.transfer_function_json))
    group = bpy.data.node_groups[f"VO TF {obj.data.name}"]
    lut = next(n for n in group.nodes if n.bl_idname == "ShaderNodeTexImage").image
    before = np.array(lut.pixels[:]).reshape(-1, 4)
    red = TransferFunction(
        name=tf.name, color_points=np.array([[0.0, 1, 0, 0], [255.0, 1, 0, 0]]), opacity_points=tf.opacity_points
    )
    settings.transfer_function_json = json.dumps(red.to_dict())
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES") == {"FINISHED"}
    assert bpy.data.node_groups[f"VO TF {obj.data.name}"] == group
    image = next(n for n in group.nodes if n.bl_idname == "ShaderNodeTexImage").image
    after = np.array(image.pixels[:]).reshape(-1, 4)
    assert image == lut and not np.allclose(before[:, :3], after[:, :3])
    assert np.allclose(after[:, 0], 1.0) and np.allclose(after[:, 1:3], 0.0)
    material = obj.data.materials[0]
    assert any(n.bl_idname == "ShaderNodeGroup" and n.node_tree == group for n in material.node_tree.nodes)


def test_apply_mode_says_one_readable_line_and_keeps_the_details(clean_scene, capfd):
    """Apply Mode once reported its whole report (level of detail, sparsity: a JSON dump) as the user's message."""
    _scene_with_mri(clean_scene)
    capfd.readouterr()
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES", quality="STANDARD") == {
        "FINISHED"
    }
    out = capfd.readouterr().out
    said = [line for line in out.splitlines() if line.startswith("Info: ")]
    assert len(said) == 1 and len(said[0]) < 200, said
    assert said[0].startswith("Info: Emission–Absorption with Cycles, Standard quality; transfer function "), said
    details = json.loads(clean_scene["voxel_optics_mode_report"])
    assert details["mode"] == "EMISSION_ABSORPTION" and "prepared_grids" in details
    assert "Voxel Optics: set_mode {" in out  # the details on the console
