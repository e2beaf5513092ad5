"""A time series (a 4D NIfTI → a VDB sequence) plays as an animation in every renderer that reads the files
itself: the Voxel Optics engine shows the frame Blender's sequence rule picks (core.sequence), as Cycles does."""

import json

import numpy as np
import pytest

from blender_env import bpy, render_to_array


@pytest.fixture
def series(clean_scene, extension, tmp_path):
    """Three frames of a cube whose value is 100, 200, 300: frame k's MIP is k times as bright as frame 1's."""
    import nibabel

    data = np.zeros((16, 16, 16, 3), dtype=np.float32)
    for t in range(3):
        data[4:12, 4:12, 4:12, t] = 100.0 * (t + 1)
    path = tmp_path / "series.nii.gz"
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(path))
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path)) == {"FINISHED"}
    obj = bpy.context.active_object
    grey = {"name": "grey", "color_points": [[0, 0, 0, 0], [300, 1, 1, 1]], "opacity_points": [[0, 0], [300, 1]]}
    obj.data.voxel_optics.transfer_function_json = json.dumps(grey)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = 24
    return obj


def _brightest(scene, tmp_path, frame):
    scene.frame_set(frame)
    image = render_to_array(scene, tmp_path / f"frame_{frame}.exr")
    report = json.loads(scene["voxel_optics_last_render"])
    return float(image[..., :3].max()), report


def test_the_engine_shows_each_frame_of_the_series(series, tmp_path):
    scene = bpy.context.scene
    seen = {frame: _brightest(scene, tmp_path, frame) for frame in (1, 2, 3)}
    assert [round(seen[f][0] / seen[1][0], 3) for f in (1, 2, 3)] == [1.0, 2.0, 3.0]  # MIP of 100, 200, 300
    assert [seen[f][1]["series_file"][-9:] for f in (1, 2, 3)] == ["_0001.vdb", "_0002.vdb", "_0003.vdb"]


def test_the_engine_follows_the_sequences_start_offset_and_mode(series, tmp_path):
    scene, volume = bpy.context.scene, series.data
    volume.frame_start, volume.frame_offset = 5, 1  # scene frame 5 shows file 2 (Blender: offset added last)
    brightest, report = _brightest(scene, tmp_path, 5)
    assert report["series_file"].endswith("_0002.vdb")
    volume.frame_offset, volume.sequence_mode = 0, "CLIP"
    brightest, report = _brightest(scene, tmp_path, 9)  # past the series: nothing, as Cycles shows
    assert brightest == 0.0 and report.get("empty")
    volume.sequence_mode = "EXTEND"
    brightest, report = _brightest(scene, tmp_path, 9)
    assert report["series_file"].endswith("_0003.vdb") and brightest > 0.5


def test_the_osl_ray_marcher_follows_the_series_too(series, tmp_path):
    """OSL's atlases are the frame's (adapter.backends.follow_series_osl on frame change), not the first frame's."""
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="OSL", quality="DRAFT", jitter=False) == {"FINISHED"}
    scene = bpy.context.scene
    scene.cycles.samples = 1
    brightest = {}
    for frame in (1, 3, 2):
        scene.frame_set(frame)
        brightest[frame] = float(render_to_array(scene, tmp_path / f"osl_{frame}.exr")[..., :3].max())
    assert [round(brightest[f] / brightest[1], 2) for f in (1, 2, 3)] == [1.0, 2.0, 3.0], brightest
    series.data.sequence_mode = "CLIP"
    scene.frame_set(9)  # past the series: the box is hidden, as Cycles shows nothing of a clipped series
    assert float(render_to_array(scene, tmp_path / "osl_9.exr")[..., :3].max()) == 0.0
