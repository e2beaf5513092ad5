"""An OME-Zarr in a real window: Debian's Blender 4.3.2 under Xvfb walks the workflow (tools/ui_walk.py) on the MRI
head written as an NGFF 0.4 pyramid by zarr-python; the import reads the level the framed camera needs, the sidebar
says which (ui_import.png, looked at; not a golden picture), and the engine's viewport and render draw it."""

import json
import os
import shutil

import pytest

from binary_env import OUT, ROOT, SHARED_DATA, image_stats, run_in_root

zarr = pytest.importorskip("zarr")
import ome_zarr_writer  # noqa: E402  (tools/)

from voxel_optics.core import io as core_io  # noqa: E402

MRI = os.path.join(SHARED_DATA, "volumes", "mri_head_colin27.nii.gz")


@pytest.fixture(scope="module")
def walk(blender_env):
    folder = os.path.join(OUT, "ui_zarr")
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    store = os.path.join(folder, "head.ome.zarr")
    ome_zarr_writer.write_volume(store, core_io.read(MRI), "0.4", levels=3, chunks=(32, 32, 32), name="head")
    command = ["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", "blender", "--window-geometry", "0", "0"]
    command += ["1600", "1000", "--python", os.path.join(ROOT, "tools", "ui_walk.py"), "--"]
    command += ["--volume", os.path.relpath(store, ROOT), "--out", folder, "--timeout", "1400"]
    result = run_in_root("ui_walk_zarr", command, env=blender_env, timeout=1500)
    log_path = os.path.join(folder, "ui_walk.json")
    assert os.path.isfile(log_path), result.describe()
    log = json.load(open(log_path))
    assert log["ok"], (log["error"], result.describe())
    return {"log": log, "folder": folder, "steps": {s["step"]: s for s in log["steps"]}}


def test_the_import_reads_the_level_the_framed_camera_needs(walk):
    pyramid = walk["steps"]["import"]["state"]["volume"]["pyramid"]
    assert pyramid is not None and pyramid["rule"] and 0 <= pyramid["level"] < 3, pyramid
    assert pyramid["chunks_read"] > 0 and os.path.isfile(os.path.join(walk["folder"], "ui_import.png"))


def test_the_viewport_and_the_render_draw_it(walk):
    preview = walk["steps"]["mode"]["viewport_render"]
    assert preview["ok"] and preview["coverage"] > 0.1, preview
    image = walk["steps"]["render"]["image"]
    assert image_stats([image])[image]["middle"]["coverage"] > 0.2
