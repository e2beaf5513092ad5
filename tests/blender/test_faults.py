"""Faults after import, in real Blender: the cache folder read-only or full, a source file deleted, a cache .vdb cut
short, gone or another program's. Each gives a clear message and, where the source is at hand, a rebuild — never a
crash or a black render without a word, and never a half-made object or a stray file."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from blender_env import ROOT, USER_DIR, bpy, read_image
from voxel_optics.core import vdb as core_vdb

CHILD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fault_child.py")


def _ball(folder, name="ball.npy", n=24):
    """A bright ball in a dark cube (voxels of 1 mm), as a .npy file."""
    x = np.linspace(-1.0, 1.0, n)
    r = np.sqrt(x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2)
    path = os.path.join(folder, name)
    np.save(path, np.clip(1.2 - r, 0.0, 1.0).astype(np.float32) * 1000.0)
    return path


def _state(cache):
    return (
        sorted(o.name for o in bpy.data.objects),
        len(bpy.data.volumes),
        sorted(os.listdir(cache)) if os.path.isdir(cache) else [],
    )


def _render(scene, path):
    scene.render.resolution_x = scene.render.resolution_y = 32
    scene.cycles.samples = 4
    scene.cycles.seed = 0
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return read_image(str(path))[..., :3]


def _imported(tmp_path, mode="EMISSION_ABSORPTION"):
    source = _ball(str(tmp_path))
    assert bpy.ops.voxel_optics.import_volume(filepath=source) == {"FINISHED"}
    obj = bpy.context.active_object
    assert bpy.ops.voxel_optics.set_mode(mode=mode, engine="CYCLES", quality="DRAFT") == {"FINISHED"}
    return obj, source


def _cut_short(path):
    whole = open(path, "rb").read()
    with open(path, "wb") as handle:
        handle.write(whole[: len(whole) // 2])


def _reopen(tmp_path):
    blend = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend, copy=True)
    return blend


def test_a_values_file_cut_short_is_rebuilt_when_the_file_opens(clean_scene, extension, tmp_path):
    from voxel_optics.adapter import grid_files

    obj, _ = _imported(tmp_path)
    before = _render(clean_scene, tmp_path / "before.exr")
    assert before.max() > 0.05, "the ball renders"
    values, prepared = grid_files.values_paths(obj)[0], bpy.path.abspath(obj.data.filepath)
    assert prepared != values  # Cycles renders prepared grids
    name, blend = obj.name, _reopen(tmp_path)
    _cut_short(values)
    os.remove(prepared)
    try:
        bpy.ops.wm.open_mainfile(filepath=blend)  # load_post: both written again from the source
        obj = bpy.data.objects[name]
        assert grid_files.problems(obj) == []
        assert core_vdb.cache_file_problem(values) is None and os.path.isfile(prepared)
        after = _render(bpy.context.scene, tmp_path / "after.exr")
        np.testing.assert_allclose(after, before, atol=1e-6)
    finally:  # the next tests start from an unsaved file, as they would without this one
        bpy.ops.wm.read_homefile()
    assert bpy.data.filepath == "" and extension in bpy.context.preferences.addons


def test_a_foreign_file_under_a_prepared_grid_name_is_replaced(clean_scene, tmp_path):
    from voxel_optics.adapter import grid_files
    from voxel_optics.core import _deps

    obj, _ = _imported(tmp_path)
    prepared = bpy.path.abspath(obj.data.filepath)
    openvdb = _deps.openvdb()
    grid = openvdb.FloatGrid()
    grid.copyFromArray(np.ones((4, 4, 4), np.float32))
    grid.name = "density"
    openvdb.write(prepared, grids=[grid])  # another program's file: whole, but not ours
    problems = grid_files.problems(obj)
    assert [p for p, _ in problems] == [prepared] and "not written by Voxel Optics" in problems[0][1]
    note = grid_files.describe(obj)
    assert "Rebuild Grids" in note and os.path.basename(prepared) in note, note
    assert bpy.ops.voxel_optics.rebuild_grids() == {"FINISHED"}
    assert grid_files.problems(obj) == [] and obj.data.grids.is_loaded


def test_a_damaged_cache_file_is_written_again_on_the_next_import(clean_scene, tmp_path):
    """The import reuses a cached file only when it is whole and holds what its name says."""
    source = _ball(str(tmp_path))
    assert bpy.ops.voxel_optics.import_volume(filepath=source) == {"FINISHED"}
    values = bpy.path.abspath(bpy.context.active_object.data.voxel_optics.values_path)
    expected = core_vdb.read_vdb(values).data
    _cut_short(values)
    assert bpy.ops.voxel_optics.import_volume(filepath=source) == {"FINISHED"}
    assert bpy.path.abspath(bpy.context.active_object.data.voxel_optics.values_path) == values
    np.testing.assert_array_equal(core_vdb.read_vdb(values).data, expected)


def test_with_the_source_and_the_cache_gone_every_path_says_so_and_changes_nothing(clean_scene, tmp_path):
    from voxel_optics.adapter import grid_files
    from voxel_optics.adapter.render_job import RenderError, render_frames, spec_from_scene

    obj, source = _imported(tmp_path)
    cache = os.path.dirname(bpy.path.abspath(obj.data.filepath))
    spec = spec_from_scene(bpy.context)
    os.remove(source)
    assert grid_files.problems(obj) == []  # the cached grids still render: the panel says the source is gone
    assert "is gone: the cached grids are used" in grid_files.source_gone(obj)
    shutil.rmtree(cache)
    note = grid_files.describe(obj)
    assert "is missing" in note and "is gone too: import the scan again" in note, note
    before = _state(cache)
    with pytest.raises(RuntimeError, match="is gone too"):
        bpy.ops.voxel_optics.rebuild_grids()
    with pytest.raises(RenderError, match="is gone too"):
        render_frames(bpy.context, spec, obj, {})
    assert bpy.ops.voxel_optics.set_mode(engine="VOXEL_OPTICS") == {"FINISHED"}
    from voxel_optics.engine.blender import EngineError, prepared_scene

    with pytest.raises(EngineError, match="is gone too"):
        prepared_scene(obj)
    assert _state(cache) == before


def _run_child(kind, tmp_path, source):
    """Import ``source`` in a child Blender whose cache folder is a tmpfs mounted in a user namespace (read-only, or
    a few kB: root passes a folder's permissions, not a mount's); its outcome as JSON."""
    if shutil.which("unshare") is None:
        pytest.skip("unshare (util-linux) is needed to mount a read-only or full folder")
    mounted = tmp_path / "mounted"
    mounted.mkdir()
    cache = mounted / "cache" if kind == "read-only, folder not made yet" else mounted
    script = [sys.executable, CHILD, kind, str(cache), source, USER_DIR]
    mount = 'mount -t tmpfs -o size=48k tmpfs "$1"' + ("" if kind == "full" else ' && mount -o remount,ro "$1"')
    command = ["unshare", "-rm", "sh", "-c", mount + ' && shift && exec "$@"', "sh"]
    result = subprocess.run(
        command + [str(mounted)] + script, capture_output=True, text=True, timeout=300, cwd=ROOT, env=dict(os.environ)
    )
    if "mount" in result.stderr and "Operation not permitted" in result.stderr:
        pytest.skip(f"this machine does not let a user namespace mount a tmpfs: {result.stderr.strip()[-300:]}")
    lines = [line for line in result.stdout.splitlines() if line.startswith("{")]
    assert result.returncode == 0 and lines, result.stdout[-3000:] + result.stderr[-3000:]
    return json.loads(lines[-1])


@pytest.mark.parametrize("kind", ["read-only", "read-only, folder not made yet", "full"])
def test_a_cache_folder_that_cannot_take_the_file_refuses_the_import_cleanly(tmp_path, extension, kind):
    """A cache folder on a read-only or a full disk: the import is refused with what failed, where, and the
    preference that moves the cache; the scene and the folder are as before (no half-made object, no stray file)."""
    outcome = _run_child(kind, tmp_path, _ball(str(tmp_path), n=48))  # 442 kB of float32 for a 48 kB disk
    assert outcome["raised"], outcome
    message = outcome["message"]
    assert "Cache Folder (Preferences › Add-ons › Voxel Optics)" in message, message
    if kind == "full":
        assert "cut short while writing" in message and "Free space there, or choose" in message, message
    else:
        assert "Read-only file system" in message and "Choose another" in message, message
    assert outcome["before"] == outcome["after"], outcome
    assert outcome["cache_after"] == [], outcome


def test_a_source_that_changed_since_import_is_not_rebuilt_from(clean_scene, tmp_path):
    """The values are written again only when the source reads as it did: a file edited since would put other
    values under the old name (and the transfer function, histogram and range would no longer fit)."""
    from voxel_optics.adapter import grid_files

    obj, source = _imported(tmp_path)
    np.save(source, np.load(source) * 0.5)
    values = grid_files.values_paths(obj)[0]
    os.remove(values)
    with pytest.raises(RuntimeError, match="has changed since it was imported"):
        bpy.ops.voxel_optics.rebuild_grids()
    assert not os.path.exists(values)


FAULTS = {  # the README's fault table: each row's label → what its message says (checked by the tests above)
    "a cache folder on a read-only disk": "Read-only file system. Choose another Cache Folder",
    "a cache folder that cannot be made": "cannot make the cache folder",
    "a full disk while writing the cache": "was cut short while writing",
    "a cache .vdb cut short, found when the .blend opens": "rebuilt",
    "a cache .vdb cut short, met by the next import": "written again",
    "another program's .vdb under a cache file's name": "was not written by Voxel Optics",
    "the source file deleted after import": "is gone: the cached grids are used",
    "the source and the cache both gone": "is gone too: import the scan again",
    "the source changed since import, the cache gone": "has changed since it was imported",
    # cancels: tests/blender/test_cancel_blender.py, test_batch.py, (Esc) tests/binary/test_cancel_window.py
    "Esc during an import (the window)": "cancelled: nothing was changed",
    "Esc during Apply Mode (its grids made in the background)": "cancelled: nothing was changed",
    "Esc during an F12 render with the Voxel Optics engine": "Voxel Optics render cancelled",
    "a script's cancel token during an import or Apply Mode": "cancelled while reading voxels: nothing was changed",
    "SIGTERM during a batch render": "cancelled (SIGTERM or a cancel call)",
    "several specs, some of them bad": "0 of 2 spec(s) done, 1 failed",
}


def test_the_readme_lists_every_fault():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    table = text.split("<!-- fault table -->")[1].strip().split("\n\n")[0]
    rows = {}
    for line in table.splitlines()[2:]:
        label, said = (cell.strip() for cell in line.strip("|").split(" | ", 1))
        rows[label] = said
    assert sorted(rows) == sorted(FAULTS)
    for label, fragment in FAULTS.items():
        assert fragment in rows[label], (label, rows[label])
