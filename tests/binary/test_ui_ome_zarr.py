"""An OME-Zarr in a real window: Debian's Blender 4.3.2 under Xvfb walks the workflow (tools/ui_walk.py) on the MRI
head written as an NGFF 0.4 pyramid by zarr-python; the import reads the level the framed camera needs, the sidebar
says which (ui_import.png, looked at; not a golden picture), and the engine's viewport and render draw it."""

import os
import shutil

import pytest

from binary_env import OUT, SHARED_DATA, image_stats, walk_ui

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
    walk = walk_ui("ui_walk_zarr", folder, store, env=blender_env)
    assert walk["log"]["ok"], (walk["log"]["error"], walk["result"].describe())
    return walk


def test_the_import_reads_the_level_the_framed_camera_needs(walk):
    pyramid = walk["steps"]["import"]["state"]["volume"]["pyramid"]
    assert pyramid is not None and pyramid["rule"] and 0 <= pyramid["level"] < 3, pyramid
    assert pyramid["chunks_read"] > 0 and os.path.isfile(os.path.join(walk["folder"], "ui_import.png"))


def test_the_viewport_and_the_render_draw_it(walk):
    preview = walk["steps"]["mode"]["viewport_render"]
    assert preview["ok"] and preview["coverage"] > 0.1, preview
    image = walk["steps"]["render"]["image"]
    assert image_stats([image])[image]["middle"]["coverage"] > 0.2
