"""core.vdb: Volume → .vdb → Volume, with the transform, metadata, NaN handling and atomic writes checked."""

import json
import os

import numpy as np
import pytest

from helpers import rotation, shared
from voxel_optics.core import io, vdb
from voxel_optics.core.io import VolumeReadError
from voxel_optics.core.volume import Volume


def oblique_volume(dtype=np.int16, shape=(7, 9, 11)):
    rng = np.random.default_rng(5)
    data = rng.integers(-1024, 3000, size=shape).astype(dtype)
    affine = np.eye(4)
    affine[:3, :3] = rotation((1, 2, 3), 25) @ np.diag([0.7, 0.8, 2.5])
    affine[:3, 3] = (-120.5, 33.25, 7.0)
    return Volume(
        data=data, affine=affine, name="oblique", units="HU", modality="CT", metadata={"path": "/data/oblique.nrrd"}
    )


def test_round_trip_values_affine_and_transform(ov, tmp_path):
    volume = oblique_volume()
    path = tmp_path / "öblique scan.vdb"
    report = vdb.write_vdb(volume, path, scene_units_per_mm=0.01)
    assert report["voxel_count"] == 7 * 9 * 11 and report["nan_count"] == 0
    assert 0 < report["active_voxel_count"] <= report["voxel_count"] and report["seconds"] >= 0
    assert os.listdir(tmp_path) == ["öblique scan.vdb"]
    grids, _ = ov.readAll(str(path))
    grid = grids[0]
    assert grid.name == "density" and grid.valueTypeName == "float"
    matrix = np.diag([0.01, 0.01, 0.01, 1.0]) @ volume.affine
    for ijk in [(0, 0, 0), (6, 8, 10), (3, 1, 7), (1, 0, 0)]:
        np.testing.assert_allclose(grid.transform.indexToWorld(ijk), (matrix @ [*ijk, 1.0])[:3], atol=1e-9)
    accessor = grid.getConstAccessor()
    for ijk in [(0, 0, 0), (6, 8, 10), (3, 1, 7)]:
        assert accessor.getValue(ijk) == float(volume.data[ijk])
    back = vdb.read_vdb(path)
    assert back.data.dtype == np.int16 and back.shape == volume.shape
    np.testing.assert_array_equal(back.data, volume.data)
    np.testing.assert_allclose(back.affine, volume.affine, atol=1e-12)
    assert (back.units, back.modality, back.name) == ("HU", "CT", "oblique")
    assert back.metadata["grid_names"] == ["density"]
    json.dumps(back.metadata)


@pytest.mark.parametrize("mirrored", [False, True])
def test_a_render_shift_moves_every_grids_transform_back_and_read_undoes_it(ov, tmp_path, mirrored):
    """render_shift_voxels (Blender before 5.0 draws voxel i at index i + ½): every grid's transform puts
    i + shift where the unshifted file puts i — the value grid, an extra grid on its voxels and one with its own
    affine (a pyramid level) —, read_vdb gives the affine back, and the cache hash carries the shift."""
    volume = oblique_volume(np.float32)
    if mirrored:
        volume = Volume(volume.data, volume.affine @ np.diag([1.0, 1.0, -1.0, 1.0]), volume.name, "HU", "CT")
    level = Volume(volume.data[::2, ::2, ::2].copy(), volume.affine @ np.diag([2.0, 2.0, 2.0, 1.0]), "lod", "HU")
    extras = {"vo_gradient": np.ones(volume.shape, np.float32), "density_lod1": level}
    shift = (0.5, 0.5, 0.5)
    plain, moved = tmp_path / "plain.vdb", tmp_path / "moved.vdb"
    vdb.write_vdb(volume, plain, scene_units_per_mm=0.01, extra_grids=extras)
    report = vdb.write_vdb(volume, moved, scene_units_per_mm=0.01, extra_grids=extras, render_shift_voxels=shift)
    plain_grids = {g.name: g for g in ov.readAll(str(plain))[0]}
    moved_grids = {g.name: g for g in ov.readAll(str(moved))[0]}
    assert sorted(moved_grids) == sorted(plain_grids) == ["density", "density_lod1", "vo_gradient"]
    for name, before in plain_grids.items():
        after = moved_grids[name]
        for ijk in [(0, 0, 0), (3, 1, 2), (2, 4, 1)]:
            np.testing.assert_allclose(
                after.transform.indexToWorld(tuple(np.add(ijk, shift))), before.transform.indexToWorld(ijk), atol=1e-9
            )
    for name, want in (("density", volume), ("density_lod1", level)):
        back = vdb.read_vdb(moved, grid_name=name)
        np.testing.assert_allclose(back.affine, want.affine, atol=1e-9)
        np.testing.assert_array_equal(back.data, want.data)
    assert report["content_hash"] != vdb.content_hash(volume, scene_units_per_mm=0.01, extra_grids=extras)
    assert vdb.content_hash(volume, render_shift_voxels=(0, 0, 0)) == vdb.content_hash(volume)  # 5.0+: names kept
    with pytest.raises(ValueError, match="render_shift_voxels must be 3 finite numbers"):
        vdb.write_vdb(volume, tmp_path / "bad.vdb", render_shift_voxels=(0.5, float("nan"), 0.5))
    assert not (tmp_path / "bad.vdb").exists()


@pytest.mark.parametrize(
    ("dtype", "offset"), [(np.uint16, 5518.0), (np.uint16, 24418.5), (np.int16, -1000.0), (np.uint8, 100.0)]
)
def test_values_below_the_offset_come_back_exactly(ov, tmp_path, dtype, offset):
    """The import stores value − the scan's outside value; values below it are negative in the file and must
    come back as the data's own, in its dtype (casting before adding the offset wrapped them: −3331 → 62205)."""
    info = np.iinfo(dtype)
    rng = np.random.default_rng(3)
    data = rng.integers(max(info.min, -2000), min(info.max, 60000), size=(6, 7, 8), endpoint=True).astype(dtype)
    data[0, 0, 0], data[1, 1, 1] = info.min if info.min > -2000 else -2000, min(info.max, 60000)
    volume = Volume(data=data, affine=np.eye(4), name="offset")
    vdb.write_vdb(volume, tmp_path / "o.vdb", value_offset=offset)
    grid = ov.read(str(tmp_path / "o.vdb"), "density")
    assert grid.getConstAccessor().getValue((0, 0, 0)) == float(data[0, 0, 0]) - offset  # stored relative
    back = vdb.read_vdb(tmp_path / "o.vdb")
    assert back.data.dtype == dtype
    np.testing.assert_array_equal(back.data, data)


def test_a_stored_value_the_original_dtype_cannot_hold_stays_float(ov, tmp_path):
    data = np.arange(27, dtype=np.float32).reshape(3, 3, 3) + np.float32(0.25)
    volume = Volume(data=data, affine=np.eye(4), name="means", metadata={})
    vdb.write_vdb(volume, tmp_path / "f.vdb", metadata={"original_dtype": "uint16"}, value_offset=3.0)
    back = vdb.read_vdb(tmp_path / "f.vdb")
    assert back.data.dtype == np.float32
    np.testing.assert_array_equal(back.data, data)


def test_metadata_stamped_on_the_grid(ov, tmp_path):
    volume = oblique_volume()
    vdb.write_vdb(volume, tmp_path / "v.vdb")
    meta = ov.readAllGridMetadata(str(tmp_path / "v.vdb"))[0].metadata
    assert meta["units"] == "HU" and meta["modality"] == "CT" and meta["original_dtype"] == "int16"
    assert meta["value_min"] == float(volume.data.min()) and meta["value_max"] == float(volume.data.max())
    np.testing.assert_allclose(json.loads(meta["affine_mm"]), volume.affine)
    assert meta["scene_units_per_mm"] == pytest.approx(0.001)
    assert meta["source_name"] == "oblique" and meta["source_path"] == "/data/oblique.nrrd"
    assert len(meta["content_hash"]) == 40 and tuple(meta["shape"]) == volume.shape


def test_nan_and_inf_become_background(ov, tmp_path):
    data = np.linspace(-1, 1, 4 * 5 * 6, dtype=np.float32).reshape(4, 5, 6)
    data[1, 2, 3], data[0, 0, 0], data[3, 4, 5] = np.nan, np.inf, -np.inf
    volume = Volume(data=data.copy(), affine=np.diag([2.0, 2.0, 2.0, 1.0]), name="nans")
    report = vdb.write_vdb(volume, tmp_path / "nan.vdb", background=-5.0)
    assert report["nan_count"] == 3
    assert np.isnan(volume.data[1, 2, 3])  # the caller's array is left alone
    back = vdb.read_vdb(tmp_path / "nan.vdb")
    assert back.data[1, 2, 3] == -5.0 and back.data[0, 0, 0] == -5.0 and back.data[3, 4, 5] == -5.0
    finite = np.isfinite(data)
    np.testing.assert_array_equal(back.data[finite], data[finite])
    meta = back.metadata
    assert meta["value_min"] == pytest.approx(float(data[finite].min())) and meta["nan_count"] == 3


def test_pruning_with_tolerance(ov, tmp_path):
    data = np.zeros((32, 32, 32), np.float32)
    data[8:16, 8:16, 8:16] = 1.0
    data += np.float32(1e-4) * (np.arange(data.size).reshape(data.shape) % 2)
    volume = Volume(data=data, name="noisy")
    exact = vdb.write_vdb(volume, tmp_path / "exact.vdb")
    pruned = vdb.write_vdb(volume, tmp_path / "pruned.vdb", prune_tolerance=1e-3)
    assert pruned["active_voxel_count"] < exact["active_voxel_count"]
    assert pruned["active_voxel_count"] == 8**3


def test_vdb_is_current(ov, tmp_path):
    volume = oblique_volume()
    path = tmp_path / "cache.vdb"
    assert not vdb.vdb_is_current(path, volume)
    vdb.write_vdb(volume, path, scene_units_per_mm=0.01)
    assert vdb.vdb_is_current(path, volume, scene_units_per_mm=0.01)
    assert not vdb.vdb_is_current(path, volume)  # other options
    fortran = Volume(data=np.asfortranarray(volume.data), affine=volume.affine, name="x", units="HU", modality="CT")
    assert vdb.vdb_is_current(path, fortran, scene_units_per_mm=0.01)  # layout does not matter
    changed = oblique_volume()
    changed.data[3, 3, 3] += 1
    assert not vdb.vdb_is_current(path, changed, scene_units_per_mm=0.01)


def test_failed_write_leaves_no_stray_file_and_keeps_the_old(ov, tmp_path, monkeypatch):
    volume = oblique_volume()
    path = tmp_path / "keep.vdb"
    vdb.write_vdb(volume, path)
    before = path.read_bytes()

    def broken_write(filename, grids):
        with open(filename, "wb") as handle:
            handle.write(b" BDV half a file")
        raise OSError("disk full")

    monkeypatch.setattr(ov, "write", broken_write)
    with pytest.raises(OSError, match="disk full"):
        vdb.write_vdb(oblique_volume(shape=(4, 4, 4)), path)
    assert os.listdir(tmp_path) == ["keep.vdb"] and path.read_bytes() == before


def test_extra_grids_and_read_vdb_grids(ov, tmp_path):
    volume = oblique_volume(np.float32)
    gradient = np.stack(np.gradient(volume.data.astype(np.float64)), axis=-1)
    magnitude = np.linalg.norm(gradient, axis=-1)
    report = vdb.write_vdb(volume, tmp_path / "grids.vdb", extra_grids={"gradient": gradient, "magnitude": magnitude})
    assert report["grid_names"] == ["density", "gradient", "magnitude"]
    grids = vdb.read_vdb_grids(tmp_path / "grids.vdb")
    assert list(grids) == ["density", "gradient", "magnitude"]
    assert grids["gradient"].data.shape == volume.shape + (3,)
    np.testing.assert_allclose(grids["gradient"].data, gradient, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(grids["magnitude"].data, magnitude, rtol=1e-6)
    np.testing.assert_allclose(grids["magnitude"].affine, volume.affine, atol=1e-9)
    with pytest.raises(ValueError, match="extra grid 'bad'"):
        vdb.write_vdb(volume, tmp_path / "bad.vdb", extra_grids={"bad": np.zeros((2, 2, 2))})
    assert not (tmp_path / "bad.vdb").exists()


def test_read_foreign_vdb_keeps_its_index_offset(ov, tmp_path):
    grid = ov.FloatGrid()
    grid.name = "smoke"
    block = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4) + 1
    grid.copyFromArray(block, ijk=(10, 20, 30))
    grid.transform = ov.createLinearTransform(0.5)  # scene units (m in Blender)
    other = ov.Int32Grid()
    other.name = "labels"
    other.copyFromArray(np.ones((2, 2, 2), np.int32))
    ov.write(str(tmp_path / "foreign.vdb"), grids=[other, grid])
    volume = io.read(tmp_path / "foreign.vdb")
    assert volume.metadata["vdb_grid"] == "smoke" and volume.metadata["grid_names"] == ["labels", "smoke"]
    np.testing.assert_array_equal(volume.data, block)
    assert volume.metadata["scene_units_source"].startswith("assumed")
    np.testing.assert_allclose(volume.affine[:3, 3], np.array([10, 20, 30]) * 0.5 / 0.001)
    np.testing.assert_allclose(volume.spacing, [500.0] * 3)


def test_ct_through_vdb_and_back(ov, tmp_path):
    ct = io.read(shared("ct_chest_lung1.nrrd"))
    report = vdb.write_vdb(ct, tmp_path / "ct.vdb", background=-1024.0)
    assert report["voxel_count"] == 512 * 512 * 48
    assert io.detect(tmp_path / "ct.vdb") == "vdb"
    back = io.read(tmp_path / "ct.vdb")
    assert back.data.dtype == np.int16 and back.units == "HU"
    for ijk in [(0, 0, 0), (256, 256, 24), (511, 100, 47)]:
        assert back.data[ijk] == ct.data[ijk]
    np.testing.assert_allclose(back.affine, ct.affine)
    corners = back.corners_mm()
    np.testing.assert_allclose(corners, ct.corners_mm())


def test_atomic_scale_is_refused_with_advice(ov, tmp_path):
    volume = io.read(shared("xray_density_1jzv.ccp4"))
    with pytest.raises(ValueError, match="scene_units_per_mm"):
        vdb.write_vdb(volume, tmp_path / "tiny.vdb")
    assert os.listdir(tmp_path) == []
    vdb.write_vdb(volume, tmp_path / "sized.vdb", scene_units_per_mm=1e6)  # 1 Å = 0.1 scene units
    back = vdb.read_vdb(tmp_path / "sized.vdb")
    np.testing.assert_allclose(back.affine, volume.affine, rtol=1e-12, atol=1e-20)


def test_bad_vdb_files(ov, tmp_path):
    (tmp_path / "junk.vdb").write_bytes(b" BDV" + b"\0" * 50)
    with pytest.raises(VolumeReadError, match="junk.vdb"):
        vdb.read_vdb(tmp_path / "junk.vdb")
    empty = ov.FloatGrid()
    empty.name = "nothing"
    ov.write(str(tmp_path / "empty.vdb"), grids=[empty])
    with pytest.raises(VolumeReadError, match="at least one grid with voxels"):
        vdb.read_vdb(tmp_path / "empty.vdb")
    with pytest.raises(ValueError, match="one 3D grid"):
        vdb.write_vdb(Volume(data=np.zeros((2, 2, 2, 2))), tmp_path / "4d.vdb")


_CUT_SHORT_WRITE = """
import json, os, resource, sys
sys.path.insert(0, {tools!r})
import source_package
source_package.install()
import numpy as np
from voxel_optics.core import vdb
from voxel_optics.core.volume import Volume
volume = Volume(data=np.random.default_rng(1).random((40, 40, 40)).astype(np.float32), name="noise")
soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
resource.setrlimit(resource.RLIMIT_FSIZE, (50_000, hard))  # the disk takes 50 kB of a 260 kB file
try:
    vdb.write_vdb(volume, os.path.join({folder!r}, "noise.vdb"))
    print(json.dumps({{"raised": None}}))
except OSError as exc:
    print(json.dumps({{"raised": type(exc).__name__, "message": str(exc), "errno": exc.errno}}))
"""


def test_a_write_cut_short_is_refused_and_leaves_nothing(tmp_path):
    """OpenVDB's writer returns as if it had written a file the disk took only part of (its C++ stream fails
    silently; seen with a file-size limit here): write_vdb checks the grids' extents and raises instead of moving a
    cut-off file into the cache. The limit is set in a child process (it would cut pytest's own files too)."""
    import subprocess
    import sys

    folder = tmp_path / "cache"
    folder.mkdir()
    tools = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "tools")
    script = _CUT_SHORT_WRITE.format(tools=tools, folder=str(folder))
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    assert outcome["raised"] == "CacheWriteError", (outcome, result.stderr[-2000:])
    assert "cut short while writing" in outcome["message"] and "noise.vdb" in outcome["message"], outcome
    assert os.listdir(folder) == []  # neither the cut-off file nor the temporary one


def test_a_file_cut_short_is_named_as_such(ov, tmp_path):
    path = tmp_path / "whole.vdb"
    report = vdb.write_vdb(oblique_volume(), path)
    assert vdb.cache_file_problem(path, report["content_hash"][:16]) is None
    whole = path.read_bytes()
    for cut in (0, 40, 300, len(whole) // 2, len(whole) - 1):
        (tmp_path / "cut.vdb").write_bytes(whole[:cut])
        problem = vdb.cache_file_problem(tmp_path / "cut.vdb")
        assert problem is not None and problem.startswith("cannot be read"), (cut, problem)
    assert vdb.cache_file_problem(tmp_path / "absent.vdb") == "is missing"


def test_a_foreign_file_in_the_cache_is_told_apart(ov, tmp_path):
    """A .vdb another program wrote, or ours holding other content than its name's digest says."""
    foreign = tmp_path / "foreign.vdb"
    grid = ov.FloatGrid()
    grid.copyFromArray(np.ones((4, 4, 4), np.float32))
    grid.name = "density"
    ov.write(str(foreign), grids=[grid])
    assert "not written by Voxel Optics" in vdb.cache_file_problem(foreign)
    ours = tmp_path / "ours.vdb"
    vdb.write_vdb(oblique_volume(), ours, metadata={"cache_key": "fedcba9876543210"})
    assert "other content than its name says" in vdb.cache_file_problem(ours, "0123456789abcdef")
    assert vdb.cache_file_problem(ours, "fedcba9876543210") is None
    older = tmp_path / "older.vdb"  # a values file of an earlier version: no cache_key, another hash in its name
    vdb.write_vdb(oblique_volume(), older)
    assert vdb.cache_file_problem(older, "0123456789abcdef") is None
