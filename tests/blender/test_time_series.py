"""A time series (a 4D NIfTI → a VDB sequence) plays as an animation in every renderer that reads the files
itself: the Voxel Optics engine shows the frame Blender's sequence rule picks (core.sequence), as Cycles does."""

import importlib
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


def _frames(folder, count=3, shape=(16, 16, 16)):
    """One .npz per frame, a cube of value 100·(t + 1): the frames of a series named by folder/vol_*.npz."""
    paths = []
    for t in range(count):
        data = np.zeros(shape, dtype=np.float32)
        data[4:12, 4:12, 4:12] = 100.0 * (t + 1)
        path = folder / f"vol_{t:03d}.npz"
        np.savez(path, volume=data, affine=np.eye(4))
        paths.append(path)
    return paths


def _cache(extension):
    return bpy.path.abspath(bpy.context.preferences.addons[extension].preferences.cache_dir)


GREY = {"name": "grey", "color_points": [[0, 0, 0, 0], [300, 1, 1, 1]], "opacity_points": [[0, 0], [300, 1]]}


def test_files_selected_together_import_as_one_time_series(clean_scene, extension, tmp_path):
    """Several files chosen in the file browser (the operator's files) are the frames of one series: one object,
    a VDB sequence of as many frames, played in natural order (the engine's MIP of frame k is k times frame 1's)."""
    paths = _frames(tmp_path)
    files = [{"name": p.name} for p in reversed(paths)]  # (the browser's order is not the frames')
    assert bpy.ops.voxel_optics.import_volume(
        directory=str(tmp_path), files=files, filepath=str(paths[-1])
    ) == {"FINISHED"}  # fmt: skip
    obj = bpy.context.active_object
    assert obj.data.is_sequence and obj.data.frame_duration == 3
    assert obj.data.voxel_optics.source_path.endswith("vol_*.npz")
    obj.data.voxel_optics.transfer_function_json = json.dumps(GREY)
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = 24
    seen = [_brightest(scene, tmp_path, frame)[0] for frame in (1, 2, 3)]
    assert [round(s / seen[0], 3) for s in seen] == [1.0, 2.0, 3.0]
    from test_ui import FakeLayout

    log = []
    importlib.import_module(f"{extension}.addon.panels").draw_mode(FakeLayout(log), bpy.context)
    assert ("label", "Time Series: 3 frames") in log  # the Mode panel's box, with Blender's own settings:
    assert {("prop", name) for name in ("frame_start", "frame_offset", "sequence_mode")} <= set(log)


@pytest.mark.parametrize("what", ["part of a series", "frames that differ"])
def test_a_selection_that_is_not_one_series_is_refused_and_changes_nothing(clean_scene, extension, tmp_path, what):
    from blender_env import scene_state

    paths = _frames(tmp_path)
    if what == "frames that differ":
        np.savez(paths[1], volume=np.zeros((8, 8, 8), np.float32), affine=np.eye(4))
        chosen, said = paths, "frame 2 of the series with the shape of vol_000.npz"
    else:
        chosen, said = paths[:2], "every file the pattern matches"
    before = scene_state(_cache(extension))
    with pytest.raises(RuntimeError, match=said):
        bpy.ops.voxel_optics.import_volume(
            directory=str(tmp_path), files=[{"name": p.name} for p in chosen], filepath=str(chosen[0])
        )
    assert scene_state(_cache(extension)) == before


def test_a_spec_turntable_of_a_time_series_shows_each_frame_from_its_own_angle(clean_scene, extension, tmp_path):
    """A render spec whose input is a pattern of frame files, played from scene frame 1 and repeated (input.
    time_series), turned around in 4 frames: frame k shows the series' frame k (1, 2, 3, then 1 again) from the
    turntable's k-th angle. (Through the Render Spec operator: the batch command's code, adapter.render_job, which
    test_batch.py shows gives the operator's pixels.)"""
    from test_batch import read_pixels, write_spec

    _frames(tmp_path)
    spec = write_spec(
        tmp_path,
        input={"path": "vol_*.npz", "time_series": {"start": 1, "offset": 0, "mode": "REPEAT"}},
        transfer_function={"inline": GREY},
        mode="MIP",
        engine="VOXEL_OPTICS",
        resolution=[24, 24],
        animation={"kind": "TURNTABLE", "frames": 4, "degrees": 90},
        output={"path": "turn/t_###.exr"},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    obj = bpy.context.active_object
    assert (obj.data.frame_start, obj.data.frame_offset, obj.data.sequence_mode) == (1, 0, "REPEAT")
    images = [read_pixels(tmp_path / "turn" / f"t_{k:03d}.exr")[..., :3] for k in (1, 2, 3, 4)]
    brightest = [float(image.max()) for image in images]
    assert [round(b / brightest[0], 2) for b in brightest] == [1.0, 2.0, 3.0, 1.0]
    assert not np.allclose(images[3], images[0])  # the same frame of the series, seen from another angle
    reports = [json.loads((tmp_path / "turn" / f"t_{k:03d}.report.json").read_text()) for k in (1, 2, 3, 4)]
    assert [r["time_series"]["file"][-9:] for r in reports] == ["_0001.vdb", "_0002.vdb", "_0003.vdb", "_0001.vdb"]
    saved = bpy.ops.voxel_optics.save_spec(filepath=str(tmp_path / "saved.json"))
    assert saved == {"FINISHED"}
    written = json.loads((tmp_path / "saved.json").read_text())
    assert written["input"]["time_series"] == {"start": 1, "offset": 0, "mode": "REPEAT"}
    assert written["input"]["path"].endswith("vol_*.npz")


def test_a_spec_that_plays_a_single_volume_as_a_series_is_refused(clean_scene, extension, tmp_path):
    from blender_env import scene_state
    from test_batch import write_spec

    np.savez(tmp_path / "one.npz", volume=np.ones((8, 8, 8), np.float32), affine=np.eye(4))
    for path in ("sample:HEAD_PHANTOM:24:200", "one.npz"):
        spec = write_spec(tmp_path, input={"path": path, "time_series": {"mode": "REPEAT"}})
        before = scene_state(_cache(extension))
        with pytest.raises(RuntimeError, match="input.time_series: expected a time series input"):
            bpy.ops.voxel_optics.render_spec(filepath=spec)
        assert scene_state(_cache(extension)) == before
