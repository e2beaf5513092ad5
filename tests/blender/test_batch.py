"""Batch rendering from RenderSpec files: the operator and the bpy batch entry give the same pixels, every example
spec renders, animations write their frames, overlays land in the image, bad specs fail clearly."""

import glob
import importlib
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from blender_env import ROOT, bpy, read_image
from voxel_optics.core import transfer as core_transfer

SPECS = sorted(glob.glob(os.path.join(ROOT, "sample_data", "specs", "*.json")))
RENDER_SPEC = os.path.join(ROOT, "tools", "render_spec.py")
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")


def read_pixels(path):
    """(H, W, C) float pixels straight from the file (no image cache; OpenImageIO, or Blender's own reader where
    the bpy wheel has none: 4.2)."""
    return read_image(path)


def _settings_of(scene):
    return (
        scene,
        scene.render,
        scene.render.image_settings,
        scene.cycles,
        scene.eevee,
        scene.view_settings,
        scene.display_settings,
    )


def _snapshot(struct):
    """The plain (number, string, enum, bool) properties of an RNA struct."""
    values = {}
    for prop in struct.bl_rna.properties:
        if prop.is_readonly or prop.type in ("POINTER", "COLLECTION") or prop.identifier in ("rna_type", "use_nodes"):
            continue
        value = getattr(struct, prop.identifier)
        values[prop.identifier] = tuple(value) if getattr(prop, "is_array", False) else value
    return values


def _restore(struct, values):
    for name, value in values.items():
        if getattr(struct, name) != value and not (isinstance(value, tuple) and tuple(getattr(struct, name)) == value):
            try:
                setattr(struct, name, value)
            except (AttributeError, TypeError, ValueError):
                pass


@pytest.fixture
def vo_scene(clean_scene):
    """clean_scene, plus no animation left over, the Voxel Optics scene settings at their defaults, and afterwards
    the scene's render settings as they were (specs change many; the other tests expect theirs)."""
    for action in list(bpy.data.actions):
        bpy.data.actions.remove(action)
    settings = clean_scene.voxel_optics
    for prop in settings.bl_rna.properties:
        if not prop.is_readonly and prop.identifier != "rna_type":
            settings.property_unset(prop.identifier)
    clean_scene.frame_start, clean_scene.frame_end = 1, 250
    clean_scene.frame_set(1)
    saved = [(struct, _snapshot(struct)) for struct in _settings_of(clean_scene)]
    world = clean_scene.world
    yield clean_scene
    for struct, values in saved:
        _restore(struct, values)
    clean_scene.world = world
    clean_scene.frame_set(1)


@pytest.fixture
def module(extension):
    return lambda name: importlib.import_module(f"{extension}.{name}")


def write_spec(folder, name="spec.json", **changes):
    d = {
        "format": "voxel_optics.RenderSpec/1",
        "input": {"path": "sample:HEAD_PHANTOM:24:200"},
        "transfer_function": {"preset": "grey_ramp", "window": [0.05, 1.0]},
        "mode": "EMISSION_ABSORPTION",
        "engine": "CYCLES",
        "quality": "DRAFT",
        "samples": 2,
        "camera": {"orbit": {"azimuth_deg": 40, "elevation_deg": 25, "distance_factor": 1.1}},
        "resolution": [40, 40],
        "output": {"path": "image.exr"},
    }
    d.update(changes)
    path = os.path.join(str(folder), name)
    with open(path, "w") as handle:
        json.dump(d, handle)
    return path


def run_batch(*args, user_dir, timeout=600):
    """tools/render_spec.py in a fresh Python with the bpy module (the documented batch entry)."""
    return subprocess.run(
        [sys.executable, RENDER_SPEC, *map(str, args), "--user-dir", str(user_dir)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# -- the same pixels through the operator and the batch entry ----------------------------------------


def test_operator_and_batch_entry_render_the_same_pixels(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        cutting_planes=[{"point": [0.5, 0.5, 0.5], "normal": [1, 1, 0]}],
        light_rig="KEY",
        background={"color": [0.05, 0.05, 0.1]},
        overlays={"legend": {"enabled": True}, "scale_bar": {"enabled": True}},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec, output=str(tmp_path / "operator.exr")) == {"FINISHED"}
    result = run_batch(spec, "--output", tmp_path / "batch.exr", user_dir=tmp_path / "user")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "Voxel Optics: frame 1/1" in result.stdout
    a, b = read_pixels(tmp_path / "operator.exr"), read_pixels(tmp_path / "batch.exr")
    assert a.shape == b.shape == (40, 40, 4)
    assert a[..., :3].max() > 0.05, "something was rendered"
    assert np.array_equal(a, b), f"max difference {np.abs(a - b).max()}"
    for name in ("operator", "batch"):
        report = json.loads((tmp_path / f"{name}.report.json").read_text())
        assert report["settings"]["mode"] == "EMISSION_ABSORPTION" and report["settings"]["samples"] == 2
        assert report["settings"]["view_transform"] == "Standard" and report["settings"]["light_rig"] == "KEY"
        assert report["volume"]["voxel_count"] == 24**3 and report["volume"]["shape"] == [24, 24, 24]
        assert report["render_seconds"] > 0 and report["peak_memory_mib"] > 50
        assert report["overlays"]["legend"]["units"] and report["overlays"]["scale_bar"]["length_mm"] > 0
        assert report["spec"]["transfer_function"] == {"preset": "grey_ramp", "window": [0.05, 1.0]}


def test_scene_with_a_crop_box_saved_as_a_spec_renders_the_same_pixels_in_batch(vo_scene, tmp_path):
    start = write_spec(tmp_path, "start.json", resolution=[32, 32], output={"path": "uncut.exr"})
    assert bpy.ops.voxel_optics.render_spec(filepath=start) == {"FINISHED"}  # builds the scene, renders it uncut
    vo_scene.voxel_optics.output_path = str(tmp_path / "ui.exr")
    assert bpy.ops.voxel_optics.add_cutting_plane(kind="BOX") == {"FINISHED"}
    box = next(ob for ob in vo_scene.objects if ob.type == "EMPTY")
    box.location, box.rotation_euler, box.scale = (0.02, -0.01, 0.03), (0.3, -0.2, 0.5), (0.06, 0.08, 0.05)
    assert bpy.ops.voxel_optics.render() == {"FINISHED"}  # the scene as it stands → ui.exr
    assert bpy.ops.voxel_optics.save_spec(filepath=str(tmp_path / "saved.json")) == {"FINISHED"}
    saved = json.loads((tmp_path / "saved.json").read_text())
    assert "cutting_planes" not in saved and len(saved["crop_boxes"]) == 1
    (written,) = saved["crop_boxes"]
    assert written["space"] == "SCENE" and written["center"] == pytest.approx([0.02, -0.01, 0.03], abs=1e-7)
    assert written["size"] == pytest.approx([0.12, 0.16, 0.1], abs=1e-7)
    assert written["rotation_deg"] == pytest.approx([math.degrees(a) for a in (0.3, -0.2, 0.5)], abs=1e-5)
    result = run_batch(tmp_path / "saved.json", "--output", tmp_path / "batch.exr", user_dir=tmp_path / "user")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    a, b = read_pixels(tmp_path / "ui.exr"), read_pixels(tmp_path / "batch.exr")
    uncut = read_pixels(tmp_path / "uncut.exr")
    assert a.shape == b.shape == uncut.shape == (32, 32, 4)
    assert a[..., :3].max() > 0.05, "the box keeps part of the volume"
    assert a[..., :3].sum() < 0.9 * uncut[..., :3].sum(), "the box cuts the rest away"
    assert np.array_equal(a, b), f"max difference {np.abs(a - b).max()}"


def test_every_example_spec_renders_through_the_batch_entry(tmp_path):
    out = tmp_path / "out"
    result = run_batch(
        *SPECS, "--resolution", 32, 32, "--samples", 1, "--frames", 1, "--output-dir", out, user_dir=tmp_path / "user"
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    importlib.import_module("voxel_optics.core.spec")
    from voxel_optics.core.spec import RenderSpec

    for path in SPECS:
        spec = RenderSpec.load(path)
        image = out / os.path.basename(spec.output_paths()[0])
        assert image.is_file(), (path, sorted(os.listdir(out)))
        report = json.loads((out / (os.path.splitext(image.name)[0] + ".report.json")).read_text())
        assert report["settings"]["mode"] == spec.mode and report["settings"]["engine"] == spec.engine
        assert report["settings"]["resolution"] == [32, 32]
        assert read_pixels(image).shape[:2] == (32, 32)


# -- animations -------------------------------------------------------------------------------------


def test_turntable_writes_its_frames_around_the_volume(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        resolution=[24, 24],
        animation={"kind": "TURNTABLE", "frames": 3, "degrees": 360},
        output={"path": "turn/t_###.png"},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    paths = [tmp_path / "turn" / f"t_{i:03d}.png" for i in (1, 2, 3)]
    assert all(p.is_file() for p in paths) and len(os.listdir(tmp_path / "turn")) == 6  # + 3 reports
    reports = [json.loads((tmp_path / "turn" / f"t_{i:03d}.report.json").read_text()) for i in (1, 2, 3)]
    assert [r["frame"] for r in reports] == [1, 2, 3] and all(r["frames"] == 3 for r in reports)
    locations = [np.array(r["camera"]["matrix_world"])[:3, 3] for r in reports]
    angles = [math.degrees(math.atan2(p[1], p[0])) for p in locations]  # the phantom is centred on the origin
    turns = [(b - a) % 360 for a, b in zip(angles, angles[1:])]
    assert turns == pytest.approx([120, 120], abs=1e-3)
    assert len({round(float(p[2]), 6) for p in locations}) == 1, "the camera keeps its height"
    images = [read_pixels(p) for p in paths]
    assert not np.array_equal(images[0], images[1])
    assert vo_scene.frame_start == 1 and vo_scene.frame_end == 3


def test_sweep_moves_the_plane_through_the_volume(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        resolution=[24, 24],
        output={"path": "sweep.png"},
        cutting_planes=[{"point": [0.5, 0.5, 0.5], "normal": [1, 0, 0]}],
        animation={"kind": "SWEEP", "frames": 3, "plane": 0, "start": 0.25, "end": 0.75},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    paths = [tmp_path / f"sweep_{i:04d}.png" for i in (1, 2, 3)]
    assert all(p.is_file() for p in paths)
    plane = next(ob for ob in vo_scene.objects if ob.type == "EMPTY" and ob.voxel_optics_plane.is_cutting_plane)
    xs = []
    for frame in (1, 2, 3):
        vo_scene.frame_set(frame)
        xs.append(plane.matrix_world.translation.x)
    half = 0.1  # the 200 mm phantom spans ±0.1 scene units
    assert xs == pytest.approx([-half + 0.5 * half, 0.0, half - 0.5 * half], abs=1e-6)
    lit = [float(read_pixels(p)[..., :3].sum()) for p in paths]
    assert lit[0] > lit[1] > lit[2], "less of the volume is kept as the plane moves along its normal"


def test_osl_ray_marcher_from_a_spec(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        engine="OSL",
        mode="MIP",
        samples=1,
        resolution=[24, 24],
        output={"path": "mip.exr"},
        cutting_planes=[{"point": [0.5, 0.5, 0.5], "normal": [0, 0, 1]}],
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    report = json.loads((tmp_path / "mip.report.json").read_text())
    assert report["settings"]["engine"] == "OSL" and report["settings"]["shading_system"] == "OSL"
    assert vo_scene.cycles.shading_system and vo_scene.cycles.samples == 1
    pixels = read_pixels(tmp_path / "mip.exr")
    assert pixels[12, 12, :3].max() > 0.05 and pixels[0, 0, :3].max() == 0.0
    assert bpy.ops.voxel_optics.render_spec(filepath=write_spec(tmp_path, "b.json")) == {"FINISHED"}
    assert not vo_scene.cycles.shading_system, "a spec for plain Cycles turns OSL off again"
    assert not [ob for ob in vo_scene.objects if ob.name.startswith("VO OSL box")], (
        "the old OSL box went with its volume"
    )


# -- overlays and background --------------------------------------------------------------------------


def test_legend_pixels_hold_the_transfer_function_colours(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        resolution=[96, 96],
        transfer_function={"preset": "ct_bone", "window": [0, 1]},
        overlays={"legend": {"enabled": True, "units": "a.u."}},
        output={"path": "legend.png"},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    report = json.loads((tmp_path / "legend.report.json").read_text())
    legend = report["overlays"]["legend"]
    assert legend["units"] == "a.u." and report["overlays"]["font"].startswith("blf")
    x0, y0, x1, y1 = legend["bar"]
    lo, hi = legend["value_range"]
    pixels = read_pixels(tmp_path / "legend.png")
    tf = core_transfer.preset("ct_bone", (0, 1))
    for row in range(y0, y1, 5):
        value = hi - (row - y0 + 0.5) / (y1 - y0) * (hi - lo)
        expected = core_transfer.linear_to_srgb(tf.color(value))
        assert np.allclose(pixels[row, x0:x1, :3], expected, atol=0.6 / 255), row
    assert np.all(pixels[y0:y1, x0:x1, 3] == 1.0)
    labels = pixels[y0:y1, max(0, legend["box"][0]) : x0 - 3, :3]
    assert labels.max() > 0.9, "white label text left of the bar"


def test_transparent_background_keeps_alpha_outside_the_volume(vo_scene, tmp_path):
    spec = write_spec(
        tmp_path,
        background={"transparent": True},
        output={"path": "clear.png"},
        overlays={"scale_bar": {"enabled": True}},
    )
    assert bpy.ops.voxel_optics.render_spec(filepath=spec) == {"FINISHED"}
    pixels = read_pixels(tmp_path / "clear.png")
    assert pixels[0, 0, 3] == 0.0 and pixels[0, -1, 3] == 0.0
    assert pixels[20, 20, 3] > 0.0, "the volume itself is not transparent"
    bar = json.loads((tmp_path / "clear.report.json").read_text())["overlays"]["scale_bar"]["bar"]
    assert np.all(pixels[bar[1] : bar[3], bar[0] : bar[2], 3] == 1.0)


# -- failures -----------------------------------------------------------------------------------------


def _bad_specs(folder):
    cases = {
        "unknown preset": (
            write_spec(folder, "a.json", transfer_function={"preset": "ct_bones"}),
            ["transfer_function.preset", "ct_bones", "ct_bone"],
        ),
        "missing file": (
            write_spec(folder, "b.json", input={"path": "no/such/head.nii.gz"}),
            ["input.path", "head.nii.gz", "does not exist"],
        ),
        "impossible resolution": (write_spec(folder, "c.json", resolution=[0, 64]), ["resolution", "[0, 64]"]),
        "impossible elevation": (
            write_spec(folder, "d.json", camera={"orbit": {"elevation_deg": 100}}),
            ["camera.orbit.elevation_deg", "100"],
        ),
        "mode without engine": (write_spec(folder, "e.json", mode="MIP"), ["mode", "OSL"]),
        "missing TF file": (
            write_spec(folder, "f.json", transfer_function={"file": "gone.xml"}),
            ["transfer_function.file", "gone.xml"],
        ),
        "typo in a field": (write_spec(folder, "g.json", resolutoin=[4, 4]), ["resolutoin", "unknown field"]),
    }
    broken = os.path.join(str(folder), "h.json")
    with open(broken, "w") as handle:
        handle.write('{"input": {"path": "sample:HEAD_PHANTOM"}, "output": {"path": "x.png"},}')
    cases["invalid JSON"] = (broken, ["valid JSON", "line 1"])
    not_a_volume = os.path.join(str(folder), "notes.nii")
    with open(not_a_volume, "wb") as handle:
        handle.write(b"\0" * 400)
    cases["not a volume"] = (write_spec(folder, "i.json", input={"path": "notes.nii"}), ["input.path", "notes.nii"])
    cases["TF name not in file"] = (
        write_spec(
            folder,
            "j.json",
            transfer_function={"file": os.path.join(SHARED, "presets", "slicer_presets.xml"), "name": "CT-Bones"},
        ),
        ["transfer_function.name", "CT-Bone"],
    )
    return cases


BAD = [
    "unknown preset",
    "missing file",
    "impossible resolution",
    "impossible elevation",
    "mode without engine",
    "missing TF file",
    "typo in a field",
    "invalid JSON",
    "not a volume",
    "TF name not in file",
]


@pytest.mark.parametrize("case", BAD)
def test_bad_spec_fails_with_a_clear_message_and_status_1(vo_scene, module, tmp_path, capsys, case):
    path, words = _bad_specs(tmp_path)[case]
    status = module("addon.cli").main(["render", path])
    err = capsys.readouterr().err
    assert status == 1, err
    message = next(line for line in err.splitlines() if line.startswith("Voxel Optics: error:"))
    for word in words:
        assert word in message, message
    assert "Traceback" not in err
    assert not list(vo_scene.objects), "a failed spec leaves nothing behind"


def test_batch_entry_exits_non_zero_on_a_bad_spec(tmp_path):
    bad = write_spec(tmp_path, "bad.json", quality="ULTRA")
    result = run_batch(bad, user_dir=tmp_path / "user")
    assert result.returncode == 1, result.stdout[-2000:] + result.stderr[-2000:]
    assert "Voxel Optics: error:" in result.stderr and "quality" in result.stderr and "ULTRA" in result.stderr
    usage = run_batch("render", user_dir=tmp_path / "user")
    assert usage.returncode == 2 and "SPEC.json" in usage.stderr


def test_validate_command(vo_scene, module, capsys):
    assert module("addon.cli").main(["validate", *SPECS]) == 0
    assert capsys.readouterr().out.count(": valid") == len(SPECS)


def test_command_is_registered_and_the_spec_lists_agree_with_blender(module):
    cli, spec = module("addon.cli"), module("core.spec")
    modes, properties = module("nodes.modes"), module("addon.properties")
    assert cli._handles, "register() registered the command"
    assert spec.QUALITIES == tuple(modes.QUALITY)
    assert set(modes.PHASE_FUNCTIONS) <= set(spec.PHASE_FUNCTIONS)  # Blender's, and the engine's besides
    assert spec.PHASE_FUNCTIONS == tuple(key for key, *_ in properties.PHASE_ITEMS)
    assert set(spec.ENGINE_MODES["CYCLES"]) == set(spec.ENGINE_MODES["EEVEE"]) == set(modes.NATIVE_MODES)
    assert set(spec.ENGINES) <= {key for key, *_ in properties.ENGINE_ITEMS}
    osl = module("nodes.osl_material")
    assert set(spec.ENGINE_MODES["OSL"]) == set(osl.MODES) and spec.ENGINE_MAX_SAMPLES["OSL"] == osl.MAX_SAMPLES
    assert set(spec.ENGINE_CLASSIFICATIONS["OSL"]) == set(osl.CLASSIFICATIONS)
    classifications = {c for cs in spec.ENGINE_CLASSIFICATIONS.values() for c in cs}
    assert {key for key, *_ in properties.CLASSIFICATION_ITEMS} == classifications
    import_op = bpy.ops.voxel_optics.import_volume.get_rna_type()
    assert set(spec.UNIT_SCALES) == {item.identifier for item in import_op.properties["unit_scale"].enum_items}
    assert set(spec.RAW_DTYPES) == {item.identifier for item in import_op.properties["raw_dtype"].enum_items}
    sample_op = bpy.ops.voxel_optics.add_sample_volume.get_rna_type()
    assert set(spec.SAMPLES) == {item.identifier for item in sample_op.properties["kind"].enum_items}
    assert set(spec.LIGHT_RIGS) == {key for key, *_ in properties.LIGHT_RIG_ITEMS}
    assert set(spec.ANIMATIONS) == {key for key, *_ in properties.ANIMATION_ITEMS}


def test_sigterm_cancels_a_batch_keeps_whole_frames_and_names_each_spec(tmp_path):
    """SIGTERM (a scheduler's stop) during an animation: the command exits 130 within seconds, every frame it wrote
    has its report, no partial image is left (frames are written as hidden .part files, moved into place whole),
    and its summary names the spec that failed before and the one cancelled."""
    import signal
    import time

    bad = write_spec(tmp_path, "bad.json", quality="ULTRA")
    anim = write_spec(
        tmp_path,
        "anim.json",
        samples=16,
        animation={"kind": "TURNTABLE", "frames": 40, "degrees": 360},
        output={"path": "turn/t_###.png"},
    )
    command = [sys.executable, RENDER_SPEC, bad, anim, "--user-dir", str(tmp_path / "user")]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    folder = tmp_path / "turn"
    deadline = time.monotonic() + 400
    while not (folder.is_dir() and any(name.endswith(".report.json") for name in os.listdir(folder))):
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.1)
    process.send_signal(signal.SIGTERM)
    sent = time.monotonic()
    stdout, stderr = process.communicate(timeout=60)
    took = time.monotonic() - sent
    assert process.returncode == 130, stdout[-2000:] + stderr[-3000:]
    assert took < 10, took
    names = sorted(os.listdir(folder))
    images = [n for n in names if n.endswith(".png")]
    assert not [n for n in names if n.startswith(".")], names  # no partial frame
    assert 1 <= len(images) < 40 and len(names) == 2 * len(images), names  # each image with its report
    assert "0 of 2 spec(s) done, 1 failed, 1 cancelled" in stderr, stderr[-3000:]
    assert f"failed: {bad}" in stderr and f"cancelled: {anim}" in stderr, stderr[-3000:]
