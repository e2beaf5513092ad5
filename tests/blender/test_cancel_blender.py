"""Cancelling long work in real Blender through the API (core.cancel: a token a script's other thread, a timer or a
signal handler cancels): the import and the engine's render stop within a second, and the scene and the cache
folder are as before. (Esc in the real window: tests/binary/test_cancel_window.py.)

The token is the installed extension's (`bl_ext.user_default.voxel_optics.core.cancel`), as a script's would be:
the source tree's copy the tests import elsewhere is another module, with another context variable."""

import importlib
import os
import threading
import time

import numpy as np
import pytest

from blender_env import bpy, scene_state


@pytest.fixture(scope="module")
def cancel(extension):
    return importlib.import_module(f"{extension}.core.cancel")


@pytest.fixture(scope="module")
def big_nifti(tmp_path_factory):
    """A gzip NIfTI of 64 MB of noise: a second or more to read and convert here."""
    import nibabel

    path = tmp_path_factory.mktemp("big") / "noise.nii.gz"
    data = np.random.default_rng(0).integers(0, 4000, (256, 256, 256), dtype=np.int16)
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(path))
    return str(path)


def _cancel_after(cancel, seconds):
    token = cancel.Token()
    timer = threading.Timer(seconds, token.cancel)
    timer.start()
    return token, timer


@pytest.mark.parametrize("after", [0.05, 0.4, 0.9])
def test_an_import_cancelled_through_the_api_stops_within_a_second_and_changes_nothing(
    clean_scene, extension, cancel, big_nifti, after, capfd
):
    """Cancelled while reading (0.05 s), while reading or converting (0.4 s, 0.9 s): the operator ends
    {'CANCELLED'} within a second of the cancel, with no object, datablock or cache file left."""
    cache = bpy.path.abspath(bpy.context.preferences.addons[extension].preferences.cache_dir)
    os.makedirs(cache, exist_ok=True)
    before = scene_state(cache)
    token, timer = _cancel_after(cancel, after)
    started = time.perf_counter()
    with cancel.scope(token):
        result = bpy.ops.voxel_optics.import_volume(filepath=big_nifti)
    took = time.perf_counter() - started
    timer.cancel()
    assert result == {"CANCELLED"}, f"the import finished in {took:.2f} s before the cancel at {after} s"
    assert took < after + 1.0, took
    assert scene_state(cache) == before
    assert "Import of noise.nii.gz cancelled while" in capfd.readouterr().out  # the operator's WARNING


def test_an_uncancelled_import_of_the_same_file_still_works(clean_scene, cancel, big_nifti):
    """(The test above can fail only if this one passes: the file imports when nobody cancels.)"""
    token = cancel.Token()
    with cancel.scope(token):
        assert bpy.ops.voxel_optics.import_volume(filepath=big_nifti) == {"FINISHED"}
    assert bpy.context.active_object.data.voxel_optics.grid_shape[:] == (256, 256, 256)


def test_a_cancelled_engine_render_returns_early_without_a_result(clean_scene, cancel):
    """The engine checks the token between bands of rows (as it checks Esc): a cancelled render returns at the
    next band, and gives no result rather than a part of one (the rows not rendered would hold garbage)."""
    bpy.ops.voxel_optics.add_sample_volume(resolution=64)
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = 64
    bpy.ops.render.render()  # the kernel compiled and loaded: the renders below are renders only
    size, whole = 1000, 0.0
    while whole < 1.5 and size <= 8000:  # big enough to take over a second on this machine, however fast it is
        size *= 2
        scene.render.resolution_x = scene.render.resolution_y = size
        started = time.perf_counter()
        bpy.ops.render.render()
        whole = time.perf_counter() - started
    del scene["voxel_optics_last_render"]
    token, timer = _cancel_after(cancel, 0.2)
    started = time.perf_counter()
    with cancel.scope(token):
        bpy.ops.render.render()
    took = time.perf_counter() - started
    timer.cancel()
    assert whole > 1.0, f"the whole render took {whole:.2f} s: too short to cancel in the middle"
    assert took < min(1.2, 0.5 * whole), (took, whole)
    assert "voxel_optics_last_render" not in scene  # it wrote no result (the report comes with one)


def test_apply_mode_cancelled_through_the_api_changes_nothing(clean_scene, extension, cancel, big_nifti):
    """Apply Mode to Cycles makes its grids (level of detail, sparsity, the prepared file) before it touches the
    scene: cancelled then, the volume keeps its material, file and mode, and the cache holds no new file."""
    cache = bpy.path.abspath(bpy.context.preferences.addons[extension].preferences.cache_dir)
    assert bpy.ops.voxel_optics.import_volume(filepath=big_nifti) == {"FINISHED"}
    obj = bpy.context.active_object
    assert bpy.ops.voxel_optics.set_mode(engine="VOXEL_OPTICS") == {"FINISHED"}

    def look():
        settings = obj.data.voxel_optics
        return (scene_state(cache), obj.data.filepath, obj.active_material.name, settings.engine, settings.applied)

    before = look()
    token, timer = _cancel_after(cancel, 0.3)
    started = time.perf_counter()
    with cancel.scope(token):
        result = bpy.ops.voxel_optics.set_mode(engine="CYCLES", quality="FINAL")
    took = time.perf_counter() - started
    timer.cancel()
    assert result == {"CANCELLED"}, f"Apply Mode finished in {took:.2f} s, before the cancel at 0.3 s"
    assert took < 1.3, took
    assert look() == before
    assert bpy.ops.voxel_optics.set_mode(engine="CYCLES", quality="FINAL") == {"FINISHED"}  # uncancelled: it works
    assert look() != before


def test_a_spec_render_cancelled_through_the_api_says_so(clean_scene, cancel, tmp_path, capfd):
    from test_batch import write_spec

    token = cancel.Token()
    token.cancel()
    with cancel.scope(token):
        assert bpy.ops.voxel_optics.render_spec(filepath=write_spec(tmp_path)) == {"CANCELLED"}
    assert "Render Spec: cancelled" in capfd.readouterr().out
    assert not (tmp_path / "image.exr").exists()
