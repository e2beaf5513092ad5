"""Label colours in a real window: Debian's Blender 4.3.2 under Xvfb walks the workflow on the shared nuclei
(tools/ui_walk.py --label-map): the classify step imports their segmentation too, picks it in the Classify panel's
Label Colours box and presses Colour by Labels; the engine's viewport and the render step then draw the nuclei in
their labels' colours. The sidebar scrolled to the box is screenshot as ui_classify_labels.png (looked at; not a
golden picture)."""

import json
import os
import shutil

import pytest

from binary_env import OUT, ROOT, SHARED_DATA, image_stats, walk_ui

VOLUMES = os.path.join(SHARED_DATA, "volumes")


@pytest.fixture(scope="module")
def walk(blender_env):
    folder = os.path.join(OUT, "ui_labels")
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    labels = os.path.relpath(os.path.join(VOLUMES, "microscopy_nuclei_labels.tif"), ROOT)
    options = ["--label-map", labels, "--preset", "microscopy_green", "--elevation", "60"]
    walk = walk_ui("ui_walk_labels", folder, os.path.join(VOLUMES, "microscopy_nuclei.tif"), *options, env=blender_env)
    assert walk["log"]["ok"], (walk["log"]["error"], walk["result"].describe())
    return walk


def test_the_label_map_colours_the_nuclei_from_the_classify_panel(walk):
    coloured = walk["steps"]["classify"]["label_colours"]
    assert coloured["import_result"] == ["FINISHED"] and coloured["result"] == ["FINISHED"], coloured
    assert json.loads(coloured["in_use"]) == {
        "source": "microscopy_nuclei_labels",
        "strength": 1.0,
        "unlabelled": "SHOW",
    }
    assert os.path.isfile(os.path.join(walk["folder"], "ui_classify_labels.png"))


def test_the_viewport_and_the_render_show_the_labels_colours(walk):
    """The green colour map (r = b = 0) alone gives no pixel whose red or blue exceeds its green; the labels' colours
    do (measured: 9 % of the render's covered middle, where the unlabelled voxels between the nuclei stay green)."""
    preview = walk["steps"]["mode"]["viewport_render"]
    assert preview["ok"] and preview["coverage"] > 0.1, preview
    image = walk["steps"]["render"]["image"]
    stats = image_stats([image])[image]["middle"]
    assert stats["coverage"] > 0.2 and stats["not_green"] > 0.04, stats
