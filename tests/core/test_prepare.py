"""core.prepare / core.sparsity / core.lod: only the grids a scene needs, TF-aware sparsity that changes no pixel,
and a level of detail whose opacity per scene unit is the level 0's."""

import collections
import time

import numpy as np
import pytest

from helpers import rotation, shared
from voxel_optics.core import lod, march, prepare, reference, sparsity, transfer, vdb
from voxel_optics.core.camera import Camera
from voxel_optics.core.transfer import TransferFunction
from voxel_optics.core.volume import Volume

S = 0.001  # scene units per mm


def phantom(shape=(22, 20, 16), dtype=np.int16, spacing=(1.0, 1.1, 1.3)):
    """A CT-like field: air (−1000) around a soft-tissue body (40) holding two bone blobs (up to ~900), with noise."""
    rng = np.random.default_rng(3)
    x, y, z = np.meshgrid(*[np.linspace(-1, 1, n) for n in shape], indexing="ij")
    body = (x**2 / 0.8 + y**2 / 0.7 + z**2 / 0.9) < 1.0
    data = np.where(body, 40.0, -1000.0)
    data += 900.0 * np.exp(-((x - 0.3) ** 2 + (y + 0.1) ** 2 + z**2) / 0.03)
    data += 700.0 * np.exp(-((x + 0.35) ** 2 + (y - 0.2) ** 2 + (z - 0.2) ** 2) / 0.02)
    data += rng.normal(0, 15, shape)
    affine = np.eye(4)
    affine[:3, :3] = rotation((1, 2, 3), 20) @ np.diag(spacing)
    affine[:3, 3] = (-10.0, 5.0, 3.0)
    return Volume(data=data.astype(dtype), affine=affine, name="phantom", units="HU", modality="CT")


def camera_for(volume, resolution=20, distance=None, **fields):
    centre = volume.corners_mm().mean(axis=0) * S
    size = float(np.linalg.norm(volume.extent_mm())) * S
    return Camera.orbit(
        centre,
        distance or 2.2 * size,
        35,
        25,
        resolution_x=resolution,
        resolution_y=resolution,
        clip_start=1e-4,
        clip_end=10.0,
        **fields,
    )


def two_band_tf():
    """Zero on air and on soft tissue, a visible skin band in between, bone opaque: only one band can be inactive."""
    return transfer.preset("ct_skin_bone")


def bone_tf():
    return transfer.preset("ct_bone")


def render_pair(volume, tf, mode, mask, background, planes=(), **options):
    matrix = np.diag([S, S, S, 1.0]) @ volume.affine
    camera = camera_for(volume)
    full = reference.render(volume.data, matrix, tf, camera, mode, cutting_planes=planes, **options)
    cut = reference.render(
        sparsity.masked(volume.data, mask, background), matrix, tf, camera, mode, cutting_planes=planes, **options
    )
    return full, cut


# -- the TF's zero set and the background ---------------------------------------------------------------


def test_zero_intervals_are_exact_bands_of_zero_opacity():
    assert sparsity.zero_intervals(bone_tf(), -1024, 3071) == [(-1024.0, 150.0)]
    assert sparsity.zero_intervals(two_band_tf(), -1024, 3071) == [(-1024.0, -700.0), (-150.0, 200.0)]
    shells = transfer.preset("potential_shells", (-2.0, 2.0))
    np.testing.assert_allclose(sparsity.zero_intervals(shells, -10, 10), [(-10.0, -2.3), (-1.7, 1.7), (2.3, 10.0)])
    assert sparsity.zero_intervals(transfer.preset("potential_diverging", (-1, 1)), -5, 5) == [(0.0, 0.0)]
    constant = TransferFunction("c", [[0, 1, 1, 1]], [[0, 0.3]])
    assert sparsity.zero_intervals(constant, -1, 1) == []
    for tf in (bone_tf(), two_band_tf(), shells):
        for z0, z1 in sparsity.zero_intervals(tf, -1024, 3071):
            assert transfer.max_opacity_over(tf, np.array([z0]), np.array([z1]))[0] == 0.0


def test_background_is_the_band_that_frees_most_cells():
    volume = phantom()
    ranges = sparsity.CellRanges(volume.data)
    background, interval, count = sparsity.choose_background(ranges, two_band_tf())
    bands = sparsity.zero_intervals(two_band_tf(), ranges.data_min, ranges.data_max)
    assert len(bands) == 2 and bands[0][0] == ranges.data_min < -1024 and bands[1] == (-150.0, 200.0)
    air, tissue = (int(np.count_nonzero(sparsity._in_interval(ranges, band))) for band in bands)
    assert count == max(air, tissue) and count > 0
    assert interval == (bands[0] if air >= tissue else bands[1])
    assert interval[0] <= background <= interval[1] and two_band_tf().opacity(background) == 0.0
    # a bone TF: the data minimum (air) is the background
    assert sparsity.choose_background(ranges, bone_tf())[0] == float(volume.data.min())
    # potential shells: the band around 0, not the data minimum beyond the negative shell
    rng = np.random.default_rng(0)
    field = rng.normal(0, 0.4, (12, 12, 12))
    field[0, 0, 0], field[-1, -1, -1] = -30.0, 30.0
    background, interval, _ = sparsity.choose_background(
        sparsity.CellRanges(field), transfer.preset("potential_shells", (-1, 1))
    )
    np.testing.assert_allclose(interval, (-0.85, 0.85))
    assert background == 0.0


def test_a_sample_between_two_invisible_voxels_can_be_visible():
    """opacity(data) > 0 is not the test: 0 and 300 are both clear, but their trilinear blend passes 150."""
    tf = TransferFunction("band", [[0, 1, 1, 1]], [[0, 0], [100, 0], [150, 0.8], [200, 0], [300, 0]])
    data = np.zeros((6, 6, 6), dtype=np.float32)
    data[3:, :, :] = 300.0
    assert np.all(tf.opacity(data) == 0.0)
    mask = sparsity.active_mask(data, tf)
    assert mask[2:4].all()  # the two voxels around the visible crossing (and the dilation) stay
    assert mask.sum() < mask.size or mask.all()
    volume = Volume(data=data, affine=np.diag([1.0, 1.0, 1.0, 1.0]))
    result = reference.render(data, np.diag([S, S, S, 1.0]), tf, camera_for(volume), "EMISSION_ABSORPTION")
    assert result.image.max() > 0.01  # the crossing is visible indeed


# -- the guarantee: same pixels with and without sparsity --------------------------------------------------


@pytest.mark.parametrize(
    "mode, options",
    [
        ("EMISSION_ABSORPTION", {}),
        ("XRAY", {}),
        ("EMISSION", {}),
        ("SHADED", {}),
        ("SHADOWS", {"light_direction": (0.3, -0.5, -1.0)}),
        ("EMISSION_ABSORPTION", {"classification": "PRE"}),
        ("EMISSION_ABSORPTION", {"empty_space_skipping": True, "early_termination": True}),
    ],
)
@pytest.mark.parametrize("tf_name", ["ct_bone", "ct_skin_bone"])
def test_reference_renders_the_same_pixels_with_sparsity(mode, options, tf_name):
    volume = phantom()
    tf = transfer.preset(tf_name)
    found = sparsity.tf_sparsity(volume.data, tf)
    assert 0 < found.active_count < 0.8 * volume.data.size, "the test must leave voxels inactive"
    assert tf.opacity(found.background) == 0.0
    full, cut = render_pair(volume, tf, mode, found.mask, found.background, **options)
    assert full.image.max() > 0.01
    np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)
    np.testing.assert_allclose(cut.alpha, full.alpha, rtol=0, atol=1e-6)


def test_preintegrated_needs_the_dilation_of_its_step_reach():
    volume = phantom(spacing=(1.0, 1.0, 1.0))
    tf = bone_tf()
    # background = the data minimum: the reference sizes its pre-integration table by the grid's value range,
    # so a masked grid with another minimum would change the table's discretisation (not the optics)
    prepared = prepare.prepare(
        volume, tf, "EMISSION_ABSORPTION", classification="PREINTEGRATED", background=float(volume.data.min())
    )
    assert prepared.report["sparsity"]["dilate"] >= 1
    full, cut = render_pair(
        volume, tf, "EMISSION_ABSORPTION", prepared.active_mask, prepared.background, classification="PREINTEGRATED"
    )
    np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)


def test_isosurface_sparsity_keeps_every_crossing():
    volume = phantom()
    for iso in (0.0, 100.0):  # the body's surface, and the bone blobs'
        found = sparsity.tf_sparsity(volume.data, bone_tf(), iso_value=iso)
        assert found.rule == "iso" and found.active_count < 0.8 * volume.data.size
        full, cut = render_pair(volume, bone_tf(), "ISOSURFACE", found.mask, found.background, iso_value=iso)
        assert full.alpha.sum() > 3
        np.testing.assert_array_equal(cut.alpha, full.alpha)
        np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)

    np.testing.assert_array_equal(cut.alpha, full.alpha)
    np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)


def test_cutting_planes_and_crop_drop_voxels_and_change_no_pixel():
    volume = phantom()
    matrix = np.diag([S, S, S, 1.0]) @ volume.affine
    centre = (matrix @ np.r_[np.array(volume.shape) / 2.0, 1.0])[:3]
    planes = [(centre, (1.0, 0.2, -0.1))]
    crop = np.eye(4)
    crop[:3, :3] = rotation((0, 0, 1), 10) @ np.diag([0.008, 0.007, 0.006])
    crop[:3, 3] = centre
    kept = sparsity.cut_mask(volume.shape, matrix, planes, crop)
    assert 0 < kept.sum() < 0.5 * kept.size
    # a voxel far on the removed side is dropped; the crop box centre is kept
    ijk = np.argwhere(~kept)
    world = ijk @ matrix[:3, :3].T + matrix[:3, 3]
    assert np.all(
        ((world - centre) @ np.array([1.0, 0.2, -0.1]) < 0)
        | (np.abs((world - centre) @ np.linalg.inv(crop[:3, :3]).T).max(axis=1) > 1)
    )
    prepared = prepare.prepare(volume, two_band_tf(), "EMISSION_ABSORPTION", cutting_planes=planes, crop=crop)
    assert prepared.report["active_voxels"] <= kept.sum()
    box_planes = [
        (centre + sign * crop[:3, axis], -sign * np.linalg.inv(crop[:3, :3])[axis])
        for axis in range(3)
        for sign in (1.0, -1.0)
    ]
    full, cut = render_pair(
        volume,
        two_band_tf(),
        "EMISSION_ABSORPTION",
        prepared.active_mask,
        prepared.background,
        planes=planes + box_planes,
    )
    assert full.image.max() > 0.01
    np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)


def test_float_data_with_nan_and_all_modes_of_masking():
    volume = phantom(dtype=np.float32)
    volume.data[:4, :4, :] = np.nan
    tf = bone_tf()
    found = sparsity.tf_sparsity(volume.data, tf)
    assert found.active_count < 0.5 * volume.data.size
    full, cut = render_pair(volume, tf, "EMISSION_ABSORPTION", found.mask, found.background)
    np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)


def test_dilation_and_corners():
    cells = np.zeros((5, 5, 5), dtype=bool)
    cells[2, 2, 2] = True
    voxels = sparsity.voxels_of_cells(cells, (6, 6, 6), dilate=0)
    assert voxels.sum() == 8 and voxels[2:4, 2:4, 2:4].all()
    grown = sparsity.voxels_of_cells(cells, (6, 6, 6), dilate=1)
    assert grown.sum() == 64 and grown[1:5, 1:5, 1:5].all()
    np.testing.assert_array_equal(sparsity.dilate_voxels(voxels, 1), grown)
    flat = sparsity.voxels_of_cells(np.ones((3, 1, 3), dtype=bool), (4, 1, 4), dilate=1)
    assert flat.shape == (4, 1, 4) and flat.all()


# -- OpenVDB ----------------------------------------------------------------------------------------------


def test_write_vdb_makes_masked_voxels_inactive_background(ov, tmp_path):
    volume = phantom()
    found = sparsity.tf_sparsity(volume.data, bone_tf())
    plain = vdb.write_vdb(volume, tmp_path / "plain.vdb")
    sparse = vdb.write_vdb(volume, tmp_path / "sparse.vdb", background=found.background, active_mask=found.mask)
    assert sparse["active_voxel_count"] <= found.active_count == sparse["active_mask_voxels"]
    assert sparse["active_voxel_count"] < plain["active_voxel_count"]
    assert sparse["mem_bytes"] < plain["mem_bytes"] and sparse["file_bytes"] < plain["file_bytes"]
    assert sparse["content_hash"] != plain["content_hash"]
    back = vdb.read_vdb(tmp_path / "sparse.vdb")
    np.testing.assert_array_equal(back.data, sparsity.masked(volume.data, found.mask, found.background))
    assert back.metadata["background"] == found.background
    grid = ov.read(str(tmp_path / "sparse.vdb"), "density")
    assert grid.background == found.background
    accessor = grid.getConstAccessor()
    off = np.argwhere(~found.mask)
    for ijk in off[:: max(1, len(off) // 50)]:
        value, active = accessor.probeValue(tuple(int(v) for v in ijk))
        assert not active and value == found.background
    assert vdb.vdb_is_current(tmp_path / "sparse.vdb", volume, background=found.background, active_mask=found.mask)
    assert not vdb.vdb_is_current(tmp_path / "sparse.vdb", volume, background=found.background)


def test_write_prepared_with_extra_grids_and_pyramid_levels(ov, tmp_path):
    volume = phantom()
    prepared = prepare.prepare(volume, bone_tf(), "SHADED")
    # the scan's outside value (the import's value offset) is the background when the TF is zero there
    assert prepared.background == prepared.value_offset == volume.outside_value()
    levels = lod.build_pyramid(volume.data, volume.affine, levels=2)
    pyramid = [Volume(data=level.data, affine=level.affine) for level in levels[1:]]
    report = vdb.write_prepared(prepared, tmp_path / "prepared.vdb", pyramid_levels=pyramid)
    assert report["grid_names"] == ["density", "vo_gradient", "density_lod1", "density_lod2"]
    grids = vdb.read_vdb_grids(tmp_path / "prepared.vdb")
    density = grids["density"]
    # stored relative to the offset: inactive voxels (and empty space) store exactly 0; read_vdb adds it back
    assert density.metadata["value_offset"] == pytest.approx(prepared.value_offset)
    np.testing.assert_array_equal(density.data[~prepared.active_mask], np.float32(prepared.value_offset))
    np.testing.assert_allclose(density.data, prepared.grids["density"], rtol=0, atol=1e-3)
    grid = ov.read(str(tmp_path / "prepared.vdb"), "density")
    assert grid.background == 0.0 and grid.activeVoxelCount() <= prepared.active_mask.sum() + 8
    stored = np.zeros(volume.shape, np.float32)
    grid.copyToArray(stored, ijk=(0, 0, 0))
    np.testing.assert_array_equal(stored[~prepared.active_mask], 0.0)
    # the active box stays the whole grid (EEVEE's texture and froxel culling follow it)
    assert grid.evalActiveVoxelBoundingBox() == ((0, 0, 0), tuple(n - 1 for n in volume.shape))
    np.testing.assert_allclose(grids["vo_gradient"].data[~prepared.active_mask], 0.0)
    np.testing.assert_allclose(
        grids["vo_gradient"].data[prepared.active_mask], prepared.grids["gradient"][prepared.active_mask], rtol=1e-6
    )
    np.testing.assert_allclose(grids["density_lod1"].affine, levels[1].affine, atol=1e-9)
    np.testing.assert_allclose(grids["density_lod2"].data, levels[2].data, atol=1e-3)
    assert density.metadata["lod_level"] == 0
    assert report["content_hash"] == vdb.prepared_content_hash(prepared, pyramid_levels=pyramid)
    assert report["content_hash"] != vdb.prepared_content_hash(prepare.prepare(volume, two_band_tf(), "SHADED"))


def test_a_mirroring_affine_is_written_with_a_reversed_axis_and_read_back(ov, tmp_path):
    """Cycles renders nothing for a grid whose transform mirrors: such volumes are stored with k reversed."""
    volume = phantom()
    volume.affine[:, [0, 1]] = volume.affine[:, [1, 0]]
    assert np.linalg.det(volume.affine[:3, :3]) < 0
    found = sparsity.tf_sparsity(volume.data, bone_tf())
    gradient = np.random.default_rng(1).normal(size=volume.shape + (3,)).astype(np.float32)
    vdb.write_vdb(
        volume,
        tmp_path / "m.vdb",
        background=found.background,
        active_mask=found.mask,
        extra_grids={"gradient": gradient},
        scene_units_per_mm=S,
    )
    grid = ov.read(str(tmp_path / "m.vdb"), "density")
    assert grid["index_flipped_axis"] == 2
    matrix = np.array([grid.transform.indexToWorld(ijk) for ijk in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]])
    assert np.linalg.det((matrix[1:] - matrix[0]).T) > 0
    ijk = (3, 4, 5)
    flipped = (3, 4, volume.shape[2] - 1 - 5)
    np.testing.assert_allclose(
        grid.transform.indexToWorld(flipped), (np.diag([S, S, S, 1.0]) @ volume.affine @ [*ijk, 1.0])[:3], atol=1e-9
    )
    back = vdb.read_vdb_grids(tmp_path / "m.vdb")
    np.testing.assert_array_equal(back["density"].data, sparsity.masked(volume.data, found.mask, found.background))
    np.testing.assert_allclose(back["density"].affine, volume.affine, atol=1e-9)
    keep = found.mask
    np.testing.assert_allclose(back["gradient"].data[keep], gradient[keep])


# -- level of detail ----------------------------------------------------------------------------------------


def test_pyramid_geometry_keeps_the_physical_extent():
    for shape, spacing in [((16, 16, 16), (1, 1, 1)), ((17, 12, 9), (0.5, 0.6, 2.0)), ((64, 64, 6), (0.6, 0.6, 5))]:
        affine = np.eye(4)
        affine[:3, :3] = rotation((1, 1, 0), 30) @ np.diag(spacing)
        affine[:3, 3] = (3, -2, 1)
        base = Volume(np.zeros(shape), affine)
        levels = lod.level_geometry(shape, affine)
        assert len(levels) > 1
        for level in levels:
            np.testing.assert_allclose(
                Volume(np.zeros(level.shape), level.affine).corners_mm(), base.corners_mm(), atol=1e-9
            )
    ct = lod.level_geometry((512, 512, 48), np.diag([0.57, 0.57, 5.0, 1.0]))
    assert [level.shape for level in ct[:5]] == [
        (512, 512, 48),
        (256, 256, 48),
        (128, 128, 48),
        (64, 64, 48),
        (32, 32, 48),
    ]


def test_low_pass_keeps_constants_and_removes_the_nyquist_frequency():
    constant = np.full((10, 9, 8), 3.5, dtype=np.float32)
    np.testing.assert_allclose(lod.downsample(constant, (True, True, True)), 3.5, rtol=1e-6)
    checker = np.indices((16, 16, 16)).sum(axis=0) % 2 * 2.0 - 1.0
    coarse = lod.downsample(checker, (True, True, True))
    assert coarse.shape == (8, 8, 8) and np.abs(coarse[1:-1, 1:-1, 1:-1]).max() < 1e-6
    ramp = np.arange(32, dtype=np.float32)[:, None, None] * np.ones((1, 4, 4), np.float32)
    half = lod.halve_axis(ramp, 0)
    np.testing.assert_allclose(half[1:-1, 0, 0], 2 * np.arange(1, 15) + 0.5, atol=1e-5)  # values at 2u + ½


def test_homogeneous_region_has_the_same_transmittance_at_every_level():
    shape = (32, 32, 32)
    affine = np.diag([0.5, 0.5, 0.5, 1.0])
    tf = TransferFunction("flat", [[0, 1, 1, 1], [1, 1, 1, 1]], [[0, 0.0], [1, 0.2]], unit_distance_voxels=2.0)
    data = np.full(shape, 0.5, dtype=np.float32)
    levels = lod.build_pyramid(data, affine, levels=3)
    assert len(levels) == 4
    camera = Camera.look_at(
        (8.0 * S, 8.0 * S, 40.0 * S),
        (8.0 * S, 8.0 * S, 0.0),
        type="ORTHO",
        ortho_scale=20 * S,
        resolution_x=9,
        resolution_y=9,
        clip_start=1e-4,
        clip_end=1.0,
    )
    images = []
    for level in levels:
        level_tf = lod.tf_for_level(tf, lod.spacing_ratio(level, affine))
        result = reference.render(level.data, np.diag([S, S, S, 1.0]) @ level.affine, level_tf, camera, "XRAY")
        images.append(result.image)
    expected = (1 - 0.1) ** (16.0 / 1.0)  # α(0.5) = 0.1 per Δ0 = 2 voxels = 1 mm; 16 mm of path
    assert abs(images[0][4, 4, 0] - expected) < 1e-9
    for image in images[1:]:
        np.testing.assert_allclose(image, images[0], rtol=0, atol=1e-9)


def test_choose_level_from_the_footprint():
    shape, affine = (128, 128, 128), np.diag([0.5, 0.5, 0.5, 1.0])
    levels = lod.level_geometry(shape, affine)
    matrix = np.diag([S, S, S, 1.0]) @ affine
    centre = np.full(3, 32.0 * S)
    # 64 mm object 0.3 m away, 50 mm lens on a 36 mm sensor: a 0.5 mm voxel is ≈ 0.12 px at 64 px wide
    small = Camera.look_at(centre + (0, 0, 0.3), centre, resolution_x=64, resolution_y=64)
    big = Camera.look_at(centre + (0, 0, 0.3), centre, resolution_x=4096, resolution_y=4096)
    level_small, info = lod.choose_level(shape, matrix, small, levels, "STANDARD")
    assert level_small >= 2 and info["footprint_px"] <= 1.0
    assert lod.choose_level(shape, matrix, big, levels, "STANDARD")[0] == 0
    assert lod.choose_level(shape, matrix, small, levels, "DRAFT")[0] == level_small + 1
    assert lod.choose_level(shape, matrix, small, levels, "FINAL")[0] == level_small - 1
    inside = Camera.look_at(centre, centre + (0, 0, -1), resolution_x=64, resolution_y=64, clip_start=1e-3)
    assert lod.choose_level(shape, matrix, inside, levels, "STANDARD")[0] == 0
    ortho = Camera.look_at(
        centre + (0, 0, 0.3), centre, type="ORTHO", ortho_scale=0.064, resolution_x=32, resolution_y=32
    )
    level, info = lod.choose_level(shape, matrix, ortho, levels, "STANDARD")
    assert level == 2 and abs(info["footprint_px"] - 1.0) < 1e-9  # 2 mm voxels, 2 mm pixels


# -- grids on demand ---------------------------------------------------------------------------------------


def test_grids_for_each_mode():
    assert prepare.grids_for("MIP") == {"density"}
    assert prepare.grids_for("EMISSION_ABSORPTION") == {"density"}
    assert prepare.grids_for("SHADED") == {"density", "gradient"}
    assert prepare.grids_for("ISOSURFACE") == {"density", "gradient"}
    assert prepare.grids_for("LIT") == {"density"}
    assert prepare.grids_for("LIT", gradient=True) == {"density", "gradient"}
    assert prepare.grids_for("SHADOWS") == {"density", "light"}
    assert prepare.grids_for("LIT", shadows=True) == {"density", "light"}
    assert prepare.grids_for("EMISSION_ABSORPTION", "PRE") == {"density", "emission", "extinction"}
    assert prepare.grids_for("MIP", "PRE", shadows=True, gradient=True) == {"density"}
    with pytest.raises(ValueError):
        prepare.grids_for("PHONG")


class _Counting:
    """A module seen through a proxy that counts calls of some of its functions (``counted``: name → key)."""

    def __init__(self, module, counted, counts):
        self._module, self._counted, self._counts = module, counted, counts

    def __getattr__(self, name):
        found = getattr(self._module, name)
        if name not in self._counted:
            return found

        def counting(*args, **kwargs):
            self._counts[self._counted[name]] += 1
            return found(*args, **kwargs)

        return counting


@pytest.fixture
def computed(monkeypatch):
    """How many times prepare's grid builders really ran (by key), counted from outside the code under test."""
    counts = collections.Counter()
    monkeypatch.setattr(
        prepare,
        "sparsity",
        _Counting(sparsity, {"tf_sparsity": "sparsity", "cut_mask": "cut_mask", "CellRanges": "cell_ranges"}, counts),
    )
    monkeypatch.setattr(prepare, "lod", _Counting(lod, {"downsample": "pyramid_level"}, counts))
    mine = _Counting(
        prepare,
        {
            "gradient_world": "gradient",
            "light_grid": "light",
            "classified_grids": "classified",
            "lod_error": "lod_error",
        },
        counts,
    )
    for name in ("gradient_world", "light_grid", "classified_grids", "lod_error"):
        monkeypatch.setattr(prepare, name, getattr(mine, name))
    return counts


def _computed(counts, call):
    before = dict(counts)
    result = call()
    return result, {k: v - before.get(k, 0) for k, v in counts.items() if v - before.get(k, 0)}


def test_prepare_computes_nothing_the_mode_does_not_use(computed):
    volume = phantom()
    tf = bone_tf()
    mip, work = _computed(computed, lambda: prepare.prepare(volume, tf, "MIP"))
    assert set(mip.grids) == {"density"} and mip.active_mask is None
    assert not {"gradient", "light", "classified", "sparsity", "pyramid_level", "lod_error"} & set(work)
    np.testing.assert_array_equal(mip.grids["density"], volume.data)
    ea, work = _computed(computed, lambda: prepare.prepare(volume, tf, "EMISSION_ABSORPTION"))
    assert set(ea.grids) == {"density"} and work.get("sparsity") == 1
    assert not {"gradient", "light", "classified"} & set(work)
    shaded, work = _computed(computed, lambda: prepare.prepare(volume, tf, "SHADED"))
    assert set(shaded.grids) == {"density", "gradient"} and work["gradient"] == 1
    assert not {"light", "classified"} & set(work)
    gradient = march.central_difference_gradient(volume.data) @ np.linalg.inv(volume.affine[:3, :3])
    keep = shaded.active_mask
    np.testing.assert_allclose(shaded.grids["gradient"][keep], gradient[keep], rtol=1e-5, atol=1e-3)
    pre, work = _computed(computed, lambda: prepare.prepare(volume, tf, "EMISSION_ABSORPTION", classification="PRE"))
    assert set(pre.grids) == {"density", "emission", "extinction"} and work["classified"] == 1
    assert "gradient" not in work
    rgb, sigma = transfer.classify_voxels(tf, volume.data, volume.mean_spacing * S)
    keep = pre.active_mask
    np.testing.assert_allclose(pre.grids["extinction"][keep], sigma[keep], rtol=1e-6)
    np.testing.assert_allclose(pre.grids["emission"][keep], (rgb * sigma[..., None])[keep], rtol=1e-5)
    assert np.all(sigma[~keep] == 0)  # inactive voxels were clear: zeroing them changes nothing
    shadows, work = _computed(computed, lambda: prepare.prepare(volume, tf, "SHADOWS", light_direction=(0, 0, -1)))
    assert set(shadows.grids) == {"density", "light"} and work["light"] == 1 and "gradient" not in work
    lit = shadows.grids["light"][shadows.active_mask]
    assert lit.min() >= 0 and lit.max() <= 1 and lit.min() < 0.99


def test_prepare_reuses_the_cache_on_a_tf_edit(computed):
    volume = phantom()
    cache = {}
    prepare.prepare(volume, bone_tf(), "EMISSION_ABSORPTION", cache=cache)
    edited = bone_tf().windowed(-900, 3500)
    again, work = _computed(computed, lambda: prepare.prepare(volume, edited, "EMISSION_ABSORPTION", cache=cache))
    assert "cell_ranges" not in work and work["sparsity"] == 1
    assert (
        again.report["sparsity"]["active_voxels"]
        != prepare.prepare(volume, bone_tf(), "EMISSION_ABSORPTION").report["active_voxels"]
    )


def test_prepare_picks_a_coarser_level_for_a_small_image_and_reports_its_error():
    volume = phantom(shape=(48, 44, 40), spacing=(1.0, 1.0, 1.0))
    tf = bone_tf()
    frame = float(np.linalg.norm(volume.extent_mm())) * S
    far = camera_for(volume, resolution=16, type="ORTHO", ortho_scale=frame)  # ≈ 3.6 voxels per pixel
    prepared = prepare.prepare(volume, tf, "EMISSION_ABSORPTION", camera=far, quality="STANDARD", max_error=None)
    level = prepared.report["level"]
    assert prepared.level >= 1 and level["level"] == prepared.level
    assert prepared.shape == lod.level_geometry(volume.shape, volume.affine)[prepared.level].shape
    error = level["error_vs_level0"]
    assert error["estimated"] and 0 < error["rmse"] < 0.1
    assert prepared.tf.unit_distance_voxels == pytest.approx(tf.unit_distance_voxels / level["spacing_ratio"])
    np.testing.assert_allclose(
        Volume(prepared.grids["density"], prepared.affine).corners_mm(), volume.corners_mm(), atol=1e-9
    )
    near = camera_for(volume, resolution=256, distance=0.12)
    assert prepare.prepare(volume, tf, "EMISSION_ABSORPTION", camera=near).level == 0
    draft = prepare.prepare(volume, tf, "EMISSION_ABSORPTION", camera=far, quality="DRAFT", estimate_error=False)
    assert draft.level == min(prepared.level + 1, level["levels"] - 1)
    # an error bound sends the choice back to finer levels, and says which it rejected
    bounded = prepare.prepare(
        volume, tf, "EMISSION_ABSORPTION", camera=far, quality="DRAFT", max_error=0.5 * error["rmse"]
    )
    info = bounded.report["level"]
    assert bounded.level < draft.level and info["rejected"][0]["level"] == draft.level
    assert info["error_vs_level0"]["rmse"] <= 0.5 * error["rmse"]


# -- the chest CT ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chest():
    from voxel_optics.core import io

    return io.read(shared("ct_chest_lung1.nrrd"))


def test_chest_ct_bone_sparsity_is_fast_and_leaves_well_under_half_active(chest):
    assert chest.shape == (512, 512, 48)
    tf = bone_tf()
    ranges = sparsity.CellRanges(chest.data)
    started = time.perf_counter()
    found = sparsity.tf_sparsity(chest.data, tf, ranges=ranges)
    seconds = time.perf_counter() - started
    assert found.active_fraction < 0.25 and found.background == -1024.0
    assert seconds < 1.5, f"mask took {seconds:.2f} s"
    # same pixels on a crop of the scan (a small render keeps the test fast)
    crop = Volume(data=chest.data[160:352, 200:330, 10:30], affine=chest.affine)
    part = sparsity.tf_sparsity(crop.data, tf)
    full, cut = render_pair(crop, tf, "EMISSION_ABSORPTION", part.mask, part.background)
    assert full.image.max() > 0.05
    np.testing.assert_allclose(cut.image, full.image, rtol=0, atol=1e-6)
