"""Label maps (core/labels.py): tables read from 3D Slicer and ITK-SNAP files, the step transfer function over
renumbered labels, and renders in which no pixel takes a colour no label there has."""

import os

import numpy as np
import pytest

from voxel_optics.core import labels, march, reference
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer import srgb_to_linear

RED, GREEN, BLUE = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def _table():
    return labels.LabelTable(
        {
            0: labels.Label(0, "background", (0.0, 0.0, 0.0), 0.0, False),
            1: labels.Label(1, "red", RED, 0.6),
            2: labels.Label(2, "green", GREEN, 0.6),
            3: labels.Label(3, "blue", BLUE, 0.6),
        },
        "test",
    )


def _red_against_blue():
    """Label 1 (red) in x < 8 and label 3 (blue) in x ≥ 8 of a 16 × 12 × 12 block inside a clear border: the
    voxels on either side of x = 7.5 are 1 and 3, so a trilinear sample between them is 2 (green)."""
    data = np.zeros((20, 16, 16), dtype=np.uint16)
    data[2:10, 2:14, 2:14] = 1
    data[10:18, 2:14, 2:14] = 3
    return data


def _camera():
    """Looking down −z at the x = 9.5 boundary of _red_against_blue (index = scene space), slightly tilted."""
    return Camera.look_at((9.5, 8.0, 40.0), (9.5, 8.0, 8.0), resolution_x=48, resolution_y=32, lens_mm=50.0)


def test_slicer_colour_table_is_read_with_srgb_colours(tmp_path):
    path = tmp_path / "colors.ctbl"
    path.write_text(
        "# Color table file colors.ctbl\n# 3 values\n0 Background 0 0 0 0\n1 liver 221 130 101 255\n"
        "7 left_kidney 185 102 83 128\n"
    )
    table = labels.read_table(str(path))
    assert table.values() == [0, 1, 7] and table.source == "colors.ctbl"
    assert table[1].name == "liver" and table[7].name == "left_kidney"
    assert np.allclose(table[1].colour, srgb_to_linear(np.array([221, 130, 101]) / 255.0))
    assert not table[0].visible and table[1].visible
    assert table[7].opacity == pytest.approx(labels.DEFAULT_OPACITY * 128 / 255)


def test_itksnap_label_description_is_read_with_visibility_and_opacity(tmp_path):
    path = tmp_path / "labels.txt"
    path.write_text(
        "################################################\n# ITK-SnAP Label Description File\n"
        '    0     0    0    0        0  0  0    "Clear Label"\n'
        '    1   255    0    0        1  1  1    "Label 1"\n'
        '    2     0  255    0      0.5  0  1    "Left hippocampus"\n'
    )
    table = labels.read_table(str(path))
    assert table.values() == [0, 1, 2]
    assert table[2].name == "Left hippocampus" and not table[2].visible  # VIS 0
    assert table[1].colour == pytest.approx(RED) and table[1].opacity == pytest.approx(labels.DEFAULT_OPACITY)
    assert table[2].opacity == pytest.approx(0.5 * labels.DEFAULT_OPACITY)


@pytest.mark.parametrize(
    "text, said",
    [
        ("1 liver 300 0 0 255\n", "expected R in 0–255, found 300"),
        ("liver 1 2 3 4\n", r"expected 'value name R G B \[A\]'"),
        ('1 255 0 0 1 1 1 "unterminated\n', "No closing quotation"),
        ('1 255 0 0 2 1 1 "too opaque"\n', "expected A in 0–1, found 2"),
        ("# only comments\n", "found no line of labels"),
    ],
)
def test_a_bad_label_table_says_what_was_expected_and_found(tmp_path, text, said):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(labels.LabelError, match=said):
        labels.read_table(str(path))


def test_a_volume_of_fractions_or_too_many_values_is_not_a_label_map():
    with pytest.raises(labels.LabelError, match="found fractions"):
        labels.label_values(np.array([0.0, 1.5, 2.0]))
    with pytest.raises(labels.LabelError, match="NaN or infinite"):
        labels.label_values(np.array([0.0, np.nan]))
    with pytest.raises(labels.LabelError, match="at most 1024 labels"):
        labels.label_values(np.arange(2000))
    assert labels.label_values(np.array([[3, 0], [14175, 3]], dtype=np.int32)) == [0, 3, 14175]


def test_labels_are_renumbered_and_each_gets_its_own_plateau_of_the_transfer_function():
    data = np.array([0, 14175, 3, 3, 99], dtype=np.int32)  # 99: not in the table
    table = _table().with_label(labels.Label(14175, "big", (0.2, 0.4, 0.6)))
    assert labels.table_for([0, 3, 14175], table).values() == [0, 3, 14175]  # the table's others left out
    indices, order = labels.indexed(data, table)
    assert order == [0, 1, 2, 3, 14175]
    assert indices.tolist() == [1, 5, 4, 4, 0]
    tf = labels.transfer_function(table)
    for index, value in enumerate(order, start=1):
        for offset in (-0.49, 0.0, 0.49):  # the whole plateau holds the label's colour and opacity
            assert tf.color(np.array([index + offset]))[0] == pytest.approx(table[value].colour)
            expected = table[value].opacity if table[value].visible else 0.0
            assert tf.opacity(np.array([index + offset]))[0] == pytest.approx(expected)
    assert tf.opacity(np.array([0.0]))[0] == 0.0  # no label
    completed = labels.table_for([0, 1, 5], _table())
    assert 5 in completed and completed[5].visible and completed[5].colour != completed[1].colour


def test_nearest_sampling_takes_the_value_of_the_voxel_a_point_lies_in():
    data = np.arange(8, dtype=np.float64).reshape(2, 2, 2)
    points = np.array([[0.49, 0.0, 0.0], [0.5, 0.0, 0.0], [0.2, 0.7, 0.9], [-3.0, 5.0, 0.5]])
    assert march.nearest_voxel(data, points).tolist() == [0.0, 4.0, 3.0, 3.0]


def _reference(data, table, sampling_nearest):
    indices, _ = labels.indexed(data, table)
    field = march.GridField(indices, nearest=sampling_nearest)
    tf = labels.transfer_function(table)
    return reference.render(field, np.eye(4), tf, _camera(), "EMISSION_ABSORPTION", step_voxels=0.25).image


def test_between_a_red_and_a_blue_label_no_pixel_takes_the_green_of_the_label_between_them():
    data, table = _red_against_blue(), _table()
    image = _reference(data, table, sampling_nearest=True)
    red, blue = image[..., 0].max(), image[..., 2].max()
    assert red > 0.3 and blue > 0.3  # both labels seen
    assert image[..., 1].max() == 0.0  # no green anywhere: label 2 is in the table, not in the volume
    blended = _reference(data, table, sampling_nearest=False)
    assert blended[..., 1].max() > 0.05  # trilinear sampling does show label 2's green along the boundary


def test_the_engine_draws_label_maps_as_the_reference_does_and_refuses_pre_integration():
    pytest.importorskip("numba")
    from voxel_optics.engine import kernel

    data, table = _red_against_blue(), _table()
    indices, _ = labels.indexed(data, table)
    tf = labels.transfer_function(table)
    scene = kernel.prepare(indices, np.eye(4), tf, sampling="NEAREST")
    image = kernel.render(scene, _camera(), "EMISSION_ABSORPTION", step_voxels=0.25, early_termination=None)[0]
    assert image[..., 1].max() == 0.0 and image[..., 0].max() > 0.3 and image[..., 2].max() > 0.3
    want = _reference(data, table, sampling_nearest=True)
    assert float(np.sqrt(np.mean((image - want) ** 2))) < 1e-3
    linear = kernel.prepare(indices, np.eye(4), tf)
    assert kernel.render(linear, _camera(), "EMISSION_ABSORPTION", step_voxels=0.25)[0][..., 1].max() > 0.05
    with pytest.raises(ValueError, match="classified per sample"):
        kernel.render(scene, _camera(), "EMISSION_ABSORPTION", classification="PREINTEGRATED")


def test_a_spec_carries_the_label_choice_and_table_and_refuses_an_unknown_choice(tmp_path):
    from voxel_optics.core import spec as core_spec

    record = {"path": "seg.nii.gz", "labels": "LABELS", "label_table": "colours/seg.ctbl"}
    full = {"input": record, "transfer_function": {"preset": "grey_ramp"}, "output": {"path": "out.png"}}
    loaded = core_spec.RenderSpec.from_dict(full, str(tmp_path))
    assert loaded.input.labels == "LABELS" and loaded.input.label_table == "colours/seg.ctbl"
    assert loaded.input.import_options()["labels"] == "LABELS"
    assert loaded.to_dict()["input"]["label_table"] == "colours/seg.ctbl"
    moved = loaded.rebased(tmp_path / "elsewhere")
    assert moved.input.label_table == os.path.join("..", "colours", "seg.ctbl")
    with pytest.raises(core_spec.SpecError, match="labels"):
        core_spec.RenderSpec.from_dict({**full, "input": {**record, "labels": "SEGMENTS"}}, str(tmp_path))


def test_downsampling_a_label_map_picks_voxels_and_never_averages_labels():
    from voxel_optics.core.io._common import crop_and_downsample
    from voxel_optics.core.volume import Volume

    data = np.zeros((5, 4, 4), dtype=np.uint16)
    data[:3], data[3:] = 1, 3
    volume = Volume(data, np.eye(4), "seg", "", "LABELS", {})
    picked = crop_and_downsample(volume, None, 2, labels=True)
    assert set(np.unique(picked.data)) <= {1, 3} and picked.data.shape == (3, 2, 2)
    assert picked.affine[0, 0] == 2.0 and picked.affine[0, 3] == 0.0  # voxel (0, 0, 0) is where it was
    averaged = crop_and_downsample(Volume(data, np.eye(4), "seg", "", "", {}), None, 2)
    assert 2 in np.unique(averaged.data)  # block means of 1 and 3: the label between them


def test_labels_that_touch_go_into_different_indicator_groups_and_far_ones_share():
    """Two voxels apart (Chebyshev) is touching for a trilinear stencil with its ring: different groups; three apart
    is far: one group. A chain of touching labels alternates between two groups."""
    data = np.zeros((20, 6, 6), np.int16)
    data[1, 1, 1], data[3, 3, 3] = 1, 2  # two apart (diagonally): near
    data[10, 1, 1], data[13, 1, 1] = 3, 4  # three apart: far
    for k in range(4):
        data[16 + k, 4, 4] = 10 + k  # a chain
    groups = labels.label_groups(data, [1, 2, 3, 4, 10, 11, 12, 13])
    group_of = {v: g for g, members in enumerate(groups) for v in members}
    assert group_of[1] != group_of[2] and group_of[3] == group_of[4]
    assert group_of[10] != group_of[11] != group_of[12] != group_of[13] and len(groups) <= 3


def test_indicator_grids_never_show_a_colour_no_label_there_has():
    """Random labels in a block (every label touching others): at random points, where a group's x exceeds ½ its
    y is exactly the index of a label among the 8 voxels around the point, and no two groups exceed ½ at once."""
    rng = np.random.default_rng(4)
    data = rng.integers(0, 6, size=(10, 9, 8)).astype(np.int16)
    table = labels.default_table(np.unique(data))
    drawn = labels.drawn_indices(table)
    grids = labels.indicator_grids(data, drawn)
    index_of = dict(drawn)
    points = rng.random((4000, 3)) * (np.array(data.shape) - 1)
    claimed = np.zeros(len(points), int)
    for grid in grids.values():
        x, y = march.trilinear(grid[..., 0], points), march.trilinear(grid[..., 1], points)
        inside = x > 0.5
        claimed += inside
        corners = np.floor(points[inside]).astype(int)
        for point, corner, index in zip(points[inside], corners, y[inside]):
            assert index == pytest.approx(round(index), abs=1e-5)
            around = data[corner[0] : corner[0] + 2, corner[1] : corner[1] + 2, corner[2] : corner[2] + 2]
            assert round(index) in {index_of[v] for v in np.unique(around) if v in index_of}, point
    assert claimed.max() == 1 and claimed.mean() > 0.3  # one group at most, and many points inside a label


def test_indicator_grids_leave_out_hidden_labels_and_cropped_voxels():
    data = np.zeros((8, 8, 8), np.int16)
    data[1:4, 1:4, 1:4], data[5:7, 5:7, 5:7] = 1, 2
    table = labels.default_table([0, 1, 2])
    table = table.with_label(labels.Label(2, "hidden", (1.0, 0.0, 0.0), 0.8, False))
    crop = np.ones(data.shape, bool)
    crop[:2] = False
    grids = labels.indicator_grids(data, labels.drawn_indices(table), active_mask=crop)
    (grid,) = grids.values()
    assert grid[..., 0].sum() == 2 * 3 * 3 and grid[5:7, 5:7, 5:7, 0].max() == 0.0
