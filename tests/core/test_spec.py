"""Tests of core.spec: RenderSpec parsing, validation messages, paths, transfer functions from specs, round trips."""

import copy
import glob
import json
import os

import numpy as np
import pytest

from voxel_optics.core import spec as core_spec
from voxel_optics.core import transfer
from voxel_optics.core.spec import (
    BoxSpec,
    PlaneSpec,
    RenderSpec,
    SpecError,
    TransferSpec,
    euler_xyz_matrix,
    frame_path,
    matrix_euler_xyz,
    sweep_fractions,
    turntable_angles_deg,
)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SPECS = sorted(glob.glob(os.path.join(ROOT, "sample_data", "specs", "*.json")))
PRESET_DIR = os.path.join(os.path.dirname(ROOT), "shared", "data", "presets")
SLICER_XML = os.path.join(PRESET_DIR, "slicer_presets.xml")
PARAVIEW_JSON = os.path.join(PRESET_DIR, "paraview_colormaps.json")


def minimal(**changes):
    d = {"input": {"path": "sample:HEAD_PHANTOM"}, "output": {"path": "out/image.png"}}
    d.update(changes)
    return d


def error_of(d, base_dir="."):
    with pytest.raises(SpecError) as caught:
        RenderSpec.from_dict(d, base_dir, source="s.json")
    return caught.value


# -- reading ----------------------------------------------------------------------------------------


def test_minimal_spec_takes_the_documented_defaults(tmp_path):
    spec = RenderSpec.from_dict(minimal(), tmp_path)
    assert spec.input.sample == ("HEAD_PHANTOM", 64, 200.0)
    assert (spec.mode, spec.engine, spec.quality, spec.samples) == ("EMISSION_ABSORPTION", "CYCLES", "STANDARD", None)
    assert spec.camera.kind == "ORBIT" and spec.camera.type == "PERSP" and spec.camera.distance_factor == 1.15
    assert spec.resolution == (512, 512) and spec.light_rig == "NONE" and spec.animation.kind == "STILL"
    assert spec.transfer_function.preset == "grey_ramp" and not spec.overlays.legend
    assert spec.output_path() == os.path.join(str(tmp_path), "out", "image.png")
    assert spec.image_format == "PNG" and spec.image_color_depth == "8"


def test_sample_inputs_carry_resolution_and_size():
    spec = RenderSpec.from_dict(minimal(input={"path": "sample:marschner_lobb:33:50"}))
    assert spec.input.sample == ("MARSCHNER_LOBB", 33, 50.0)


@pytest.mark.parametrize("path", SPECS, ids=os.path.basename)
def test_every_example_spec_is_valid_and_names_existing_files(path):
    spec = RenderSpec.load(path)
    spec.check_files()
    assert RenderSpec.from_dict(spec.to_dict(), spec.base_dir).to_dict() == spec.to_dict()


def test_example_specs_cover_every_mode():
    modes = {RenderSpec.load(path).mode for path in SPECS}
    assert modes == set(core_spec.ENGINE_MODES["CYCLES"])


def test_round_trip_of_a_full_spec(tmp_path):
    d = {
        "format": core_spec.FORMAT,
        "input": {
            "path": "vol.nii.gz",
            "unit_scale": "CUSTOM",
            "scene_units_per_mm": 0.01,
            "downsample": 2,
            "crop": {"min": [1, 2, 3], "max": [10, 0, 20]},
            "raw": {"shape": [4, 5, 6], "dtype": "int16", "byte_order": "BIG", "offset": 16, "spacing": [0.5, 0.5, 2]},
        },
        "transfer_function": {"preset": "ct_bone", "window": [-500, 1500], "opacity_scale": 0.5},
        "mode": "LIT",
        "engine": "EEVEE",
        "classification": "PRE",
        "quality": "FINAL",
        "samples": 8,
        "phase": "RAYLEIGH",
        "anisotropy": 0.0,
        "camera": {
            "matrix_world": np.eye(4).tolist(),
            "type": "ORTHO",
            "ortho_scale": 0.3,
            "clip_start": 0.01,
            "clip_end": 2.0,
        },
        "resolution": [64, 32],
        "cutting_planes": [{"point": [0.1, 0.2, 0.3], "normal": [0, 1, 0], "space": "SCENE", "inverted": True}],
        "light_rig": "THREE_POINT",
        "background": {"color": [0.1, 0.2, 0.3], "transparent": True},
        "animation": {"kind": "SWEEP", "frames": 5, "plane": 0, "start": 0.2, "end": 0.8},
        "overlays": {
            "legend": {"enabled": True, "labels": 4, "position": "LEFT", "units": "HU", "range": [0, 1000]},
            "scale_bar": {"enabled": True, "length_mm": 20, "position": "TOP_RIGHT"},
            "font": "f.ttf",
        },
        "output": {"path": "frames/cut_###.exr", "color_depth": "16"},
    }
    spec = RenderSpec.from_dict(d, tmp_path)
    again = RenderSpec.from_dict(json.loads(spec.dumps()), tmp_path)
    assert again.to_dict() == spec.to_dict()
    assert spec.input.import_options() == {
        "unit_scale": "CUSTOM",
        "scene_units_per_mm": 0.01,
        "max_voxels": 0,
        "downsample": 2,
        "use_crop": True,
        "crop_min": (1, 2, 3),
        "crop_max": (10, 0, 20),
        "raw_shape": (4, 5, 6),
        "raw_dtype": "int16",
        "raw_byte_order": "BIG",
        "raw_offset": 16,
        "raw_spacing": (0.5, 0.5, 2.0),
    }
    assert spec.output_paths() == [os.path.join(str(tmp_path), "frames", f"cut_{i:03d}.exr") for i in range(1, 6)]


# -- errors name the field, what was expected and what was found ------------------------------------


@pytest.mark.parametrize(
    "change, field, expected, found",
    [
        ({"transfer_function": {"preset": "ct_bones"}}, "transfer_function.preset", "ct_bone", '"ct_bones"'),
        ({"resolution": [0, 64]}, "resolution", "[1, 16384]", "[0, 64]"),
        ({"resolution": [64.5, 64]}, "resolution", "whole numbers", "64.5"),
        ({"camera": {"orbit": {"elevation_deg": 120}}}, "camera.orbit.elevation_deg", "[-90, 90]", "120"),
        ({"camera": {"orbit": {"distance_factor": 0}}}, "camera.orbit.distance_factor", "(0, 1000]", "0"),
        ({"camera": {"orbit": {"azimuth_deg": "left"}}}, "camera.orbit.azimuth_deg", "a number", '"left"'),
        ({"camera": {"matrix_world": [[1, 0], [0, 1]]}}, "camera.matrix_world", "4×4", "[[1, 0], [0, 1]]"),
        ({"camera": {"matrix_world": np.eye(4).tolist()}}, "camera.clip_start", "clip_start < clip_end", "null"),
        ({"camera": {"type": "FISHEYE"}}, "camera.type", "PERSP, ORTHO", '"FISHEYE"'),
        ({"mode": "MIP"}, "mode", "that mode needs engine OSL", '"MIP"'),
        (
            {"mode": "LIT", "engine": "OSL"},
            "mode",
            "for engine OSL (that mode needs engine CYCLES or EEVEE or VOXEL_OPTICS)",
            '"LIT"',
        ),
        ({"mode": "LIT", "engine": "VOXEL_OPTICS", "phase": "DRAINE"}, "phase", "SCHLICK, MIE_HAZY", '"DRAINE"'),
        ({"classification": "PARTIAL"}, "classification", "POST, PRE", '"PARTIAL"'),
        ({"engine": "OSL", "samples": 8}, "samples", "[1, 4]", "8"),
        ({"mode": "PAINT"}, "mode", "EMISSION_ABSORPTION, XRAY, EMISSION, LIT", '"PAINT"'),
        ({"engine": "RENDERMAN"}, "engine", "CYCLES, EEVEE", '"RENDERMAN"'),
        ({"quality": "ULTRA"}, "quality", "DRAFT, STANDARD, FINAL", '"ULTRA"'),
        ({"samples": 0}, "samples", "whole number in [1, 1048576]", "0"),
        ({"samples": True}, "samples", "whole number", "true"),
        ({"anisotropy": 1.5}, "anisotropy", "[-1, 1]", "1.5"),
        ({"cutting_planes": [{"normal": [0, 0, 0]}]}, "cutting_planes[0].normal", "non-zero", "[0.0, 0.0, 0.0]"),
        ({"cutting_planes": {"normal": [0, 0, 1]}}, "cutting_planes", "a list", '{"normal"'),
        ({"crop_boxes": {"size": [1, 1, 1]}}, "crop_boxes", "a list of crop boxes", '{"size"'),
        ({"crop_boxes": [{"center": [0.5, 0.5, 0.5]}]}, "crop_boxes[0].size", "a list of 3 numbers", "null"),
        ({"crop_boxes": [{"size": [0.5, 0.5]}]}, "crop_boxes[0].size", "a list of 3 numbers", "[0.5, 0.5]"),
        (
            {"crop_boxes": [{"size": [0.5, 0, 0.5]}]},
            "crop_boxes[0].size",
            "3 numbers > 0 (fractions of the volume's",
            "[0.5, 0.0, 0.5]",
        ),
        (
            {"crop_boxes": [{"size": [1, 1, -2], "center": [0, 0, 0], "space": "SCENE"}]},
            "crop_boxes[0].size",
            "3 numbers > 0 (edge lengths in scene units)",
            "[1.0, 1.0, -2.0]",
        ),
        (
            {"crop_boxes": [{"size": [1, 1, 1], "space": "SCENE"}]},
            "crop_boxes[0].center",
            "a list of 3 numbers",
            "null",
        ),
        (
            {"crop_boxes": [{"size": [1, 1, 1], "center": [0, "x", 0]}]},
            "crop_boxes[0].center",
            "a list of 3 numbers",
            '[0, "x", 0]',
        ),
        (
            {"crop_boxes": [{"size": [1, 1, 1], "rotation_deg": [0, 0, 30]}]},
            "crop_boxes[0].rotation_deg",
            "no rotation in space VOLUME",
            "[0.0, 0.0, 30.0]",
        ),
        (
            {"crop_boxes": [{"size": [1, 1, 1], "center": [0, 0, 0], "space": "SCENE", "rotation_deg": [0, True, 0]}]},
            "crop_boxes[0].rotation_deg",
            "a list of 3 numbers",
            "[0, true, 0]",
        ),
        ({"crop_boxes": [{"size": [1, 1, 1], "space": "OBJECT"}]}, "crop_boxes[0].space", "VOLUME, SCENE", '"OBJECT"'),
        (
            {"crop_boxes": [{"size": [1, 1, 1]}, {"size": [1, 1, 1], "inverted": True}]},
            "crop_boxes[1].inverted",
            "known fields (center, rotation_deg, size, space)",
            "unknown field 'inverted'",
        ),
        ({"crop_boxes": ["box"]}, "crop_boxes[0]", "a JSON object", '"box"'),
        ({"animation": {"kind": "TURNTABLE", "frames": 0}}, "animation.frames", "[1, 10000]", "0"),
        ({"animation": {"kind": "SWEEP"}}, "animation.plane", "add one", "0"),
        ({"animation": {"kind": "SPIN"}}, "animation.kind", "STILL, TURNTABLE, SWEEP, FRAMES", '"SPIN"'),
        (
            {"transfer_function": {"preset": "ct_bone", "window": [5, 5]}},
            "transfer_function.window",
            "lo != hi",
            "[5, 5]",
        ),
        (
            {"transfer_function": {"preset": "ct_bone", "window": {"percentile": [90, 10]}}},
            "transfer_function.window.percentile",
            "first below the second",
            "[90.0, 10.0]",
        ),
        (
            {"transfer_function": {"preset": "ct_bone", "file": "x.xml"}},
            "transfer_function",
            "exactly one",
            "preset and file",
        ),
        ({"transfer_function": {"file": "tf.txt"}}, "transfer_function.file", ".xml, .vp, .json, .lut", '"tf.txt"'),
        (
            {"transfer_function": {"inline": {"name": "x"}}},
            "transfer_function.inline",
            "TransferFunction dict",
            "KeyError",
        ),
        ({"background": {"color": [1, 2, 0]}}, "background.color", "[0, 1]", "[1, 2, 0]"),
        (
            {"background": {"transparent": True}, "output": {"path": "a.jpg"}},
            "background.transparent",
            "with alpha",
            '"a.jpg"',
        ),
        ({"output": {"path": "render.bmp"}}, "output.path", ".png, .exr", '"render.bmp"'),
        ({"output": {"path": "render.png", "color_depth": 32}}, "output.color_depth", "8, 16 for .png", "32"),
        ({"input": {"path": "sample:TEAPOT"}}, "input.path", "HEAD_PHANTOM, MARSCHNER_LOBB", '"sample:TEAPOT"'),
        ({"input": {"path": "v.nii", "downsample": 0}}, "input.downsample", "[1, 16]", "0"),
        (
            {"input": {"path": "v.raw", "raw": {"shape": [4, 4], "dtype": "uint8"}}},
            "input.raw.shape",
            "3 numbers",
            "[4, 4]",
        ),
        (
            {"input": {"path": "v.raw", "raw": {"shape": [4, 4, 4], "dtype": "complex64"}}},
            "input.raw.dtype",
            "uint16",
            '"complex64"',
        ),
        ({"format": "other/2"}, "format", "voxel_optics.RenderSpec/1", '"other/2"'),
        ({"overlays": {"legend": {"labels": 1}}}, "overlays.legend.labels", "[2, 20]", "1"),
        ({"overlays": {"scale_bar": {"position": "MIDDLE"}}}, "overlays.scale_bar.position", "BOTTOM_LEFT", '"MIDDLE"'),
        ({"channels": {"channels": []}}, "channels.channels", "a list of 1…8 channels", "[]"),
        ({"channels": {"channels": [{"color": "PURPLE"}]}}, "channels.channels[0].color", "GREEN", '"PURPLE"'),
        ({"channels": {"channels": [{"window": [5, 1]}]}}, "channels.channels[0].window", "high > low", "[5.0, 1.0]"),
        ({"channels": {"channels": [{"opacity": 2}]}}, "channels.channels[0].opacity", "[0, 1]", "2"),
        ({"channels": {"channels": [{}], "blend": "MAX"}}, "channels.blend", "ADDITIVE, INDEPENDENT", '"MAX"'),
        ({"input": {"path": "v.tif", "channel": 9}}, "input.channel", "[-1, 7]", "9"),
        (
            {"transfer_function": {"preset": "ct_bone", "boundaries": {"iso_values": []}}},
            "transfer_function.boundaries.iso_values",
            "1–3 numbers",
            "[]",
        ),
        (
            {"transfer_function": {"preset": "ct_bone", "boundaries": {"iso_values": [1], "thickness": 0}}},
            "transfer_function.boundaries.thickness",
            "> 0",
            "0",
        ),
        ({"input": {"path": "v.nii", "fourth_axis": "DEPTH"}}, "input.fourth_axis", "TIME, CHANNELS", '"DEPTH"'),
    ],
)
def test_bad_values_name_field_expected_and_found(change, field, expected, found):
    message = str(error_of(minimal(**change)))
    assert message.startswith(f"s.json: {field}: expected "), message
    assert expected in message and found in message, message


def test_unknown_field_is_refused_with_the_known_ones_listed():
    message = str(error_of(minimal(camera={"orbit": {"azimuth": 30}})))
    assert "camera.orbit.azimuth" in message and "azimuth_deg" in message and "unknown field 'azimuth'" in message
    assert "colour" not in message
    message = str(error_of(minimal(resoltion=[64, 64])))
    assert "resoltion" in message and "resolution" in message


def test_missing_required_parts():
    assert "input: expected a JSON object" in str(error_of({"output": {"path": "a.png"}}))
    assert "output: expected a JSON object" in str(error_of({"input": {"path": "sample:HEAD_PHANTOM"}}))
    assert "spec: expected a JSON object" in str(error_of([1, 2]))


def test_invalid_json_says_where(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"input": {"path": "sample:HEAD_PHANTOM"},\n "output": }')
    with pytest.raises(SpecError) as caught:
        RenderSpec.load(path)
    message = str(caught.value)
    assert str(path) in message and "valid JSON" in message and "line 2" in message


def test_unreadable_spec_file(tmp_path):
    with pytest.raises(SpecError) as caught:
        RenderSpec.load(tmp_path / "none.json")
    assert "none.json" in str(caught.value) and "readable spec file" in str(caught.value)


def test_missing_files_are_found_before_any_work(tmp_path):
    spec = RenderSpec.from_dict(minimal(input={"path": "../nowhere/head.nii.gz"}), tmp_path, source="s.json")
    with pytest.raises(SpecError) as caught:
        spec.check_files()
    message = str(caught.value)
    assert message.startswith("s.json: input.path:") and "head.nii.gz" in message and "does not exist" in message
    spec = RenderSpec.from_dict(minimal(transfer_function={"file": "missing.xml"}), tmp_path)
    with pytest.raises(SpecError, match="transfer_function.file.*missing.xml.*does not exist"):
        spec.check_files()
    spec = RenderSpec.from_dict(minimal(overlays={"font": "nofont.ttf"}), tmp_path)
    with pytest.raises(SpecError, match="overlays.font"):
        spec.check_files()


# -- paths ------------------------------------------------------------------------------------------


def test_paths_are_relative_to_the_spec_and_rebased_on_save(tmp_path):
    (tmp_path / "a").mkdir()
    volume = tmp_path / "data" / "v.nii.gz"
    spec = RenderSpec.from_dict(
        minimal(input={"path": "../data/v.nii.gz"}, output={"path": "img/x.png"}), tmp_path / "a"
    )
    assert spec.input_path() == str(volume)
    saved = spec.save(tmp_path / "b" / "c" / "copy.json")
    d = json.loads((tmp_path / "b" / "c" / "copy.json").read_text())
    assert d["input"]["path"] == os.path.join("..", "..", "data", "v.nii.gz")
    assert d["output"]["path"] == os.path.join("..", "..", "a", "img", "x.png")
    loaded = RenderSpec.load(tmp_path / "b" / "c" / "copy.json")
    assert loaded.input_path() == str(volume) and loaded.output_path() == str(tmp_path / "a" / "img" / "x.png")
    assert saved.source == str(tmp_path / "b" / "c" / "copy.json")


def test_frame_paths():
    assert frame_path("/o/turn.png", 7) == "/o/turn_0007.png"
    assert frame_path("/o/turn_###.png", 7) == "/o/turn_007.png"
    assert frame_path("/o/a#b_##.exr", 12) == "/o/a#b_12.exr"
    spec = RenderSpec.from_dict(minimal(animation={"kind": "TURNTABLE", "frames": 3}), "/base")
    assert spec.output_paths() == ["/base/out/image_0001.png", "/base/out/image_0002.png", "/base/out/image_0003.png"]
    still = RenderSpec.from_dict(minimal(animation={"kind": "STILL", "frame": 5}), "/base")
    assert still.output_paths() == ["/base/out/image.png"]
    still = RenderSpec.from_dict(minimal(animation={"kind": "STILL", "frame": 5}, output={"path": "i##.png"}), "/b")
    assert still.output_paths() == ["/b/i05.png"]
    frames = RenderSpec.from_dict(minimal(animation={"kind": "FRAMES", "first": 3, "last": 5}))
    assert frames.animation.frame_numbers() == [3, 4, 5]


def test_turntable_and_sweep_positions():
    assert turntable_angles_deg(4, 360) == [0, 90, 180, 270]
    assert turntable_angles_deg(3, -90) == [0, -30, -60]
    assert sweep_fractions(5, 0.0, 1.0) == [0, 0.25, 0.5, 0.75, 1.0]
    assert sweep_fractions(1, 0.3, 0.9) == [0.3]


def test_volume_relative_plane_in_scene_space():
    affine = np.diag([0.002, 0.003, 0.004, 1.0])
    affine[:3, 3] = (1.0, 2.0, 3.0)
    plane = PlaneSpec((0.5, 0.0, 1.0), (1.0, 1.0, 0.0), "VOLUME", False)
    point, normal = plane.scene_point_normal(affine, (10, 20, 30))
    assert np.allclose(point, [1.0 + 0.002 * 4.5, 2.0 + 0.003 * -0.5, 3.0 + 0.004 * 29.5])
    # a normal along the index diagonal i + j: perpendicular to the scaled plane i + j = const
    expected = np.array([1 / 0.002, 1 / 0.003, 0.0])
    assert np.allclose(normal, expected / np.linalg.norm(expected))
    scene_plane = PlaneSpec((1, 2, 3), (0, 0, 2), "SCENE", True)
    point, normal = scene_plane.scene_point_normal(affine, (10, 20, 30))
    assert np.allclose(point, (1, 2, 3)) and np.allclose(normal, (0, 0, 1))


def test_crop_boxes_parse_with_defaults_and_round_trip(tmp_path):
    d = minimal(
        crop_boxes=[
            {"size": [0.5, 0.25, 1]},
            {"center": [0.01, -0.02, 0.03], "size": [0.1, 0.2, 0.3], "rotation_deg": [10, -20, 200], "space": "scene"},
        ]
    )
    spec = RenderSpec.from_dict(d, tmp_path)
    volume_box, scene_box = spec.crop_boxes
    assert volume_box == BoxSpec((0.5, 0.5, 0.5), (0.5, 0.25, 1.0), (0.0, 0.0, 0.0), "VOLUME")
    assert scene_box == BoxSpec((0.01, -0.02, 0.03), (0.1, 0.2, 0.3), (10.0, -20.0, 200.0), "SCENE")
    written = spec.to_dict()["crop_boxes"]
    assert written == [
        {"center": [0.5, 0.5, 0.5], "size": [0.5, 0.25, 1.0], "space": "VOLUME"},
        {
            "center": [0.01, -0.02, 0.03],
            "size": [0.1, 0.2, 0.3],
            "space": "SCENE",
            "rotation_deg": [10.0, -20.0, 200.0],
        },
    ]
    again = RenderSpec.from_dict(json.loads(spec.dumps()), tmp_path)
    assert again.crop_boxes == spec.crop_boxes and again.to_dict() == spec.to_dict()
    assert "crop_boxes" not in RenderSpec.from_dict(minimal(), tmp_path).to_dict()
    zero = RenderSpec.from_dict(minimal(crop_boxes=[{"size": [1, 1, 1], "rotation_deg": [0, 0, 0]}]))
    assert zero.crop_boxes[0].rotation_deg == (0.0, 0.0, 0.0), "a zero rotation is no rotation, in any space"


def _box_corners(center, euler, half):
    """The 8 corners of the crop box Empty's local cube |x|, |y|, |z| ≤ 1 (location, XYZ Euler, scale), sorted."""
    rotation = euler_xyz_matrix(euler)
    signs = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0], indexing="ij")).reshape(3, -1).T
    return _sorted_points(np.asarray(center) + (rotation @ (signs * half).T).T)


def _index_box_corners(affine, lo, hi):
    """The 8 corners of the index-space box lo…hi, in scene space, sorted."""
    corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    return _sorted_points((affine @ np.c_[corners, np.ones(8)].T).T[:, :3])


def _sorted_points(points):
    return points[np.lexsort(np.round(points, 9).T[::-1])]


def test_volume_box_in_scene_space_is_the_fraction_box_of_the_voxel_cells():
    shape = (10, 20, 30)
    affine = np.eye(4)
    affine[:3, :3] = euler_xyz_matrix((0.3, -0.4, 1.1)) @ np.diag([0.002, 0.003, 0.004])
    affine[:3, 3] = (1.0, 2.0, 3.0)
    box = BoxSpec((0.25, 0.5, 0.75), (0.5, 0.2, 0.1))
    lo = -0.5 + np.array([0.0, 0.4, 0.7]) * shape  # center ∓ size / 2, as fractions of the cells' box
    hi = -0.5 + np.array([0.5, 0.6, 0.8]) * shape
    center, euler, half = box.scene_box(affine, shape)
    assert np.allclose(_box_corners(center, euler, half), _index_box_corners(affine, lo, hi), atol=1e-12)
    assert np.allclose(half, [0.5 * 0.5 * 10 * 0.002, 0.5 * 0.2 * 20 * 0.003, 0.5 * 0.1 * 30 * 0.004])
    assert np.allclose(euler, (0.3, -0.4, 1.1)), "the box turns with the volume"
    mirrored = affine @ np.diag([-1.0, 1.0, 1.0, 1.0])  # i runs the other way: one of the box's axes turns round
    center, euler, half = box.scene_box(mirrored, shape)
    assert np.allclose(_box_corners(center, euler, half), _index_box_corners(mirrored, lo, hi), atol=1e-12)
    assert np.isclose(np.linalg.det(euler_xyz_matrix(euler)), 1.0)


def test_scene_box_and_a_sheared_volume():
    center, euler, half = BoxSpec((1, 2, 3), (0.2, 0.4, 0.6), (90, 0, -45), "SCENE").scene_box(np.eye(4), (2, 2, 2))
    assert np.allclose(center, (1, 2, 3)) and np.allclose(half, (0.1, 0.2, 0.3))
    assert np.allclose(euler, (np.pi / 2, 0, -np.pi / 4))
    sheared = np.eye(4)
    sheared[0, 1] = 0.5  # j leans toward i: an oblique acquisition
    with pytest.raises(SpecError) as caught:
        BoxSpec(size=(0.5, 0.5, 0.5)).scene_box(sheared, (8, 8, 8), "crop_boxes[2]", "s.json")
    message = str(caught.value)
    assert message.startswith("s.json: crop_boxes[2].space: expected SCENE") and "not perpendicular" in message
    assert message.endswith('found "VOLUME"')
    center, _, _ = BoxSpec((1, 2, 3), (1, 1, 1), space="SCENE").scene_box(sheared, (8, 8, 8))
    assert np.allclose(center, (1, 2, 3)), "a SCENE box does not depend on the volume"


@pytest.mark.parametrize("euler", [(0.3, -0.4, 1.1), (-3.0, 1.2, 2.9), (0.7, np.pi / 2, 0.0), (-0.2, -np.pi / 2, 0.0)])
def test_euler_angles_of_a_rotation_give_it_back(euler):
    rotation = euler_xyz_matrix(euler)
    assert np.allclose(rotation.T @ rotation, np.eye(3)) and np.isclose(np.linalg.det(rotation), 1.0)
    assert np.allclose(euler_xyz_matrix(matrix_euler_xyz(rotation)), rotation, atol=1e-12)
    x = euler_xyz_matrix((np.pi / 2, 0, 0))
    assert np.allclose(x @ [0, 1, 0], [0, 0, 1]), "+90° about X turns +Y to +Z (right-handed, as Blender)"
    xz = euler_xyz_matrix((np.pi / 2, 0, np.pi / 2))
    assert np.allclose(xz @ [0, 1, 0], [0, 0, 1]) and np.allclose(xz @ [1, 0, 0], [0, 1, 0]), "X first, then Z"


# -- transfer functions from a spec -----------------------------------------------------------------


def test_preset_windows():
    data = np.random.default_rng(0).gamma(2.0, 30.0, size=(20, 20, 20)).astype(np.float32)
    automatic = TransferSpec(preset="mri_t1_head")
    assert automatic.needs_data()
    # a spec's preset without a window: the preset over the 1–99.5th percentiles (the import's Automatic for MR
    # adds Otsu's background to that; a spec saved from it names its window)
    assert automatic.transfer_function(data=data) == transfer.preset(
        "mri_t1_head", transfer.percentile_window(data, 1.0, 99.5)
    )
    explicit = TransferSpec(preset="mri_t1_head", window=(10.0, 90.0))
    assert not explicit.needs_data()
    assert explicit.transfer_function() == transfer.preset("mri_t1_head", (10.0, 90.0))
    assert TransferSpec(preset="ct_bone").transfer_function() == transfer.preset("ct_bone")
    percentile = TransferSpec(preset="ct_bone", window=("percentile", 5.0, 95.0))
    lo, hi = transfer.percentile_window(data, 5.0, 95.0)
    assert percentile.transfer_function(data=data) == transfer.preset("ct_bone", (lo, hi))
    signed = (data - 60.0).astype(np.float32)
    diverging = TransferSpec(preset="potential_diverging").transfer_function(data=signed)
    automatic_potential = transfer.default_for("POTENTIAL", (signed.min(), signed.max()), signed)
    del automatic_potential.metadata["rule"]  # the same function; the import's also says how it chose it
    assert diverging == automatic_potential
    with pytest.raises(SpecError, match="percentile window"):
        automatic.transfer_function()


@pytest.mark.skipif(not os.path.isfile(SLICER_XML), reason="shared presets not present")
def test_transfer_function_files(tmp_path):
    slicer = TransferSpec(file=SLICER_XML, name="CT-Bone").transfer_function()
    assert slicer == transfer.load_slicer_presets(SLICER_XML)["CT-Bone"]
    first = TransferSpec(file=SLICER_XML).transfer_function()
    assert first.name == "CT-AAA"
    windowed = TransferSpec(file=SLICER_XML, name="CT-Bone", window=(0.0, 1.0)).transfer_function()
    assert windowed.value_range == pytest.approx((0.0, 1.0))
    data = np.linspace(-5, 5, 1000).reshape(10, 10, 10)
    paraview = TransferSpec(file=PARAVIEW_JSON, name="X Ray").transfer_function(data=data)
    assert paraview.value_range == pytest.approx(transfer.percentile_window(data, 1.0, 99.5))
    with pytest.raises(SpecError) as caught:
        TransferSpec(file=SLICER_XML, name="CT-Bones").transfer_function()
    assert "transfer_function.name" in str(caught.value) and "CT-Bone" in str(caught.value)
    bad = tmp_path / "bad.xml"
    bad.write_text("<not closed")
    with pytest.raises(SpecError, match="not valid XML"):
        TransferSpec(file=str(bad)).transfer_function()


def test_describe_gives_back_presets_and_inlines_the_rest():
    tf = transfer.preset("mri_t1_head", (12.5, 187.25))
    described = TransferSpec.describe(tf, opacity_scale=2.0)
    assert described.preset == "mri_t1_head" and described.window == pytest.approx((12.5, 187.25))
    assert described.transfer_function() == tf and described.opacity_scale == 2.0
    assert TransferSpec.describe(transfer.preset("ct_bone")).window is None
    shells = transfer.preset("potential_shells", (-3.0, 3.0))
    assert TransferSpec.describe(shells).window == pytest.approx((-3.0, 3.0))
    edited = transfer.TransferFunction(
        tf.name, tf.color_points, tf.opacity_points * [1, 0.5], units=tf.units, metadata=dict(tf.metadata, edited=True)
    )
    inline = TransferSpec.describe(edited)
    assert inline.preset is None and transfer.TransferFunction.from_dict(inline.inline) == edited
    renamed = copy.deepcopy(tf)
    renamed.opacity_points = renamed.opacity_points * [1, 0.9]
    assert TransferSpec.describe(renamed).inline is not None  # not what the preset gives: inline


def test_spec_lists_agree_with_core():
    from voxel_optics.engine import kernel

    assert set(core_spec.MODES) == set(kernel.MODES)  # the engine renders every mode
    assert core_spec.ENGINES == ("CYCLES", "EEVEE", "OSL", "VOXEL_OPTICS")
    assert set(core_spec.ENGINE_MODES["VOXEL_OPTICS"]) == set(kernel.MODES)
    assert set(core_spec.ENGINE_CLASSIFICATIONS) == set(core_spec.ENGINES)
    for name in transfer.PRESETS:
        RenderSpec.from_dict(minimal(transfer_function={"preset": name}))


# -- frame lists (render --only-frames, tools/farm.py's tasks) -------------------------------------------------


@pytest.mark.parametrize(
    "text, frames",
    [
        ("3", [3]),
        ("1-4", [1, 2, 3, 4]),
        ("1-3,7,9-10", [1, 2, 3, 7, 9, 10]),
        ("5-6, 2", [5, 6, 2]),
        ("2,2,1-3", [2, 1, 3]),
    ],
)
def test_frame_lists_parse_and_format_back(text, frames):
    assert core_spec.parse_frame_list(text) == frames
    assert core_spec.parse_frame_list(core_spec.format_frame_list(frames)) == frames
    assert core_spec.format_frame_list([1, 2, 3, 7, 9, 10]) == "1-3,7,9-10"


@pytest.mark.parametrize("text", ["", "a", "1-", "-3", "4-2", "1,,2", "1.5"])
def test_bad_frame_lists_say_what_is_expected(text):
    with pytest.raises(ValueError, match="frame"):
        core_spec.parse_frame_list(text)


def test_a_frame_is_done_when_its_image_and_report_exist(tmp_path):
    image = tmp_path / "turn_0003.png"
    assert not core_spec.frame_done(str(image))
    image.write_bytes(b"png")
    assert not core_spec.frame_done(str(image))  # a killed render: an image, no report
    open(core_spec.report_path(str(image)), "w").write("{}")
    assert core_spec.frame_done(str(image)) and core_spec.report_path("a/b.exr") == "a/b.report.json"


def test_a_time_series_input_carries_how_it_plays_and_refuses_an_unknown_mode(tmp_path):
    series = {"path": "f/vol_*.nii.gz", "time_series": {"start": 5, "mode": "REPEAT"}}
    spec = RenderSpec.from_dict(minimal(input=series), tmp_path)
    assert spec.input.time_series == {"start": 5, "offset": 0, "mode": "REPEAT"}
    assert RenderSpec.from_dict(spec.to_dict(), tmp_path).input.time_series == spec.input.time_series
    with pytest.raises(SpecError, match="input.time_series.mode"):
        RenderSpec.from_dict(minimal(input={"path": "x.nii", "time_series": {"mode": "BOUNCE"}}), tmp_path)
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "vol_0.nii.gz").write_bytes(b"")
    with pytest.raises(SpecError, match="a time series pattern matching two or more files, .* matches 1"):
        spec.check_files()


def test_channels_round_trip_and_build_each_channels_transfer_function():
    """A spec's channels (core.spec.ChannelsSpec): parsed, written back the same, and built for the data: a window
    left out is the channel's own percentiles; the count must match the data's channels."""
    d = minimal(
        input={"path": "cells.ome.tif", "channel": -1},
        channels={
            "channels": [
                {"color": "GREEN", "window": [0, 100], "opacity": 0.3},
                {"color": "MAGENTA", "visible": False},
            ],
            "blend": "INDEPENDENT",
        },
    )
    spec = core_spec.RenderSpec.from_dict(d)
    again = core_spec.RenderSpec.from_dict(spec.to_dict())
    assert again.channels == spec.channels and spec.channels.blend == "INDEPENDENT"
    data = np.stack([np.linspace(0, 50, 1000).reshape(10, 10, 10), np.linspace(1e3, 2e3, 1000).reshape(10, 10, 10)], -1)
    chs = spec.channels.channels_for(data, ["a", "b"])
    assert chs.tfs[0].value_range == (0.0, 100.0) and chs.visible == [True, False] and chs.blend == "INDEPENDENT"
    assert 1000.0 <= chs.tfs[1].value_range[0] < chs.tfs[1].value_range[1] <= 2000.0
    assert float(chs.tfs[0].opacity_points[:, 1].max()) == 0.3
    with pytest.raises(core_spec.SpecError, match="one entry per channel of the input"):
        spec.channels.channels_for(data[..., :1].repeat(3, axis=-1), ["a", "b", "c"])


def test_boundaries_round_trip():
    d = minimal(transfer_function={"preset": "mri_t1_head", "boundaries": {"iso_values": [30, 90], "opacity": 0.5}})
    spec = core_spec.RenderSpec.from_dict(d)
    assert spec.transfer_function.boundaries == {
        "iso_values": [30.0, 90.0],
        "opacity": 0.5,
        "thickness": 1.5,
        "gradient_max": None,
    }
    assert core_spec.RenderSpec.from_dict(spec.to_dict()).transfer_function == spec.transfer_function
