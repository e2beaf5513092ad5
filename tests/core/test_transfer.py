"""Tests of core.transfer: the TransferFunction model, presets, colour maps, importers, pre-classification."""

import json
import os
import sys
import time
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest

from voxel_optics.core import transfer
from voxel_optics.core.optics import opacity_for_step
from voxel_optics.core.transfer import (
    NAMED_COLORMAPS,
    PRESETS,
    TransferFunction,
    classify_voxels,
    default_for,
    linear_to_srgb,
    load_lut,
    load_paraview_colormaps,
    load_slicer_presets,
    load_slicer_vp,
    named_colormap,
    percentile_window,
    preset,
    srgb_to_linear,
    window_opacity_points,
)
from voxel_optics.core.transfer_presets import otsu_threshold

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PRESET_DIR = os.path.join(os.path.dirname(ROOT), "shared", "data", "presets")
SLICER_XML = os.path.join(PRESET_DIR, "slicer_presets.xml")
PARAVIEW_JSON = os.path.join(PRESET_DIR, "paraview_colormaps.json")
LUT_FILES = sorted(f for f in os.listdir(PRESET_DIR) if f.endswith(".lut")) if os.path.isdir(PRESET_DIR) else []


def simple_tf(**kw):
    return TransferFunction("t", [[0, 0, 0, 0], [10, 1, 0.5, 0], [20, 1, 1, 1]], [[5, 0], [15, 0.8]], **kw)


# -- the model ------------------------------------------------------------------------------------


def test_color_and_opacity_are_piecewise_linear_and_clamped():
    tf = simple_tf()
    np.testing.assert_allclose(tf.color([5, 15]), [[0.5, 0.25, 0], [1, 0.75, 0.5]])
    np.testing.assert_allclose(tf.color([-100, 100]), [[0, 0, 0], [1, 1, 1]])
    np.testing.assert_allclose(tf.opacity([0, 5, 10, 15, 1e9]), [0, 0, 0.4, 0.8, 0.8])
    values = np.linspace(-5, 25, 24).reshape(2, 3, 4)
    assert tf.color(values).shape == (2, 3, 4, 3) and tf.color(values).dtype == np.float64
    assert tf.opacity(values).shape == (2, 3, 4) and tf.opacity(values).dtype == np.float64
    assert tf.opacity(12.0).shape == ()


def test_nan_is_empty_space():
    tf = TransferFunction("t", [[0, 1, 1, 1]], [[0, 1]])
    np.testing.assert_array_equal(tf.color([np.nan]), [[0, 0, 0]])
    np.testing.assert_array_equal(tf.opacity([np.nan, 3.0]), [0, 1])
    assert tf.extinction(np.nan, 1.0) == 0


def test_points_are_sorted_and_validated():
    tf = TransferFunction("t", [[10, 1, 1, 1], [0, 0, 0, 0]], [[1, 0.5], [0, 0.1]])
    assert list(tf.color_points[:, 0]) == [0, 10] and list(tf.opacity_points[:, 0]) == [0, 1]
    for bad in (
        dict(color_points=[[0, 1, 1]]),
        dict(opacity_points=[[0, 1.5]]),
        dict(opacity_points=[[np.nan, 0.5]]),
        dict(color_points=[[0, 2, 0, 0]]),
        dict(opacity_points=np.zeros((0, 2))),
        dict(unit_distance_voxels=0),
    ):
        args = dict(name="bad", color_points=[[0, 0, 0, 0]], opacity_points=[[0, 0]])
        args.update(bad)
        with pytest.raises(ValueError, match="bad"):
            TransferFunction(**args)


def test_value_range_spans_all_points():
    assert simple_tf().value_range == (0.0, 20.0)
    assert TransferFunction("t", [[3, 0, 0, 0]], [[-1, 0], [2, 1]]).value_range == (-1.0, 3.0)


def test_lut_samples_cell_centres():
    tf = simple_tf()
    lo, hi, rgba = tf.lut(8)
    assert (lo, hi) == (0.0, 20.0) and rgba.shape == (8, 4) and rgba.dtype == np.float32
    centres = lo + (np.arange(8) + 0.5) / 8 * (hi - lo)
    np.testing.assert_allclose(rgba[:, :3], tf.color(centres), atol=1e-7)
    np.testing.assert_allclose(rgba[:, 3], tf.opacity(centres), atol=1e-7)
    lo, hi, rgba = tf.lut(4, value_range=(10, 14))
    np.testing.assert_allclose(rgba[:, 3], tf.opacity([10.5, 11.5, 12.5, 13.5]), atol=1e-7)
    with pytest.raises(ValueError):
        tf.lut(4, value_range=(5, 1))


def test_windowed_keeps_the_shape():
    tf = simple_tf(gradient_opacity_points=[[0, 0], [100, 1]])
    w = tf.windowed(-1.0, 3.0)
    assert w.value_range == (-1.0, 3.0)
    t = np.linspace(0, 1, 41)
    np.testing.assert_allclose(w.color(-1 + 4 * t), tf.color(20 * t), atol=1e-12)
    np.testing.assert_allclose(w.opacity(-1 + 4 * t), tf.opacity(20 * t), atol=1e-12)
    np.testing.assert_allclose(w.gradient_opacity_points[:, 0], [0, 20])
    mirrored = tf.windowed(20, 0)
    np.testing.assert_allclose(mirrored.opacity(20 - 20 * t), tf.opacity(20 * t), atol=1e-12)
    with pytest.raises(ValueError):
        tf.windowed(1, 1)


def test_dict_round_trip_is_exact_through_json():
    tf = TransferFunction(
        "rt",
        [[-0.1, 0.1, 0.2, 0.3], [1 / 3, 0.7, 0.123456789012345, 1]],
        [[-0.1, 0], [2 / 7, 0.9]],
        unit_distance_voxels=2.5,
        units="HU",
        gradient_opacity_points=[[0, 0.25], [np.pi, 1]],
        metadata={"shade": True},
    )
    back = TransferFunction.from_dict(json.loads(json.dumps(tf.to_dict())))
    assert back == tf
    for field in ("color_points", "opacity_points", "gradient_opacity_points"):
        np.testing.assert_array_equal(getattr(back, field), getattr(tf, field))
    assert back.unit_distance_voxels == 2.5 and back.units == "HU" and back.metadata == {"shade": True}
    assert TransferFunction.from_dict(simple_tf().to_dict()).gradient_opacity_points is None
    with pytest.raises(ValueError, match="format"):
        TransferFunction.from_dict({**tf.to_dict(), "format": "something else"})


def test_extinction_is_opacity_per_reference_length():
    tf = TransferFunction("t", [[0, 1, 1, 1]], [[0, 0], [1, 0.5], [2, 1]], unit_distance_voxels=2.0)
    voxel_size = 0.25
    delta0 = 2.0 * voxel_size
    np.testing.assert_allclose(tf.extinction([0, 1], voxel_size), [0, np.log(2) / delta0])
    assert np.isfinite(tf.extinction(2, voxel_size))  # α = 1 is clamped to 1 − 1e-6
    np.testing.assert_allclose(tf.extinction(2, voxel_size), -np.log(1e-6) / delta0, rtol=1e-9)


def transmittance(tf, field_of_voxel_coordinate, ray_voxels, step_voxels, voxel_size, scene_scale):
    """T along a ray through a volume, marched in scene units with midpoint samples (float64)."""
    voxel_scene = voxel_size * scene_scale
    n = int(round(ray_voxels / step_voxels))
    s_voxels = (np.arange(n) + 0.5) * step_voxels
    sigma = tf.extinction(field_of_voxel_coordinate(s_voxels), voxel_scene)  # per scene unit
    return np.exp(-np.sum(sigma * step_voxels * voxel_scene))


def test_image_does_not_change_with_step_voxel_size_or_scene_scale():
    tf = TransferFunction("t", [[0, 1, 1, 1]], [[0, 0], [1, 0.3]])

    def slab(s):  # 10 voxels of α = 0.3
        return np.where((s > 2) & (s < 12), 1.0, 0.0)

    expected = 0.7**10
    for step in (1.0, 0.5, 0.25, 0.1):
        for voxel_size in (0.5, 2.0):
            for scale in (1.0, 0.001):
                assert transmittance(tf, slab, 20, step, voxel_size, scale) == pytest.approx(expected, rel=1e-9)

    def smooth(s):
        return 0.5 + 0.5 * np.sin(s / 3.0)

    results = [
        transmittance(tf, smooth, 30, step, voxel_size, scale)
        for step in (0.5, 0.05)
        for voxel_size in (0.3, 3.0)
        for scale in (1.0, 0.01)
    ]
    np.testing.assert_allclose(results, results[0], rtol=2e-3)
    # front-to-back α compositing with opacity_for_step gives the same T as the extinction sum
    s = (np.arange(40) + 0.5) * 0.5
    alpha_step = opacity_for_step(tf.opacity(smooth(s)), 0.5 * 0.7, tf.reference_length(0.7))
    assert np.prod(1 - alpha_step) == pytest.approx(transmittance(tf, smooth, 20, 0.5, 0.7, 1.0), rel=1e-12)


def test_srgb_round_trip_and_known_value():
    assert srgb_to_linear(0.5) == pytest.approx(0.214041, abs=1e-6)
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)


def test_window_opacity_points():
    np.testing.assert_array_equal(window_opacity_points(0.2, (5, 9)), [[5, 0.2], [9, 0.2]])
    np.testing.assert_array_equal(window_opacity_points([(0, 0), (0.5, 1)], (10, 20)), [[10, 0], [15, 1]])
    with pytest.raises(ValueError):
        window_opacity_points([1, 2, 3], (0, 1))


# -- presets --------------------------------------------------------------------------------------


def test_every_preset_builds_with_valid_points():
    assert {
        "ct_bone",
        "ct_skin_bone",
        "ct_soft_tissue",
        "ct_lung",
        "ct_vessels",
        "mri_t1_head",
        "mri_brain",
        "microscopy_green",
        "microscopy_magenta",
        "potential_diverging",
        "potential_shells",
        "xray",
    } <= set(PRESETS)
    for name in PRESETS:
        tf = preset(name)
        assert tf.name == name and tf.metadata["description"]
        assert TransferFunction.from_dict(tf.to_dict()) == tf
    for name in ("ct_bone", "ct_skin_bone", "ct_soft_tissue", "ct_lung", "ct_vessels", "xray"):
        assert preset(name).units == "HU" and preset(name).value_range == (-1024.0, 3071.0)
    with pytest.raises(ValueError, match="ct_bone"):
        preset("no_such_preset")


def test_ct_presets_mean_what_they_say():
    air, fat, muscle, bone = -1000, -100, 40, 1200
    bone_tf = preset("ct_bone")
    assert bone_tf.opacity(air) == 0 and bone_tf.opacity(muscle) == 0 and bone_tf.opacity(bone) > 0.5
    skin = preset("ct_skin_bone")
    assert (
        skin.opacity(air) == 0 and skin.opacity(-400) > 0.2 and skin.opacity(muscle) == 0 and skin.opacity(bone) > 0.5
    )
    r, g, b = linear_to_srgb(skin.color(-400))
    assert r > g > b  # skin tone
    lung = preset("ct_lung")
    assert lung.opacity(-600) > 0 and lung.opacity(muscle) == 0 and lung.opacity(air) == 0
    vessels = preset("ct_vessels")
    assert vessels.opacity(muscle) == 0 and vessels.opacity(300) > 0.4
    r, g, b = vessels.color(250)
    assert r > 3 * g and r > 3 * b  # contrast-filled vessels are red
    soft = preset("ct_soft_tissue")
    assert 0 < soft.opacity(fat) < soft.opacity(muscle) < soft.opacity(bone)
    xray = preset("xray")
    assert xray.opacity(air) < xray.opacity(muscle) < xray.opacity(bone)


def test_normalised_presets_follow_value_range():
    for name in ("mri_t1_head", "mri_brain", "microscopy_green", "microscopy_magenta"):
        tf = preset(name, (10.0, 250.0))
        assert tf.value_range == (10.0, 250.0)
        np.testing.assert_allclose(tf.opacity(10 + 240 * 0.6), preset(name).opacity(0.6))
    np.testing.assert_allclose(preset("microscopy_green", (0, 100)).color(100), [0, 1, 0])
    np.testing.assert_allclose(preset("microscopy_green", (0, 100)).color(0), [0, 0, 0])
    np.testing.assert_allclose(preset("microscopy_magenta", (0, 100)).color(100), [1, 0, 1])


def test_potential_presets_are_symmetric_about_zero():
    tf = preset("potential_diverging", (-5.0, 5.0))
    assert tf.units == "kT/e"
    v = np.linspace(0, 5, 11)
    np.testing.assert_allclose(tf.opacity(v), tf.opacity(-v))
    assert tf.opacity(0) == 0
    blue, white, red = tf.color([-5, 0, 5])
    assert blue[2] > blue[0] and red[0] > red[2] and np.all(white > 0.6) and np.ptp(white) < 1e-12
    shells = preset("potential_shells", (-2.0, 2.0))
    peaks = shells.opacity([-2.0, 2.0])
    np.testing.assert_allclose(peaks, shells.opacity_points[:, 1].max())
    assert shells.opacity(0) == 0 and shells.opacity(-1.0) == 0 and shells.opacity(5) == 0
    assert shells.color(-2)[2] > shells.color(-2)[0] and shells.color(2)[0] > shells.color(2)[2]


def test_percentile_window_matches_numpy_and_ignores_nan():
    data = np.random.default_rng(1).normal(size=(30, 20, 10))
    np.testing.assert_allclose(percentile_window(data), np.percentile(data, [1, 99.5]))
    np.testing.assert_allclose(percentile_window(data, 5, 95), np.percentile(data, [5, 95]))
    with_nan = data.copy()
    with_nan[0] = np.nan
    np.testing.assert_allclose(percentile_window(with_nan), np.percentile(data[1:], [1, 99.5]))
    assert percentile_window(np.full((4, 4, 4), 7.0)) == (7.0, 8.0)
    mostly_background = np.zeros(1000, dtype=np.uint8)
    mostly_background[-1] = 9
    assert percentile_window(mostly_background) == (0.0, 9.0)  # empty window widens to min..max
    with pytest.raises(ValueError):
        percentile_window(np.full(3, np.nan))


def test_percentile_window_is_fast_on_100m_voxels():
    ramp = np.arange(464, dtype=np.float32)
    data = np.broadcast_to(ramp[:, None, None], (464, 464, 464))  # 99.9M voxels, no memory
    start = time.perf_counter()
    lo, hi = percentile_window(data)
    assert time.perf_counter() - start < 1.0
    exact = np.percentile(ramp, [1, 99.5])
    assert abs(lo - exact[0]) <= 4 and abs(hi - exact[1]) <= 4


def test_default_for_picks_by_modality():
    assert default_for("CT", (-1024, 3071)).name == "ct_skin_bone"
    assert default_for("CT", (0, 3071)).name == "ct_bone"
    mri = np.random.default_rng(2).integers(0, 200, size=(20, 20, 20)).astype(np.uint8)
    tf = default_for("MR", (0, 255), mri)
    lo, hi = percentile_window(mri)  # the window, its low end moved up until Otsu's threshold is clear
    assert tf.name == "mri_t1_head" and tf.value_range[1] == hi and tf.value_range[0] > lo
    assert float(tf.opacity(np.array([otsu_threshold(mri)]))[0]) == 0.0
    assert default_for("MR", (0, 255)).value_range == (0.0, 255.0)
    assert default_for("MICROSCOPY", (0, 4000), mri).name == "microscopy_green"
    potential = np.linspace(-3, 8, 1000)
    tf = default_for("POTENTIAL", (-3, 8), potential)
    lo, hi = tf.value_range
    assert (
        tf.name == "potential_diverging"
        and lo == -hi
        and hi == pytest.approx(max(abs(v) for v in np.percentile(potential, [0.5, 99.5])))
    )
    assert default_for("POTENTIAL", (-3, 8)).value_range == (-8.0, 8.0)
    grey = default_for("", (0, 1), mri)
    assert grey.name == "grey_ramp" and grey.value_range == percentile_window(mri)


def test_default_for_the_real_mri_head_clears_the_background():
    nibabel = pytest.importorskip("nibabel")
    path = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes", "mri_head_colin27.nii.gz")
    data = np.asarray(nibabel.load(path).dataobj)
    tf = default_for("MR", (float(data.min()), float(data.max())), data)
    alpha = tf.opacity(data)
    assert alpha[:15, :15, :15].max() == 0  # air around the head
    assert alpha[90, 108, 150] > 0.2  # inside the head, near the top
    assert 0.2 < (alpha > 0).mean() < 0.8


# -- named colour maps ----------------------------------------------------------------------------


def test_named_colormaps_decode_the_matplotlib_tables():
    cmap = pytest.importorskip("cmap", reason="named colour maps need cmap==0.8.0 (pip install cmap==0.8.0)")
    for name in NAMED_COLORMAPS:
        tf = named_colormap(name, (-2.0, 6.0))
        assert tf.value_range == (-2.0, 6.0) and len(tf.color_points) == 256
        table = cmap.Colormap(name).lut(256)[:, :3]
        np.testing.assert_allclose(linear_to_srgb(tf.color_points[:, 1:]), table, atol=1e-9)
        # between table entries, linear-RGB interpolation stays within 0.002 of sRGB interpolation
        t = np.random.default_rng(3).random(500)
        srgb_interp = np.stack([np.interp(t, np.linspace(0, 1, 256), table[:, c]) for c in range(3)], -1)
        assert np.abs(linear_to_srgb(tf.color(-2 + 8 * t)) - srgb_interp).max() < 2e-3
    viridis = named_colormap("viridis", (0, 1))
    np.testing.assert_allclose(linear_to_srgb(viridis.color(0)), [0.267004, 0.004874, 0.329415], atol=1e-9)
    np.testing.assert_allclose(linear_to_srgb(viridis.color(1)), [0.993248, 0.906157, 0.143936], atol=1e-9)
    np.testing.assert_allclose(named_colormap("gray", (0, 1)).color(0.5), srgb_to_linear(0.5), atol=1e-3)
    np.testing.assert_allclose(named_colormap("gray", (0, 1), opacity=0.1).opacity([0, 1]), [0.1, 0.1])
    np.testing.assert_allclose(named_colormap("hot", (0, 1)).opacity([0, 0.5, 1]), [0, 0.5, 1])
    with pytest.raises(ValueError, match="no_such_map"):
        named_colormap("no_such_map", (0, 1))


def test_named_colormap_without_cmap_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "cmap", None)
    with pytest.raises(ImportError, match="cmap==0.8.0"):
        named_colormap("viridis", (0, 1))


# -- 3D Slicer ------------------------------------------------------------------------------------


def counted(text, per_point):
    numbers = [float(t) for t in text.split()]
    assert int(numbers[0]) == len(numbers) - 1
    return np.array(numbers[1:]).reshape(-1, per_point)


def test_slicer_presets_reproduce_every_control_point():
    elements = ElementTree.parse(SLICER_XML).getroot().findall("VolumeProperty")
    presets = load_slicer_presets(SLICER_XML)
    raw = load_slicer_presets(SLICER_XML, srgb=False)
    assert len(elements) == 10 and list(presets) == [e.get("name") for e in elements]
    for element in elements:
        name = element.get("name")
        tf, tf_raw = presets[name], raw[name]
        np.testing.assert_array_equal(tf.opacity_points, counted(element.get("scalarOpacity"), 2))
        np.testing.assert_array_equal(tf.gradient_opacity_points, counted(element.get("gradientOpacity"), 2))
        colors = counted(element.get("colorTransfer"), 4)
        np.testing.assert_array_equal(tf_raw.color_points, colors)
        np.testing.assert_array_equal(tf.color_points[:, 0], colors[:, 0])
        np.testing.assert_array_equal(tf.color_points[:, 1:], srgb_to_linear(colors[:, 1:]))
        assert tf.metadata["shade"] == bool(int(element.get("shade")))
        assert tf.metadata["specular_power"] == float(element.get("specularPower"))
        assert tf.units == ("HU" if name.startswith("CT") else "")
    assert presets["CT-Lung"].gradient_opacity_points.shape == (3, 2)


def test_slicer_presets_bad_count_names_file_preset_and_field(tmp_path):
    text = open(SLICER_XML, encoding="utf-8").read()
    bad = tmp_path / "bad_presets.xml"
    bad.write_text(
        text.replace('scalarOpacity="8 -3024 0 -16.4458 0', 'scalarOpacity="9 -3024 0 -16.4458 0'), encoding="utf-8"
    )
    with pytest.raises(ValueError, match=r"bad_presets\.xml.*CT-Bone.*scalarOpacity.*9"):
        load_slicer_presets(str(bad))
    bad.write_text(
        text.replace('colorTransfer="16 -3024 0 0 0 -16.4458', 'colorTransfer="15 -3024 0 0 -16.4458'), encoding="utf-8"
    )
    with pytest.raises(ValueError, match=r"CT-Bone.*colorTransfer.*multiple of 4"):
        load_slicer_presets(str(bad))
    bad.write_text("<MRML><VolumeProperty name='x'", encoding="utf-8")
    with pytest.raises(ValueError, match="not valid XML"):
        load_slicer_presets(str(bad))


VP_TEXT = """1
1
0.9
0.1
0.2
10
14 -3024 0 -86.9767 0 45.3791 0.169643 139.919 0.589286 347.907 0.607143 1224.16 0.607143 3071 0.616071
4 0 1 255 1
28 -3024 0 0 0 -86.9767 0 0.25098 1 45.3791 1 0 0 139.919 1 0.894893 0.894893 347.907 1 1 0.25098 1224.16 1 1 1 3071 0.827451 0.658824 1
"""


def test_slicer_vp_file(tmp_path):
    path = tmp_path / "CT-Cardiac.vp"
    path.write_text(VP_TEXT)
    lines = VP_TEXT.splitlines()
    tf = load_slicer_vp(str(path), srgb=False)
    assert tf.name == "CT-Cardiac" and tf.units == "HU"
    np.testing.assert_array_equal(tf.opacity_points, counted(lines[6], 2))
    np.testing.assert_array_equal(tf.gradient_opacity_points, counted(lines[7], 2))
    np.testing.assert_array_equal(tf.color_points, counted(lines[8], 4))
    assert tf.metadata["diffuse"] == 0.9 and tf.metadata["ambient"] == 0.1 and tf.metadata["shade"] is True
    np.testing.assert_array_equal(
        load_slicer_vp(str(path)).color_points[:, 1:], srgb_to_linear(counted(lines[8], 4)[:, 1:])
    )
    no_gradient = tmp_path / "plain.vp"
    no_gradient.write_text("\n".join(lines[:7] + [""] + lines[8:]) + "\n")
    assert load_slicer_vp(str(no_gradient)).gradient_opacity_points is None
    bad = tmp_path / "bad.vp"
    bad.write_text("\n".join(lines[:7] + ["5 0 1 255 1"] + lines[8:]) + "\n")
    with pytest.raises(ValueError, match=r"bad\.vp.*'bad'.*gradientOpacity says 5 values follow but 4 do"):
        load_slicer_vp(str(bad))
    short = tmp_path / "short.vp"
    short.write_text("\n".join(lines[:7]) + "\n")
    with pytest.raises(ValueError, match="9 lines"):
        load_slicer_vp(str(short))


# -- ParaView -------------------------------------------------------------------------------------


def test_paraview_colormaps_reproduce_rgb_points():
    entries = json.load(open(PARAVIEW_JSON, encoding="utf-8"))
    maps = load_paraview_colormaps(PARAVIEW_JSON, srgb=False)
    decoded = load_paraview_colormaps(PARAVIEW_JSON)
    assert list(maps) == [e["Name"] for e in entries]
    for entry in entries:
        points = np.array(entry["RGBPoints"], dtype=np.float64).reshape(-1, 4)
        tf = maps[entry["Name"]]
        np.testing.assert_array_equal(tf.color_points, points)
        np.testing.assert_array_equal(decoded[entry["Name"]].color_points[:, 1:], srgb_to_linear(points[:, 1:]))
        lo, hi = points[:, 0].min(), points[:, 0].max()
        np.testing.assert_array_equal(tf.opacity_points, [[lo, 0], [hi, 1]])
        assert tf.metadata["nan_color"] == entry["NanColor"] and tf.metadata["color_space"] == entry["ColorSpace"]


def test_paraview_points_opacity(tmp_path):
    path = tmp_path / "maps.json"
    linear = {
        "Name": "lin",
        "RGBPoints": [0, 0, 0, 0, 10, 1, 1, 1],
        "Points": [0, 0, 0.5, 0, 4, 0.2, 0.5, 0, 10, 1, 0.5, 0],
    }
    curved = {"Name": "curve", "RGBPoints": [0, 0, 0, 0, 8, 1, 1, 1], "Points": [0, 0, 0.25, 0.3, 8, 1, 0.5, 0]}
    step = {"Name": "step", "RGBPoints": [0, 0, 0, 0, 8, 1, 1, 1], "Points": [0, 0, 0.5, 1.0, 8, 1, 0.5, 0]}
    path.write_text(json.dumps([linear, curved, step, {"Name": "categorical", "IndexedColors": [1, 0, 0]}]))
    maps = load_paraview_colormaps(str(path))
    assert list(maps) == ["lin", "curve", "step"]
    np.testing.assert_array_equal(maps["lin"].opacity_points, np.reshape(linear["Points"], (-1, 4))[:, :2])
    curve = maps["curve"]
    assert curve.opacity(0) == 0 and curve.opacity(8) == 1
    assert curve.opacity(2.0) == pytest.approx(0.5)  # VTK: the midpoint carries (y1 + y2) / 2
    assert np.all(np.diff(curve.opacity_points[:, 1]) >= 0)
    assert maps["step"].opacity(3.9) == 0 and maps["step"].opacity(4.1) == 1


def test_paraview_bad_files(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('[{"Name": "x", "RGBPoints": [0, 0, 0')
    with pytest.raises(ValueError, match=r"broken\.json.*not valid JSON"):
        load_paraview_colormaps(str(path))
    path.write_text(json.dumps([{"Name": "x", "RGBPoints": [0, 0, 0, 0, 1, 1, 1]}]))
    with pytest.raises(ValueError, match=r"'x'.*RGBPoints.*multiple of 4"):
        load_paraview_colormaps(str(path))
    path.write_text(json.dumps([{"Name": "y", "RGBPoints": [0, 0, 0, 0], "Points": [0, 1, 0.5]}]))
    with pytest.raises(ValueError, match=r"'y'.*Points"):
        load_paraview_colormaps(str(path))
    path.write_text(json.dumps({"Name": "z"}))
    with pytest.raises(ValueError, match="no colour map"):
        load_paraview_colormaps(str(path))


# -- LUT files ------------------------------------------------------------------------------------


@pytest.mark.parametrize("filename", LUT_FILES)
def test_lut_files_reproduce_every_entry(filename):
    path = os.path.join(PRESET_DIR, filename)
    table = np.fromfile(path, dtype=np.uint8).reshape(3, 256).T
    tf = load_lut(path, value_range=(0, 255), srgb=False)
    assert tf.name == filename[:-4]
    np.testing.assert_array_equal(tf.color_points[:, 0], np.arange(256))
    np.testing.assert_array_equal(np.rint(tf.color_points[:, 1:] * 255), table)
    np.testing.assert_allclose(tf.color(np.arange(256)) * 255, table, atol=1e-9)
    np.testing.assert_array_equal(load_lut(path).color_points[:, 1:], srgb_to_linear(table / 255.0))


def test_lut_header_form_and_bad_sizes(tmp_path):
    assert len(LUT_FILES) == 6
    table = np.fromfile(os.path.join(PRESET_DIR, "HOTIRON.lut"), dtype=np.uint8)
    header = bytearray(32)
    header[:4] = b"ICOL"
    header[6:8] = (256).to_bytes(2, "big")
    nih = tmp_path / "nih.lut"
    nih.write_bytes(bytes(header) + table.tobytes())
    np.testing.assert_array_equal(
        load_lut(str(nih)).color_points, load_lut(os.path.join(PRESET_DIR, "HOTIRON.lut")).color_points
    )
    truncated = tmp_path / "truncated.lut"
    truncated.write_bytes(table[:767].tobytes())
    with pytest.raises(ValueError, match=r"truncated\.lut.*768 bytes.*767"):
        load_lut(str(truncated))
    header[6:8] = (200).to_bytes(2, "big")
    nih.write_bytes(bytes(header) + table.tobytes())
    with pytest.raises(ValueError, match="200 colours"):
        load_lut(str(nih))


# -- pre-classification ---------------------------------------------------------------------------


def test_classify_voxels_matches_the_tf():
    tf = preset("ct_bone")
    data = np.random.default_rng(4).uniform(-1100, 3100, size=(7, 5, 3))
    rgb, extinction = classify_voxels(tf, data, 0.5)
    assert rgb.shape == (7, 5, 3, 3) and rgb.dtype == np.float32 and extinction.dtype == np.float32
    np.testing.assert_allclose(rgb, tf.color(data), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(extinction, tf.extinction(data, 0.5), rtol=1e-6)
    rgb0, ext0 = classify_voxels(tf, np.float64(1000.0), 0.5)
    assert rgb0.shape == (3,) and ext0 == np.float32(tf.extinction(1000.0, 0.5))


@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.uint16, np.int8])
def test_classify_voxels_integer_table_is_exact(dtype, monkeypatch):
    monkeypatch.setattr(transfer, "CLASSIFY_CHUNK_VOXELS", 40)  # several slabs
    info = np.iinfo(dtype)
    data = np.random.default_rng(5).integers(info.min, info.max, size=(9, 4, 5), endpoint=True).astype(dtype)
    tf = preset("ct_skin_bone", (float(info.min), float(info.max)))
    rgb, extinction = classify_voxels(tf, data, 2.0)
    rgb_direct, ext_direct = classify_voxels(tf, data.astype(np.float64), 2.0)
    np.testing.assert_array_equal(rgb, rgb_direct)
    np.testing.assert_array_equal(extinction, ext_direct)


def test_classify_voxels_applies_gradient_opacity():
    tf = TransferFunction("g", [[0, 1, 1, 1]], [[0, 0.5]], gradient_opacity_points=[[0, 0], [10, 1]])
    data = np.zeros((2, 2, 2), dtype=np.int16)
    gradient = np.full((2, 2, 2), 5.0)
    _, extinction = classify_voxels(tf, data, 1.0, gradient_magnitude=gradient)
    np.testing.assert_allclose(extinction, -np.log1p(-0.25), rtol=1e-6)
    _, extinction = classify_voxels(tf, data.astype(np.float32), 1.0, gradient_magnitude=gradient)
    np.testing.assert_allclose(extinction, -np.log1p(-0.25), rtol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        classify_voxels(tf, data, 1.0, gradient_magnitude=np.zeros(3))
