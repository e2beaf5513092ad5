"""The UI workflow: panels in the order of the work that only draw, every button an (undoable) operator that works,
and the UI state saved as a spec and loaded back, rendering the same image as the batch path."""

import importlib
import json
import math
import os

import numpy as np
import pytest

from blender_env import bpy
from test_batch import read_pixels, vo_scene, write_spec  # noqa: F401  (vo_scene is a fixture)
from voxel_optics.core import transfer as core_transfer

SHARED = os.path.join(
    os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))), "shared", "data"
)
WRITES_FILES_ONLY = {"render", "render_spec", "save_spec"}  # change no scene data worth an undo step


class FakeLayout:
    """Records what a panel draws; checks that every property and operator it names exists."""

    def __init__(self, log):
        self.log, self.active, self.enabled, self.alert = log, True, True, False

    def _child(self, *args, **kwargs):
        return FakeLayout(self.log)

    column = row = box = split = column_flow = grid_flow = _child

    def label(self, text="", icon="NONE", **kwargs):
        self.log.append(("label", text))

    def separator(self, **kwargs):
        pass

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"{data!r} has no property {name!r}"
        self.log.append(("prop", name))

    def operator(self, idname, **kwargs):
        family, name = idname.split(".")
        op = getattr(getattr(bpy.ops, family), name)
        rna = op.get_rna_type()
        self.log.append(("operator", idname))
        return FakeOperatorProps(idname, {p.identifier for p in rna.properties})

    def template_list(self, listtype, list_id, data, prop, active_data, active_prop, **kwargs):
        assert hasattr(bpy.types, listtype), listtype
        assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties
        self.log.append(("list", prop))

    def template_icon(self, icon_value=0, **kwargs):
        assert icon_value > 0
        self.log.append(("icon", icon_value))


class FakeOperatorProps:
    def __init__(self, idname, names):
        object.__setattr__(self, "_idname", idname)
        object.__setattr__(self, "_names", names)

    def __setattr__(self, name, value):
        assert name in self._names, f"{self._idname} has no property {name!r}"


@pytest.fixture
def mod(extension):
    return lambda name: importlib.import_module(f"{extension}.{name}")


@pytest.fixture
def volume(vo_scene):
    assert bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=24, size_mm=200.0) == {"FINISHED"}
    obj = bpy.context.active_object
    vo_scene.render.resolution_x = vo_scene.render.resolution_y = 32
    return obj


def draw_all(mod):
    panels = mod("addon.panels")
    log = []
    for key, label, icon, draw, needs_volume in panels.STEPS:
        draw(FakeLayout(log), bpy.context)
    return log


def tf_of(obj):
    return core_transfer.TransferFunction.from_dict(json.loads(obj.data.voxel_optics.transfer_function_json))


# -- panels -----------------------------------------------------------------------------------------


def test_panels_are_in_the_order_of_the_work(extension, mod):
    panels = mod("addon.panels")
    assert [label for _, label, *_ in panels.STEPS] == ["1  Import", "2  Classify", "3  Mode", "4  Cut", "5  Render"]
    for space, parent, count in (("VIEW_3D", "VIEW3D_PT_voxel_optics", 5), ("PROPERTIES", "DATA_PT_voxel_optics", 2)):
        children = [cls for cls in panels.STEP_PANELS if cls.bl_parent_id == parent]
        assert len(children) == count and all(hasattr(bpy.types, cls.__name__) for cls in children)
        assert all(cls.bl_space_type == space for cls in children)
    assert bpy.types.VIEW3D_PT_voxel_optics.bl_category == "Voxel Optics"
    assert bpy.types.DATA_PT_voxel_optics.bl_context == "data"


def test_the_volume_tab_shows_the_volume_not_the_scene(volume, mod):
    """The Properties editor's Volume tab: the source's facts, Classify and Mode; no import, cut or render job."""
    panels = mod("addon.panels")
    children = [cls.bl_label for cls in panels.STEP_PANELS if cls.bl_parent_id == "DATA_PT_voxel_optics"]
    assert children == ["2  Classify", "3  Mode"]
    log = []
    with bpy.context.temp_override(volume=volume.data):
        panels.draw_source(FakeLayout(log), bpy.context)
    labels = [value for kind, value in log if kind == "label"]
    assert any("voxels of" in text for text in labels) and any("sidebar (N)" in text for text in labels)
    assert not [value for kind, value in log if kind == "operator"]


def test_every_button_is_an_operator_and_undoable_where_it_changes_the_scene(volume, mod):
    bpy.ops.voxel_optics.load_stops()
    bpy.ops.voxel_optics.compute_histogram()
    log = draw_all(mod)
    operators = {name for kind, name in log if kind == "operator"}
    for expected in (
        "voxel_optics.import_volume",
        "voxel_optics.apply_preset",
        "voxel_optics.apply_stops",
        "voxel_optics.set_mode",
        "voxel_optics.add_cutting_plane",
        "voxel_optics.orbit_camera",
        "voxel_optics.add_light_rig",
        "voxel_optics.add_turntable",
        "voxel_optics.render",
        "voxel_optics.save_spec",
        "voxel_optics.load_spec",
        "voxel_optics.render_spec",
    ):
        assert expected in operators, expected
    for idname in operators:
        cls = getattr(bpy.types, "VOXEL_OPTICS_OT_" + idname.split(".")[1])
        if idname.split(".")[1] not in WRITES_FILES_ONLY:
            assert "UNDO" in cls.bl_options, idname
    order = [name for kind, name in log if kind == "operator"]
    assert (
        order.index("voxel_optics.import_volume")
        < order.index("voxel_optics.apply_preset")
        < order.index("voxel_optics.set_mode")
        < order.index("voxel_optics.add_cutting_plane")
        < order.index("voxel_optics.render")
    )
    assert ("list", "color_stops") in log and ("list", "opacity_stops") in log
    sparks = [text for kind, text in log if kind == "label" and text.startswith(("Voxels", "Opacity"))]
    assert len(sparks) == 2 and all(len(t.split()[-1]) == 32 for t in sparks), "the histogram and TF as bars"


def test_panels_draw_without_a_volume(vo_scene, mod):
    """The Import panel says once what to select; the steps that need a volume stay hidden until there is one
    (the empty sidebar once said "Select a Voxel Optics volume" four times)."""
    panels = mod("addon.panels")
    log = []
    panels.draw_import(FakeLayout(log), bpy.context)
    assert ("label", "Select a Voxel Optics volume") in log
    for key, _, _, _, needs_volume in panels.STEPS:
        assert getattr(bpy.types, f"VIEW3D_PT_voxel_optics_{key}").poll(bpy.context) == (not needs_volume), key


def test_drawing_changes_nothing(volume, mod):
    before = (volume.data.voxel_optics.transfer_function_json, len(bpy.data.objects), len(bpy.data.materials))
    draw_all(mod)
    assert (volume.data.voxel_optics.transfer_function_json, len(bpy.data.objects), len(bpy.data.materials)) == before


# -- classify -----------------------------------------------------------------------------------------


def test_preset_with_a_window(volume):
    assert bpy.ops.voxel_optics.apply_preset(preset="ct_bone", use_window=True, window_min=0.25, window_max=0.75) == {
        "FINISHED"
    }
    assert tf_of(volume) == core_transfer.preset("ct_bone", (0.25, 0.75))
    classify = volume.data.voxel_optics_classify
    assert (classify.preset, classify.use_window) == ("ct_bone", True)
    assert len(classify.color_stops) == len(tf_of(volume).color_points)
    group = volume.data.materials[0].node_tree.nodes["Group"].node_tree
    assert group.name == f"VO TF {volume.data.name}"  # (one group per volume)
    with pytest.raises(RuntimeError, match="empty"):
        bpy.ops.voxel_optics.apply_preset(preset="ct_bone", use_window=True, window_min=1.0, window_max=1.0)


def _menu_label(classify):
    return bpy.types.UILayout.enum_item_name(classify, "preset", classify.preset)


@pytest.mark.parametrize("name", ["mri_head_colin27.nii.gz", "microscopy_nuclei.tif"])
def test_the_classify_menu_names_the_transfer_function_in_use(vo_scene, mod, name):
    """Right after an import the menu reads 'Automatic: <preset> over <window>' (it once read the first preset,
    'Ct Bone', for every import); a preset applied, it names that preset; edited stops or a file: 'Custom'. Apply
    with Automatic brings the import's choice back; a window on custom stops is refused and changes nothing."""
    assert bpy.ops.voxel_optics.import_volume(filepath=os.path.join(SHARED, "volumes", name)) == {"FINISHED"}
    obj = bpy.context.active_object
    classify, chosen = obj.data.voxel_optics_classify, tf_of(obj)
    assert classify.preset == "AUTOMATIC"
    assert _menu_label(classify).startswith(f"Automatic: {chosen.name} over "), _menu_label(classify)
    report = mod("adapter.backends").apply_mode(bpy.context, obj, "EMISSION_ABSORPTION", "CYCLES")
    assert report["transfer_function"] == _menu_label(classify).removeprefix("Automatic: ") + " (automatic)"
    assert "Otsu's threshold" in classify.automatic_rule and report["transfer_function_rule"] == classify.automatic_rule
    assert bpy.ops.voxel_optics.apply_preset(preset="ct_bone", use_window=True, window_min=0.0, window_max=1.0) == {
        "FINISHED"
    }
    assert (classify.preset, _menu_label(classify)) == ("ct_bone", "CT Bone")  # (it once read "Ct Bone")
    classify.opacity_stops[-1].alpha = 0.123
    assert bpy.ops.voxel_optics.apply_stops() == {"FINISHED"}
    assert (classify.preset, _menu_label(classify)) == ("CUSTOM", "Custom")
    before = obj.data.voxel_optics.transfer_function_json
    with pytest.raises(RuntimeError, match="window"):
        bpy.ops.voxel_optics.apply_preset(preset="CUSTOM", use_window=True, window_min=0.0, window_max=1.0)
    assert obj.data.voxel_optics.transfer_function_json == before and classify.preset == "CUSTOM"
    assert bpy.ops.voxel_optics.apply_preset(preset="AUTOMATIC", use_window=False) == {"FINISHED"}
    assert tf_of(obj) == chosen and classify.preset == "AUTOMATIC"
    volume_object = mod("adapter.volume_object")
    assert _menu_label(classify) == f"Automatic: {volume_object.describe_transfer_function(chosen)}"


def test_automatic_window_and_window_from_data(volume, mod):
    data = mod("adapter.volume_object").values_volume(volume).data
    assert bpy.ops.voxel_optics.apply_preset(preset="mri_t1_head", use_window=False) == {"FINISHED"}
    assert tf_of(volume) == core_transfer.preset("mri_t1_head", core_transfer.percentile_window(data, 1.0, 99.5))
    assert bpy.ops.voxel_optics.window_from_data(low_percentile=5.0, high_percentile=95.0) == {"FINISHED"}
    lo, hi = core_transfer.percentile_window(data, 5.0, 95.0)
    classify = volume.data.voxel_optics_classify
    assert classify.use_window and classify.window_min == pytest.approx(lo, rel=1e-6)
    assert tf_of(volume).value_range == pytest.approx((lo, hi), rel=1e-6)


def test_stops_are_edited_and_applied(volume):
    bpy.ops.voxel_optics.apply_preset(preset="grey_ramp", use_window=True, window_min=0.0, window_max=1.0)
    classify = volume.data.voxel_optics_classify
    assert len(classify.opacity_stops) == 2
    classify.active_opacity_stop = 0
    assert bpy.ops.voxel_optics.add_stop(kind="OPACITY") == {"FINISHED"}
    assert [s.value for s in classify.opacity_stops] == pytest.approx([0.0, 0.5, 1.0])
    classify.opacity_stops[1].alpha = 0.9
    assert tf_of(volume).opacity_points.shape == (2, 2), "not applied yet"
    assert bpy.ops.voxel_optics.apply_stops() == {"FINISHED"}
    tf = tf_of(volume)
    assert tf.opacity(0.5) == pytest.approx(0.9, abs=1e-6) and tf.metadata["edited"]
    classify.active_color_stop = 1
    assert bpy.ops.voxel_optics.remove_stop(kind="COLOR") == {"FINISHED"}
    with pytest.raises(RuntimeError, match="at least one"):
        bpy.ops.voxel_optics.remove_stop(kind="COLOR")
    classify.opacity_stops[0].alpha = 0.3
    assert bpy.ops.voxel_optics.load_stops() == {"FINISHED"}
    assert classify.opacity_stops[0].alpha == pytest.approx(0.0), "reset to the applied function"


def test_stop_edits_reach_the_engine_at_once_and_its_grid_is_not_read_again(volume, mod, monkeypatch):
    """With the Voxel Optics engine a stop edit is the volume's transfer function at once (its viewport redraws
    from new tables; the grid is not read or stored again, and the panel says so with the viewport's frame rate);
    with Cycles it waits for Apply Stops (the panel says that too). Filling the stops is no edit."""
    assert bpy.ops.voxel_optics.apply_preset(preset="grey_ramp", use_window=True, window_min=0.0, window_max=1.0)
    classify, settings = volume.data.voxel_optics_classify, volume.data.voxel_optics
    assert classify.preset == "grey_ramp"
    applied = tf_of(volume).opacity(1.0)
    classify.opacity_stops[1].alpha = 0.7  # Cycles: waits
    assert tf_of(volume).opacity(1.0) == applied != 0.7 and classify.preset == "grey_ramp"
    panels = mod("addon.panels")
    assert panels._stops_note(settings).startswith("Apply Stops to see edits (Cycles")
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    assert bpy.ops.voxel_optics.load_stops() == {"FINISHED"} and classify.preset == "grey_ramp"  # (no edit)
    engine, scene = mod("engine.blender"), bpy.context.scene
    camera = mod("adapter.scene_camera").core_camera(scene)
    first, _, _ = engine.render_volume(scene, camera, volume)
    reads = []
    real = engine.core_vdb.read_vdb
    monkeypatch.setattr(engine.core_vdb, "read_vdb", lambda *a, **k: reads.append(a) or real(*a, **k))
    classify.opacity_stops[1].alpha = 0.2  # the engine: at once
    assert tf_of(volume).opacity(1.0) == pytest.approx(0.2, abs=1e-6) and classify.preset == "CUSTOM"
    second, _, _ = engine.render_volume(scene, camera, volume)
    assert reads == [] and np.abs(second - first).max() > 1e-3  # new tables, the same grid
    engine.VIEWPORT_SECONDS.clear()
    engine.VIEWPORT_SECONDS.extend([0.05, 0.05])
    assert panels._stops_note(settings) == (
        "Edits show at once in the Voxel Optics viewport (20.0 frames/s in the viewport); "
        "Apply Stops keeps them for every renderer"
    )


@pytest.mark.skipif(not os.path.isdir(SHARED), reason="shared data not present")
def test_transfer_function_from_a_file(volume):
    path = os.path.join(SHARED, "presets", "slicer_presets.xml")
    assert bpy.ops.voxel_optics.load_transfer_function(filepath=path, name="CT-Bone") == {"FINISHED"}
    assert tf_of(volume).name == "CT-Bone"
    with pytest.raises(RuntimeError, match="CT-Bones"):
        bpy.ops.voxel_optics.load_transfer_function(filepath=path, name="CT-Bones")


def test_histogram_is_counted_and_previewed(volume, mod):
    assert bpy.ops.voxel_optics.compute_histogram() == {"FINISHED"}
    hist = json.loads(volume.data.voxel_optics_classify.histogram_json)
    assert sum(hist["counts"]) == 24**3 and len(hist["counts"]) == 128
    panels = mod("addon.panels")
    icon = panels.histogram_icon(volume)
    assert isinstance(icon, int)  # 0 in background mode: Blender makes no icons there
    key = next(k for k in panels._previews["main"] if k.startswith(volume.data.name_full))
    preview = panels._previews["main"][key]
    assert tuple(preview.image_size) == panels.HISTOGRAM_SIZE
    pixels = np.array(preview.image_pixels_float[:]).reshape(panels.HISTOGRAM_SIZE[1], panels.HISTOGRAM_SIZE[0], 4)
    assert pixels[..., 3].min() == 1.0 and pixels[..., :3].max() > 0.5
    counts_before, opacity_before = panels.sparklines(volume)
    bpy.ops.voxel_optics.apply_preset(preset="ct_bone", use_window=True, window_min=0.5, window_max=1.0)
    panels.histogram_icon(volume)
    assert key not in panels._previews["main"], "a new TF draws a new preview"
    counts, opacity = panels.sparklines(volume)
    assert counts == counts_before and opacity != opacity_before


# -- presentation -------------------------------------------------------------------------------------


def test_orbit_camera_lights_and_turntable(volume, vo_scene):
    assert bpy.ops.voxel_optics.orbit_camera(azimuth=90.0, elevation=0.0, distance_factor=1.0) == {"FINISHED"}
    camera = vo_scene.camera
    location = camera.matrix_world.translation
    assert location.y == pytest.approx(0.0, abs=1e-6) and location.x > 0.2, "90°: from +X"
    assert bpy.ops.voxel_optics.add_light_rig(rig="THREE_POINT") == {"FINISHED"}
    lights = [ob for ob in vo_scene.objects if ob.type == "LIGHT"]
    assert sorted(ob.name for ob in lights) == ["VO Back", "VO Fill", "VO Key"]
    assert all(ob.data.type == "AREA" and not ob.visible_camera and ob.data.energy > 0 for ob in lights)
    key = next(ob for ob in lights if ob.name == "VO Key").matrix_world.translation
    back = next(ob for ob in lights if ob.name == "VO Back").matrix_world.translation
    assert key.x > 0 > back.x, "the key is on the camera's side, the back light behind the volume"
    assert bpy.ops.voxel_optics.add_light_rig(rig="KEY") == {"FINISHED"}
    assert [ob.name for ob in vo_scene.objects if ob.type == "LIGHT"] == ["VO Key"]
    assert bpy.ops.voxel_optics.add_turntable(frames=4, degrees=360.0) == {"FINISHED"}
    assert (vo_scene.frame_start, vo_scene.frame_end, vo_scene.voxel_optics.animation) == (1, 4, "TURNTABLE")
    angles = []
    for frame in range(1, 5):
        vo_scene.frame_set(frame)
        p = camera.matrix_world.translation
        angles.append(math.degrees(math.atan2(p.y, p.x)))
    turns = [(b - a) % 360 for a, b in zip(angles, angles[1:])]
    assert angles[0] == pytest.approx(0, abs=1e-4) and turns == pytest.approx([90, 90, 90], abs=1e-4)
    assert bpy.ops.voxel_optics.clear_animation() == {"FINISHED"}
    assert camera.animation_data is None and vo_scene.voxel_optics.animation == "STILL"


def test_sweep_operator(volume, vo_scene):
    with pytest.raises(RuntimeError, match="No cutting plane"):
        bpy.ops.voxel_optics.add_sweep(frames=3)
    bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE")
    assert bpy.ops.voxel_optics.add_sweep(frames=3, start=0.0, end=1.0) == {"FINISHED"}
    plane = vo_scene.voxel_optics.sweep_plane
    zs = []
    for frame in (1, 2, 3):
        vo_scene.frame_set(frame)
        zs.append(plane.matrix_world.translation.z)
    assert zs == pytest.approx([-0.1, 0.0, 0.1], abs=1e-6), "along the plane's +Z across the cell box"


# -- the UI state as a spec -----------------------------------------------------------------------------


def test_save_and_load_spec_round_trip(volume, vo_scene, tmp_path, mod):
    bpy.ops.voxel_optics.apply_preset(preset="ct_bone", use_window=True, window_min=0.25, window_max=0.75)
    volume.data.voxel_optics.opacity_scale = 0.5
    bpy.ops.voxel_optics.set_mode(mode="LIT", engine="CYCLES", quality="DRAFT", anisotropy=0.25)
    volume.data.voxel_optics_classify.anisotropy = 0.25
    bpy.ops.voxel_optics.orbit_camera(azimuth=45.0, elevation=10.0, camera_type="ORTHO")
    bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE", inverted=True)
    bpy.ops.voxel_optics.add_light_rig(rig="KEY")
    bpy.ops.voxel_optics.add_turntable(frames=3, degrees=90.0)
    s = vo_scene.voxel_optics
    s.legend, s.scale_bar, s.samples, s.transparent = True, True, 2, True
    s.output_path = str(tmp_path / "ui" / "frame_##.png")
    first, second = tmp_path / "first.json", tmp_path / "again" / "second.json"
    assert bpy.ops.voxel_optics.save_spec(filepath=str(first)) == {"FINISHED"}
    saved = json.loads(first.read_text())
    assert saved["transfer_function"] == {"preset": "ct_bone", "window": [0.25, 0.75], "opacity_scale": 0.5}
    assert saved["camera"]["orbit"]["azimuth_deg"] == 45.0 and saved["camera"]["type"] == "ORTHO"
    assert saved["animation"] == {"kind": "TURNTABLE", "frames": 3, "degrees": 90.0}
    assert saved["mode"] == "LIT" and saved["anisotropy"] == 0.25 and saved["light_rig"] == "KEY"
    assert saved["cutting_planes"][0]["inverted"] is True and saved["cutting_planes"][0]["space"] == "SCENE"
    assert saved["output"]["path"] == os.path.join("ui", "frame_##.png")
    assert bpy.ops.voxel_optics.load_spec(filepath=str(first)) == {"FINISHED"}
    assert len([ob for ob in vo_scene.objects if ob.type == "VOLUME"]) == 1, "the old volume was replaced"
    assert bpy.ops.voxel_optics.save_spec(filepath=str(second)) == {"FINISHED"}
    spec = mod("core.spec").RenderSpec
    a, b = spec.load(first), spec.load(second)
    assert a.rebased(tmp_path).to_dict() == b.rebased(tmp_path).to_dict()


def test_ui_render_equals_the_spec_render(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        cutting_planes=[{"point": [0.5, 0.5, 0.6], "normal": [0, 0, -1]}],
        overlays={"legend": {"enabled": True}},
        output={"path": "batch.exr"},
    )
    assert bpy.ops.voxel_optics.load_spec(filepath=spec) == {"FINISHED"}
    vo_scene.voxel_optics.output_path = str(tmp_path / "ui.exr")
    assert bpy.ops.voxel_optics.render() == {"FINISHED"}
    assert (tmp_path / "ui.report.json").is_file()
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    a, b = read_pixels(tmp_path / "ui.exr"), read_pixels(tmp_path / "batch.exr")
    assert a[..., :3].max() > 0.05 and np.array_equal(a, b), np.abs(a - b).max()


def _saved_input(obj, path):
    """The input part of the spec Save Spec writes with ``obj`` active."""
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.voxel_optics.save_spec(filepath=str(path)) == {"FINISHED"}
    return json.loads(path.read_text())["input"]


def test_each_volume_saves_the_import_options_it_was_imported_with(vo_scene, tmp_path, mod):
    first, second = tmp_path / "first.npy", tmp_path / "second.npy"
    np.save(first, np.linspace(0.0, 1.0, 20 * 16 * 12, dtype=np.float32).reshape(20, 16, 12))
    np.save(second, np.ones((10, 10, 10), dtype=np.float32))
    assert bpy.ops.voxel_optics.import_volume(
        filepath=str(first),
        unit_scale="CUSTOM",
        scene_units_per_mm=0.25,
        max_voxels=300,
        downsample=2,
        use_crop=True,
        crop_min=(2, 0, 1),
        crop_max=(18, 0, 11),
    ) == {"FINISHED"}
    a = bpy.context.active_object
    assert bpy.ops.voxel_optics.import_volume(filepath=str(second), unit_scale="MM") == {"FINISHED"}
    b = bpy.context.active_object
    assert bpy.ops.voxel_optics.orbit_camera() == {"FINISHED"}
    grid_facts = mod("adapter.volume_object").grid_facts
    shape = grid_facts(a)["shape"]
    assert shape == (6, 6, 4), "cropped to 16 × 16 × 10, then every third voxel (max_voxels wins over downsample)"
    expected = {
        "path": "first.npy",
        "unit_scale": "CUSTOM",
        "scene_units_per_mm": 0.25,
        "max_voxels": 300,
        "downsample": 2,
        "crop": {"min": [2, 0, 1], "max": [18, 0, 11]},
    }
    assert _saved_input(a, tmp_path / "a.json") == expected, "the first volume's own options, after a second import"
    assert _saved_input(b, tmp_path / "b.json") == {"path": "second.npy", "unit_scale": "MM"}
    assert bpy.ops.voxel_optics.load_spec(filepath=str(tmp_path / "a.json")) == {"FINISHED"}
    loaded = bpy.context.active_object
    assert grid_facts(loaded)["shape"] == shape, "the spec imported it with the same options"
    assert bpy.ops.voxel_optics.import_volume(filepath=str(second), downsample=3) == {"FINISHED"}
    assert _saved_input(loaded, tmp_path / "again.json") == expected, "a volume loaded from a spec keeps its options"
    sample = bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=8, size_mm=50.0)
    assert sample == {"FINISHED"}
    assert _saved_input(bpy.context.active_object, tmp_path / "sample.json") == {
        "path": "sample:HEAD_PHANTOM:8:50.0",
        "unit_scale": "AUTO",
    }, "a sample volume has no import options"


def test_crop_box_from_a_spec_is_the_box_the_cut_panel_makes(vo_scene, tmp_path, mod):
    spec = write_spec(tmp_path, crop_boxes=[{"center": [0.25, 0.5, 0.75], "size": [0.5, 0.25, 1.0]}])
    assert bpy.ops.voxel_optics.load_spec(filepath=spec) == {"FINISHED"}
    volume = bpy.context.active_object
    empties = [ob for ob in vo_scene.objects if ob.type == "EMPTY"]
    assert [ob.name for ob in empties] == ["VO Crop Box 0"]
    box = empties[0]
    assert bpy.ops.voxel_optics.add_cutting_plane(kind="BOX") == {"FINISHED"}
    made = next(ob for ob in vo_scene.objects if ob.type == "EMPTY" and ob is not box)
    for name in ("empty_display_type", "empty_display_size"):
        assert getattr(box, name) == getattr(made, name), name
    assert box.voxel_optics_plane.is_cutting_plane and not box.voxel_optics_plane.inverted
    kinds = {ob.name: kind for ob, kind, _ in mod("adapter.volume_object").cutting_planes(vo_scene)}
    assert kinds == {box.name: "BOX", made.name: "BOX"}
    bpy.data.objects.remove(made)
    world = mod("adapter.volume_object").index_to_world(volume)
    lo = -0.5 + np.array([0.0, 0.375, 0.25]) * 24  # center ∓ size / 2 of the phantom's 24³ voxel cells
    hi = -0.5 + np.array([0.5, 0.625, 1.25]) * 24
    matrix = np.array(box.matrix_world)
    for local, index in (((-1, -1, -1), lo), ((1, 1, 1), hi)):
        assert np.allclose(matrix @ [*local, 1.0], world @ [*index, 1.0], atol=1e-6), local
    assert bpy.ops.voxel_optics.save_spec(filepath=str(tmp_path / "saved.json")) == {"FINISHED"}
    saved = json.loads((tmp_path / "saved.json").read_text())["crop_boxes"]
    assert len(saved) == 1 and saved[0]["space"] == "SCENE" and saved[0]["rotation_deg"] == [0.0, 0.0, 0.0]
    assert saved[0]["center"] == pytest.approx(list(world[:3] @ [*(0.5 * (lo + hi)), 1.0]), abs=1e-7)
    assert saved[0]["size"] == pytest.approx(list(np.diag(world)[:3] * (hi - lo)), abs=1e-7)
    assert bpy.ops.voxel_optics.load_spec(filepath=str(tmp_path / "saved.json")) == {"FINISHED"}
    again = next(ob for ob in vo_scene.objects if ob.type == "EMPTY")
    assert np.allclose(np.array(again.matrix_world), matrix, atol=1e-7), "the saved box loads where it was"
    from mathutils import Euler

    angles = (0.3, -0.4, 1.1)  # core.spec's Euler angles are Blender's (XYZ mode), as a turned VOLUME box needs
    assert np.allclose(np.array(Euler(angles, "XYZ").to_matrix()), mod("core.spec").euler_xyz_matrix(angles), atol=1e-6)


def test_render_without_a_volume_is_refused(vo_scene):
    assert not bpy.ops.voxel_optics.render.poll()


def _frame_extent(scene, obj):
    """The volume's box corners as the scene camera sees them, in frame coordinates (0…1 across; Blender's own
    world_to_camera_view): (min x, max x, min y, max y)."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    corners = [world_to_camera_view(scene, scene.camera, obj.matrix_world @ Vector(c)) for c in obj.bound_box]
    xs, ys = [c.x for c in corners], [c.y for c in corners]
    return min(xs), max(xs), min(ys), max(ys)


@pytest.mark.parametrize(("width", "height"), [(1920, 1080), (1080, 1920), (512, 512)])
def test_the_first_import_frames_the_scene_camera_for_f12(vo_scene, width, height):
    """F12 right after the first import showed a dot: the startup camera, ~10 m away, was left where it was. Now the
    first volume frames the scene camera, whole in the frame's narrower side (Orbit Camera once fitted the sphere
    to the wider side and cut off the bottom of the head at 1920×1080); a second import leaves the camera alone."""
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    vo_scene.collection.objects.link(camera)
    camera.location, camera.rotation_euler = (7.36, -6.93, 4.96), (1.109, 0.0, 0.815)  # the startup file's
    vo_scene.camera = camera
    vo_scene.render.resolution_x, vo_scene.render.resolution_y = width, height
    path = os.path.join(SHARED, "volumes", "mri_head_colin27.nii.gz")
    assert bpy.ops.voxel_optics.import_volume(filepath=path) == {"FINISHED"}
    head = bpy.context.active_object
    x0, x1, y0, y1 = _frame_extent(vo_scene, head)
    narrow = min(x1 - x0, y1 - y0) if width == height else (y1 - y0 if width > height else x1 - x0)
    assert 0.55 < narrow and -0.1 < min(x0, y0) and max(x1, y1) < 1.1, (x0, x1, y0, y1)
    placed = camera.matrix_world.copy()
    assert bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=16) == {"FINISHED"}
    assert camera.matrix_world == placed  # the second volume does not move it


def test_a_new_cutting_plane_is_selected_and_the_volumes_panels_stay(volume, mod):
    """A new cutting plane was left unselected (the user hunted for it in the outliner); selected, it must not hide
    the volume's steps: with a plane active, the panels and Apply Mode work on the volume it cuts."""
    assert bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE") == {"FINISHED"}
    plane = bpy.context.view_layer.objects.active
    assert plane.voxel_optics_plane.is_cutting_plane and plane.select_get() and not volume.select_get()
    assert mod("adapter.volume_object").active_volume(bpy.context) == volume
    for key, _, _, _, needs_volume in mod("addon.panels").STEPS:
        assert getattr(bpy.types, f"VIEW3D_PT_voxel_optics_{key}").poll(bpy.context), key
    assert bpy.ops.voxel_optics.set_mode(mode="XRAY", engine="CYCLES") == {"FINISHED"}
    assert volume.data.voxel_optics.mode == "XRAY"
    log = []
    mod("addon.panels").draw_cut(FakeLayout(log), bpy.context)
    assert {("prop", "sweep_frames"), ("prop", "sweep_start"), ("prop", "sweep_end")} <= set(log), log


def test_render_in_an_unsaved_file_goes_to_blenders_temp_folder(volume, tmp_path, monkeypatch):
    """'//voxel_optics/render.png' in an unsaved file was resolved against the working directory: the render landed
    beside the user's home without a word. Now it goes to Blender's session temp folder, and the report says so."""
    assert not bpy.data.filepath
    monkeypatch.chdir(tmp_path)  # where it once went
    scene = bpy.context.scene
    scene.voxel_optics.output_path = "//voxel_optics/render.png"
    scene.render.resolution_x = scene.render.resolution_y = 16
    assert bpy.ops.voxel_optics.render(quality="DRAFT") == {"FINISHED"}
    written = os.path.join(bpy.app.tempdir, "voxel_optics", "render.png")
    assert os.path.isfile(written) and not (tmp_path / "voxel_optics").exists()


@pytest.mark.parametrize(
    ("name", "shows", "hides"),
    [
        (
            "volumes/mri_head_colin27.nii.gz",
            {"labels", "label_table"},
            {"raw_shape", "raw_dtype", "series_uid", "scene_units_per_mm"},
        ),
        ("raw", {"raw_shape", "raw_dtype", "raw_byte_order", "raw_offset", "raw_spacing"}, {"series_uid"}),
    ],
)
def test_the_import_dialog_shows_only_the_options_that_apply(vo_scene, tmp_path, name, shows, hides):
    """The import dialog once showed every raw and DICOM option for a .nii, and the custom scale when automatic."""
    import types

    if name == "raw":
        path = tmp_path / "scan.raw"
        path.write_bytes(bytes(64))
    else:
        path = os.path.join(SHARED, name)
    operator = bpy.types.VOXEL_OPTICS_OT_import_volume
    log = []
    props = types.SimpleNamespace(
        bl_rna=bpy.ops.voxel_optics.import_volume.get_rna_type(),
        filepath=str(path),
        unit_scale="AUTO",
        use_crop=False,
        labels="AUTO",
        layout=FakeLayout(log),
    )
    operator.draw(props, bpy.context)
    drawn = {prop for kind, prop in log if kind == "prop"}
    assert shows <= drawn and not (hides & drawn), drawn
    props.unit_scale, props.use_crop, props.layout = "CUSTOM", True, FakeLayout(log)
    operator.draw(props, bpy.context)
    assert {"scene_units_per_mm", "crop_min", "crop_max"} <= {prop for kind, prop in log if kind == "prop"}


def test_the_mode_panel_says_what_the_scene_renders_with_and_what_waits_for_apply(volume, mod):
    """The Engine dropdown read "Cycles" while the scene rendered with EEVEE, and edits waited for Apply Mode
    without a word."""
    panels = mod("addon.panels")

    def labels():
        log = []
        panels.draw_mode(FakeLayout(log), bpy.context)
        return [text for kind, text in log if kind == "label"]

    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="CYCLES") == {"FINISHED"}
    assert "Apply Mode to use these settings" not in labels() and "The scene renders with Cycles" in labels()
    volume.data.voxel_optics.mode = "MIP"  # edited, not applied
    assert "Apply Mode to use these settings" in labels()
    assert bpy.ops.voxel_optics.set_mode(mode="MIP", engine="VOXEL_OPTICS") == {"FINISHED"}
    assert "Apply Mode to use these settings" not in labels() and "The scene renders with Voxel Optics" in labels()
