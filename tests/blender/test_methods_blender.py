"""Shear-warp and splatting in Blender: set_mode(method=…), F12 renders of the two analytic cubes (the physics
checks of ray casting) and the MRI head, a render spec in batch, and what is refused."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_engine import _mri_scene
from test_modes_analytic import import_array, ortho_camera, pixel_centres, step_tf

from blender_env import bpy, render_to_array
from test_batch import RENDER_SPEC, read_pixels, vo_scene, write_spec  # noqa: F401  (vo_scene: a fixture)
from voxel_optics.core.spec import report_path

METHODS = ("SHEAR_WARP", "SPLATTING")
N, LO, HI = 24, 4, 20
MM = 0.001


def _render(scene, tmp_path, obj, mode, method):
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.voxel_optics.set_mode(mode=mode, engine="VOXEL_OPTICS", method=method) == {"FINISHED"}
    image = render_to_array(scene, tmp_path / f"{obj.name}_{mode}_{method}.exr")[..., :3]
    report = json.loads(scene["voxel_optics_last_render"])
    assert report["method"] == method, report
    return image


def _cube(tmp_path, depth, name):
    """The box LO..HI-1 across x and y, ``depth`` voxels deep along z (the view axis) in an N³ grid."""
    data = np.zeros((N, N, N), np.float32)
    data[LO:HI, LO:HI, LO : LO + depth] = 1.0
    return import_array(tmp_path, data, name, tf=step_tf())


@pytest.mark.parametrize("method", METHODS)
def test_the_two_cubes_obey_ray_castings_physics(clean_scene, tmp_path, method):
    """X-ray transmittance squares with depth (0.03 + 5 %), emission doubles (6 %), the MIP does not grow — on an
    axis-aligned orthographic view, rendered with F12 after set_mode(method=…)."""
    x, y = pixel_centres()
    half = (HI - LO) / 2 * MM
    inside = (np.abs(x) < half - 3 * MM) & (np.abs(y) < half - 3 * MM)
    images = {}
    for depth in (8, 16):
        obj = _cube(tmp_path, depth, f"cube{depth}")
        ortho_camera(clean_scene)  # (after the import, which frames the scene's camera on the volume)
        for other in bpy.data.objects:
            if other.type == "VOLUME":
                other.hide_render = other is not obj
        for mode in ("XRAY", "EMISSION", "MIP"):
            images[mode, depth] = _render(clean_scene, tmp_path, obj, mode, method)[inside]
    thin, thick = images["XRAY", 8], images["XRAY", 16]
    assert thin.max() < 0.6 and thin.min() > 0.2  # (light through 8 voxels of α 0.08: e^(−8σ) = 0.513)
    assert np.abs(thick - thin**2).max() <= 0.03 + 0.05 * thin.max() ** 2
    assert images["EMISSION", 8].min() > 0.3
    np.testing.assert_allclose(images["EMISSION", 16], 2 * images["EMISSION", 8], rtol=0.06)
    np.testing.assert_allclose(images["MIP", 16], images["MIP", 8], atol=1e-5)
    assert images["MIP", 8].min() > 0.9


@pytest.mark.parametrize("method", METHODS)
def test_the_mri_head_renders_close_to_ray_casting(clean_scene, extension, tmp_path, method):
    obj = _mri_scene(clean_scene, extension)
    clean_scene.render.resolution_x, clean_scene.render.resolution_y = 96, 80
    ray_cast = _render(clean_scene, tmp_path, obj, "EMISSION_ABSORPTION", "RAY_CASTING")
    image = _render(clean_scene, tmp_path, obj, "EMISSION_ABSORPTION", method)
    assert ray_cast.max() > 0.2
    rmse = float(np.sqrt(np.mean((image - ray_cast) ** 2)))
    print(f"{method}: RMSE {rmse:.4f} against ray casting (MRI head, 96×80)")
    assert 0 < rmse < 0.03
    assert obj.data.voxel_optics.method == method


def test_what_set_mode_refuses_changes_nothing(clean_scene, extension):
    obj = _mri_scene(clean_scene, extension)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    before = (obj.data.voxel_optics.mode, obj.data.voxel_optics.method, obj.data.voxel_optics.applied)
    for engine, mode, method, said in (
        ("EEVEE", "EMISSION_ABSORPTION", "SHEAR_WARP", "EEVEE does not render by Shear-Warp"),
        ("CYCLES", "EMISSION_ABSORPTION", "SPLATTING", "Cycles does not render by Splatting"),
        ("VOXEL_OPTICS", "SHADED", "SPLATTING", "Splatting renders EMISSION_ABSORPTION"),
    ):
        with pytest.raises(RuntimeError, match=said):
            bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine, method=method)
        assert (obj.data.voxel_optics.mode, obj.data.voxel_optics.method, obj.data.voxel_optics.applied) == before
    methods = obj.data.voxel_optics.bl_rna.properties["method"].enum_items.keys()
    assert methods == ["AUTO", "RAY_CASTING", "SHEAR_WARP", "SPLATTING", "VOLUME"]
    with pytest.raises(RuntimeError, match="classification must be Post"):
        bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS", method="SHEAR_WARP", classification="PARTIAL")
    assert clean_scene.render.engine == "VOXEL_OPTICS" and obj.data.voxel_optics.mode == "MIP"


def test_a_spec_renders_by_its_method_in_batch(vo_scene, tmp_path):  # noqa: F811
    spec = write_spec(tmp_path, engine="VOXEL_OPTICS", method="SHEAR_WARP", quality="STANDARD", samples=1)
    spec_ray = write_spec(tmp_path, "ray.json", engine="VOXEL_OPTICS", quality="STANDARD", samples=1)
    assert bpy.ops.voxel_optics.render_spec(filepath=spec, output=str(tmp_path / "operator.exr")) == {"FINISHED"}
    assert bpy.ops.voxel_optics.render_spec(filepath=spec_ray, output=str(tmp_path / "ray.exr")) == {"FINISHED"}
    command = [sys.executable, RENDER_SPEC, spec, "--output", str(tmp_path / "batch.exr"), "--user-dir", str(tmp_path)]
    # as a user's Blender: the compile-ahead worker installs the zip's kernel (without it the process compiles it)
    env = dict(os.environ, VOXEL_OPTICS_COMPILE_AHEAD="1")
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "EMISSION_ABSORPTION on VOXEL_OPTICS by Shear-Warp" in result.stdout, result.stdout[-2000:]
    with open(report_path(str(tmp_path / "batch.exr"))) as handle:
        assert json.load(handle)["spec"]["method"] == "SHEAR_WARP"

    operator, batch, ray = (read_pixels(tmp_path / f"{n}.exr")[..., :3] for n in ("operator", "batch", "ray"))
    np.testing.assert_allclose(batch, operator, atol=1e-5)
    assert ray.max() > 0.1 and 0 < np.sqrt(np.mean((operator - ray) ** 2)) < 0.05  # (a 24³ phantom at 40²)
