"""An intensity volume coloured by the label map that segments it (core.labelled, adapter.labelled): the shared
nuclei coloured by their segmentation in the engine, Cycles and EEVEE as the reference draws them; bad input
changes nothing."""

import json
import os

import numpy as np
import pytest

from blender_env import ROOT, bpy, render_to_array, scene_state
from voxel_optics.core import labels, reference
from voxel_optics.core import vdb as core_vdb
from voxel_optics.core.camera import Camera
from voxel_optics.core.labelled import LabelledTransferFunction
from voxel_optics.core.transfer import TransferFunction

VOLUMES = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
NUCLEI = os.path.join(VOLUMES, "microscopy_nuclei.tif")
NUCLEI_LABELS = os.path.join(VOLUMES, "microscopy_nuclei_labels.tif")
POTENTIAL = os.path.join(VOLUMES, "protein_potential_mache.dx.gz")
BOUND = {"VOXEL_OPTICS": 1e-3, "CYCLES": 0.04, "EEVEE": 0.075}
"""RMSE against the reference, 64 × 48 pixels. The engine: its float32 kernel (measured 4e-6). Cycles (Final, 64
samples) and EEVEE (Final) differ from the reference on the nuclei in their own colours already (measured 0.020
and 0.033: README, the anisotropic stack's Cycles error); twenty colours meeting at the nuclei's boundaries turn
each renderer's blur into more error (measured 0.030 and 0.058), still far from the picture in the volume's own
colours (0.125)."""


def _import(path, **options):
    assert bpy.ops.voxel_optics.import_volume(filepath=path, **options) == {"FINISHED"}
    return bpy.context.active_object


@pytest.fixture
def nuclei(clean_scene, extension, tmp_path):
    """The nuclei and their segmentation, the nuclei active, a small camera."""
    label_obj = _import(NUCLEI_LABELS)
    obj = _import(NUCLEI)
    bpy.context.view_layer.objects.active = obj
    label_obj.hide_render = label_obj.hide_viewport = True
    assert bpy.ops.voxel_optics.frame_camera(azimuth=30.0, elevation=35.0) == {"FINISHED"}
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.cycles.pixel_filter_type, scene.cycles.filter_width = "BOX", 0.01  # rays through pixel centres, as the
    scene.render.filter_size = 0.01  # reference casts them (the nuclei's edges are sharp at this size)
    return obj, label_obj


def _reference(extension, obj, label_obj, mode="EMISSION_ABSORPTION", engine=None, **colouring):
    """The reference image of what Blender renders; for the engine at its Standard step and early termination."""
    import importlib

    settings = obj.data.voxel_optics
    values = core_vdb.read_vdb(bpy.path.abspath(settings.values_path), grid_name="density").data
    label_values = core_vdb.read_vdb(bpy.path.abspath(label_obj.data.voxel_optics.values_path)).data
    table = labels.LabelTable.from_json(json.loads(label_obj.data.voxel_optics.label_table_json))
    tf = TransferFunction.from_dict(json.loads(settings.transfer_function_json))
    labelled = LabelledTransferFunction.from_table(tf, label_values, table, **colouring)
    scene = bpy.context.scene
    camera = importlib.import_module(extension + ".adapter.scene_camera").core_camera(scene)
    return reference.render(
        values,
        np.array(json.loads(settings.affine_json)),
        labelled,
        Camera.from_dict(camera.to_dict()),
        mode,
        step_voxels=1.0 if engine == "VOXEL_OPTICS" else 0.5,
        early_termination=0.99 if engine == "VOXEL_OPTICS" else None,
        voxel_size=settings.voxel_size,
    ).image


@pytest.mark.parametrize("engine", ["VOXEL_OPTICS", "CYCLES", "EEVEE"])
def test_the_labels_colour_the_nuclei_as_the_reference_draws_them(nuclei, extension, engine, tmp_path):
    obj, label_obj = nuclei
    scene = bpy.context.scene
    quality = "STANDARD" if engine == "VOXEL_OPTICS" else "FINAL"
    options = {"jitter": False} if engine == "VOXEL_OPTICS" else {}
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine=engine, quality=quality, **options) == {
        "FINISHED"
    }
    scene.cycles.samples = 64
    own = render_to_array(scene, tmp_path / "own.exr")[..., :3]
    assert bpy.ops.voxel_optics.colour_by_labels(label_map=label_obj.name) == {"FINISHED"}
    assert obj.data.voxel_optics_classify.label_source == label_obj
    image = render_to_array(scene, tmp_path / "labelled.exr")[..., :3].astype(np.float64)
    want = _reference(extension, obj, label_obj, engine=engine)
    error = float(np.sqrt(np.mean((image - want) ** 2)))
    own_error = float(np.sqrt(np.mean((own - want) ** 2)))
    plain = _reference(extension, obj, label_obj, engine=engine, strength=0.0)  # (the volume's own colours)
    print(f"{engine}: its own colours RMSE {np.sqrt(np.mean((own - plain) ** 2)):.5f} against the reference's")
    print(f"{engine}: RMSE {error:.5f} (reference max {want.max():.3f}; own colours {own_error:.4f})")
    assert want.max() > 0.2 and own_error > 2 * error  # the labels' picture, not the volume's own
    assert error < BOUND[engine]
    assert bpy.ops.voxel_optics.clear_label_colours() == {"FINISHED"}
    back = render_to_array(scene, tmp_path / "back.exr")[..., :3]
    assert float(np.sqrt(np.mean((back - own) ** 2))) < BOUND[engine] / 2  # its own colours again


def test_hidden_unlabelled_voxels_and_half_strength_in_the_engine(nuclei, extension, tmp_path):
    obj, label_obj = nuclei
    scene = bpy.context.scene
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS", jitter=False) == {
        "FINISHED"
    }
    options = {"strength": 0.5, "unlabelled": "HIDE"}
    assert bpy.ops.voxel_optics.colour_by_labels(label_map=label_obj.name, **options) == {"FINISHED"}
    image = render_to_array(scene, tmp_path / "half.exr")[..., :3]
    want = _reference(extension, obj, label_obj, engine="VOXEL_OPTICS", **options)
    assert float(np.sqrt(np.mean((image - want) ** 2))) < BOUND["VOXEL_OPTICS"]
    assert float(np.sqrt(np.mean((want - _reference(extension, obj, label_obj)) ** 2))) > 0.01


@pytest.mark.parametrize(
    "case, said",
    [
        ("intensity", "expected a label map to colour by, found 'microscopy_nuclei.001', an intensity volume"),
        ("other voxels", "must have the volume's voxels: expected shape (256, 256, 60), found"),
        ("missing", "expected a label map object, found no object named 'nothing'"),
    ],
)
def test_bad_label_colours_are_refused_and_change_nothing(nuclei, extension, case, said):
    import importlib

    obj, label_obj = nuclei
    if case == "intensity":
        other = _import(NUCLEI)
        name = other.name
    elif case == "other voxels":
        other = _import(POTENTIAL, labels="INTENSITY")
        other.data.voxel_optics.label_table_json = label_obj.data.voxel_optics.label_table_json  # a label map
        name = other.name
    else:
        name = "nothing"
    bpy.context.view_layer.objects.active = obj
    cache = importlib.import_module(extension + ".adapter.paths").cache_dir(bpy.context)
    before = scene_state(cache)
    with pytest.raises(RuntimeError, match=said.replace("(", r"\(").replace(")", r"\)")):
        bpy.ops.voxel_optics.colour_by_labels(label_map=name)
    assert scene_state(cache) == before and obj.data.voxel_optics.label_colouring_json == ""


@pytest.mark.parametrize(
    "mode, engine, said",
    [
        ("MIP", "VOXEL_OPTICS", "label colours colour a volume in EMISSION_ABSORPTION"),
        ("EMISSION_ABSORPTION", "OSL", "the OSL ray-marcher does not draw label colours"),
        ("EMISSION_ABSORPTION", "CYCLES", "at most 19 labels; 'microscopy_nuclei_labels' has 20"),
    ],
)
def test_modes_that_cannot_draw_label_colours_are_refused(nuclei, extension, mode, engine, said, monkeypatch):
    import importlib

    obj, label_obj = nuclei
    monkeypatch.setattr(importlib.import_module(f"{extension}.core.labels"), "MAX_INDICATOR_LABELS", 19)
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    assert bpy.ops.voxel_optics.colour_by_labels(label_map=label_obj.name) == {"FINISHED"}
    with pytest.raises(RuntimeError, match=said):
        bpy.ops.voxel_optics.set_mode(mode=mode, engine=engine)
    assert (obj.data.voxel_optics.mode, obj.data.voxel_optics.engine) == ("EMISSION_ABSORPTION", "VOXEL_OPTICS")


def test_a_spec_colours_its_input_by_a_label_map_in_batch_and_save_spec_writes_it_back(
    clean_scene, extension, tmp_path
):
    """label_colours (core.spec): the segmentation imported beside the input on its voxels, hidden, label 3 cut
    away, rendered by the engine through the batch command's code; Save Spec writes it back; a label map on other
    voxels is refused naming the field, and neither volume is left behind."""
    from test_batch import read_pixels, write_spec

    colours = {"path": NUCLEI_LABELS, "strength": 0.5, "hidden": [3]}
    spec = write_spec(
        tmp_path,
        input={"path": NUCLEI},
        transfer_function={"preset": "microscopy_green"},
        label_colours=colours,
        engine="VOXEL_OPTICS",
        resolution=[32, 24],
        output={"path": "nuclei.exr"},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    obj = bpy.context.active_object
    found = json.loads(obj.data.voxel_optics.label_colouring_json)
    assert found["strength"] == 0.5 and found["unlabelled"] == "SHOW"
    label_obj = bpy.data.objects[found["source"]]
    assert (
        label_obj.hide_render
        and not labels.LabelTable.from_json(json.loads(label_obj.data.voxel_optics.label_table_json))[3].visible
    )
    image = read_pixels(tmp_path / "nuclei.exr")[..., :3]
    covered = image.max(axis=-1) > 0.02
    tinted = image[..., [0, 2]].max(axis=-1) > 0.05  # (the green map alone has r = b = 0)
    assert covered.mean() > 0.02 and float(tinted[covered].mean()) > 0.1, (covered.mean(), tinted[covered].mean())
    assert bpy.ops.voxel_optics.save_spec(filepath=str(tmp_path / "saved.json")) == {"FINISHED"}
    saved = json.loads((tmp_path / "saved.json").read_text())["label_colours"]
    assert saved["strength"] == 0.5 and saved["hidden"] == [3]
    assert os.path.samefile(os.path.join(tmp_path, saved["path"]), NUCLEI_LABELS)
    bad = write_spec(
        tmp_path,
        input={"path": NUCLEI, "downsample": 2},
        transfer_function={"preset": "microscopy_green"},
        label_colours={"path": NUCLEI_LABELS, "label_table": ""},
        engine="VOXEL_OPTICS",
    )
    with pytest.raises(RuntimeError, match="label_colours.path: expected a label map on the input's voxels"):
        bpy.ops.voxel_optics.render_spec(filepath=bad)
    assert not [ob.name for ob in bpy.context.scene.objects if ob.type == "VOLUME"]  # neither volume left behind
