"""Label maps in Blender (core.labels, adapter.labels): the shared nuclei segmentation imports as one, shows a row
per label, renders in the Voxel Optics engine as the reference does, and bad input changes nothing."""

import importlib
import json
import os

import numpy as np
import pytest

from blender_env import ROOT, bpy, render_to_array, scene_state
from voxel_optics.core import labels, march, reference
from voxel_optics.core.camera import Camera

VOLUMES = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
NUCLEI_LABELS = os.path.join(VOLUMES, "microscopy_nuclei_labels.tif")
POTENTIAL = os.path.join(VOLUMES, "protein_potential_mache.dx.gz")


def _import_labels(**options):
    assert bpy.ops.voxel_optics.import_volume(filepath=NUCLEI_LABELS, **options) == {"FINISHED"}
    return bpy.context.active_object


def _small_render(scene, size=(64, 48)):
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100


def test_the_nuclei_segmentation_imports_as_a_label_map_with_a_row_per_label(clean_scene, extension):
    obj = _import_labels()
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    assert settings.modality == "LABELS"
    table = labels.LabelTable.from_json(json.loads(settings.label_table_json))
    assert table.values() == list(range(21))  # 20 nuclei and the background (../shared/data/README.md)
    assert [row.value for row in classify.labels] == list(range(21))
    assert not classify.labels[0].visible and all(row.visible for row in classify.labels[1:])
    assert len({tuple(row.colour) for row in classify.labels[1:]}) == 20  # each nucleus its own colour
    assert classify.automatic_choice.startswith("Label map: 21 labels")


def test_the_engine_renders_the_labels_as_the_reference_does_and_follows_a_hidden_label(
    clean_scene, extension, tmp_path
):
    obj = _import_labels()
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    scene = bpy.context.scene
    _small_render(scene)
    image = render_to_array(scene, tmp_path / "labels.exr")[..., :3]
    assert image.max() > 0.2
    # the reference: the grid Blender loaded, renumbered, sampled nearest, through the same camera
    from voxel_optics.core import vdb as core_vdb

    settings = obj.data.voxel_optics
    data = core_vdb.read_vdb(bpy.path.abspath(settings.values_path), grid_name="density").data
    table = labels.LabelTable.from_json(json.loads(settings.label_table_json))
    indices, _ = labels.indexed(data, table)
    index_to_scene = np.array(json.loads(settings.affine_json))
    import importlib

    camera = Camera.from_dict(importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene).to_dict())
    want = reference.render(
        march.GridField(indices, nearest=True),
        index_to_scene,
        labels.transfer_function(table),
        camera,
        "EMISSION_ABSORPTION",
        step_voxels=0.5,
        voxel_size=settings.voxel_size,
    ).image
    assert float(np.sqrt(np.mean((image - want) ** 2))) < 0.02
    brightest = tuple(int(v) for v in np.unravel_index(np.argmax(image.sum(axis=2)), image.shape[:2]))
    classify = obj.data.voxel_optics_classify
    for row in classify.labels[1:]:
        row.visible = False  # every nucleus hidden, one row at a time, as a user clicks the eyes
    assert not any(
        lab.visible for lab in labels.LabelTable.from_json(json.loads(settings.label_table_json)).labels.values()
    )
    hidden = render_to_array(scene, tmp_path / "hidden.exr")[..., :3]
    assert hidden.max() < 1e-6, hidden[brightest]  # the engine rendered the edited table


def test_cycles_draws_labels_from_indicator_grids_and_pre_integration_is_refused(clean_scene, extension, monkeypatch):
    """Cycles draws the 20 nuclei from indicator grids, nuclei that touch in different ones (the prepared file holds
    two: core.labels.label_groups); past core.labels.MAX_INDICATOR_LABELS it falls back to the table's step function
    and says it may blend labels."""
    obj = _import_labels()
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES", quality="DRAFT") == {"FINISHED"}
    report = json.loads(bpy.context.scene["voxel_optics_mode_report"])
    assert "indicator grids" in report["labels"] and "labels_note" not in report
    drawn = [row.value for row in obj.data.voxel_optics_classify.labels if row.visible and row.opacity > 0]
    grids = {grid.name for grid in obj.data.grids}
    assert len(drawn) == 20 and grids == {"density", labels.indicator_name(0), labels.indicator_name(1)}
    monkeypatch.setattr(importlib.import_module(f"{extension}.core.labels"), "MAX_INDICATOR_LABELS", 19)
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES", quality="DRAFT") == {"FINISHED"}
    report = json.loads(bpy.context.scene["voxel_optics_mode_report"])
    assert "more than 19 labels" in report["labels_note"] and {grid.name for grid in obj.data.grids} == {"density"}
    before = bpy.context.active_object.data.voxel_optics.classification
    with pytest.raises(RuntimeError, match="label map: classification must be Post"):
        bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS", classification="PREINTEGRATED")
    assert bpy.context.active_object.data.voxel_optics.classification == before


def test_a_label_table_file_names_the_labels(clean_scene, extension, tmp_path):
    table = tmp_path / "nuclei.txt"
    table.write_text('0 0 0 0 0 0 0 "Clear Label"\n3 255 0 0 1 1 1 "third nucleus"\n7 0 0 255 0.5 0 1 "seventh"\n')
    obj = _import_labels(label_table=str(table))
    rows = {row.value: row for row in obj.data.voxel_optics_classify.labels}
    assert rows[3].name == "third nucleus" and tuple(rows[3].colour) == pytest.approx((1.0, 0.0, 0.0))
    assert rows[7].name == "seventh" and not rows[7].visible
    assert rows[5].name == "label 5" and rows[5].visible  # not in the file: a default colour


@pytest.mark.parametrize(
    "options, said",
    [
        ({"filepath": POTENTIAL, "labels": "LABELS"}, "a label map holds whole numbers, found fractions"),
        ({"filepath": NUCLEI_LABELS, "label_table": "/nonexistent/colours.ctbl"}, "colours.ctbl: cannot be read"),
    ],
)
def test_bad_label_input_is_refused_and_changes_nothing(clean_scene, extension, options, said):
    import importlib

    cache = importlib.import_module(extension + ".adapter.paths").cache_dir(bpy.context)
    before = scene_state(cache)
    with pytest.raises(RuntimeError, match=said):
        bpy.ops.voxel_optics.import_volume(**options)
    assert scene_state(cache) == before


def test_a_preset_applied_to_a_label_map_makes_it_an_intensity_volume(clean_scene, extension):
    obj = _import_labels()
    obj.data.voxel_optics_classify.preset = "grey_ramp"
    assert bpy.ops.voxel_optics.apply_preset() == {"FINISHED"}
    assert obj.data.voxel_optics.label_table_json == "" and len(obj.data.voxel_optics_classify.labels) == 0
    assert bpy.ops.voxel_optics.show_all_labels.poll() is False  # no label rows to act on


@pytest.fixture
def red_against_blue(clean_scene, extension, tmp_path):
    """A NIfTI of intent NIFTI_INTENT_LABEL: label 1 (red) against label 3 (blue), green label 2 deep inside the
    blue block (8 voxels of opacity 0.8 in front of it: < 1e-5 of its green reaches a pixel), so that the renumbered
    labels are red 2, green 3, blue 4 and a sample interpolated between red and blue would be green."""
    import nibabel

    data = np.zeros((40, 24, 24), dtype=np.int16)
    data[2:20, 2:22, 2:22], data[20:38, 2:22, 2:22] = 1, 3
    data[28:30, 11:13, 11:13] = 2
    image = nibabel.Nifti1Image(data, np.eye(4))
    image.header.set_intent("label")
    path = tmp_path / "two.nii.gz"
    nibabel.save(image, str(path))
    table = tmp_path / "rgb.txt"
    table.write_text('0 0 0 0 0 0 0 "Clear"\n1 255 0 0 1 1 1 "red"\n2 0 255 0 1 1 1 "green"\n3 0 0 255 1 1 1 "blue"\n')
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path), label_table=str(table)) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.data.voxel_optics.modality == "LABELS"  # told by the header (Automatic)
    scene = bpy.context.scene
    assert bpy.ops.voxel_optics.frame_camera(azimuth=20.0, elevation=25.0) == {"FINISHED"}
    _small_render(scene, (48, 32))
    return obj


@pytest.mark.parametrize("engine", ["VOXEL_OPTICS", "OSL", "CYCLES", "EEVEE"])
def test_between_red_and_blue_labels_no_renderer_shows_green(red_against_blue, engine, tmp_path):
    """The engine and OSL sample the nearest voxel, Cycles and EEVEE draw each label where its indicator exceeds ½
    (core.labels.indicator_grids): none shows label 2's green where red meets blue."""
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine, jitter=False) == {"FINISHED"}
    bpy.context.scene.cycles.samples = 16
    image = render_to_array(bpy.context.scene, tmp_path / f"{engine}.exr")[..., :3]
    assert image[..., 0].max() > 0.2 and image[..., 2].max() > 0.2  # both labels seen
    assert image[..., 1].max() < 1e-4, image[..., 1].max()  # and no green between them


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_through_the_table_alone_cycles_and_eevee_do_show_green(
    red_against_blue, extension, engine, tmp_path, monkeypatch
):
    """What the test above guards against: with the indicator grids off (more labels than
    core.labels.MAX_INDICATOR_LABELS) Cycles and EEVEE read the label values through the step function, and where
    red meets blue the interpolated 2 is green."""
    monkeypatch.setattr(importlib.import_module(f"{extension}.core.labels"), "MAX_INDICATOR_LABELS", 1)
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine) == {"FINISHED"}
    bpy.context.scene.cycles.samples = 16
    image = render_to_array(bpy.context.scene, tmp_path / f"{engine}.exr")[..., :3]
    assert image[..., 1].max() > 0.01, image[..., 1].max()
