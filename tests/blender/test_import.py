"""Importing real volume files in Blender: true physical size and orientation, exact grid values, clean failures."""

import importlib
import json
import os

import numpy as np
import pytest

from blender_env import ROOT, bpy, scene_state
from voxel_optics.core import _deps
from voxel_optics.core import io as core_io

VOLUMES = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
# file → (shape, spacing in mm) from ../shared/data/README.md (independent of our readers)
REAL = {
    "mri_head_colin27.nii.gz": ((181, 217, 181), (1.0, 1.0, 1.0)),
    "ct_chest_lung1.nrrd": ((512, 512, 48), None),
    "microscopy_nuclei.tif": ((256, 256, 60), None),
    "protein_potential_mache.dx.gz": ((129, 129, 129), None),
    "xray_density_1jzv.ccp4": ((96, 76, 70), None),
}


def _cell_box_world(obj, shape):
    """World corners of the grid's voxel-cell box, from the grid transform Blender itself loaded."""
    from mathutils import Vector

    grid = obj.data.grids[0]
    n = np.array(shape)
    to_world = obj.matrix_world @ grid.matrix_object
    corners = [
        to_world @ Vector((x, y, z)) for x in (-0.5, n[0] - 0.5) for y in (-0.5, n[1] - 0.5) for z in (-0.5, n[2] - 0.5)
    ]
    return np.array([tuple(c) for c in corners])


def _read_grid(obj, shape):
    """The density grid of the .vdb Blender loaded, as an array of the scan's shape."""
    openvdb = _deps.openvdb()
    grid = openvdb.read(bpy.path.abspath(obj.data.filepath), "density")
    array = np.zeros(shape, dtype=np.float32)
    grid.copyToArray(array, ijk=(0, 0, 0))
    return array


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_file_imports_true_to_size_with_exact_values(clean_scene, extension, name):
    path = os.path.join(VOLUMES, name)
    assert bpy.ops.voxel_optics.import_volume(filepath=path) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "VOLUME" and obj.select_get()
    assert obj.name.startswith(name.split(".")[0])
    volume = core_io.read(path)
    shape, spacing = REAL[name]
    assert volume.shape == shape
    if spacing:
        assert np.allclose(volume.spacing, spacing)
    settings = obj.data.voxel_optics
    index_to_scene = np.array(json.loads(settings.affine_json))
    scale = np.linalg.norm(index_to_scene[:3, 0]) / np.linalg.norm(volume.affine[:3, 0])
    expected = volume.corners_mm() * scale  # the scan's physical box, in scene units
    got = _cell_box_world(obj, shape)
    voxel = settings.voxel_size
    # the same box (a mirroring affine is stored with its k axis flipped: corners come in another order)
    assert np.allclose(np.sort(got, axis=0), np.sort(expected, axis=0), atol=voxel * 1e-3), (got, expected)
    extent = np.ptp(got, axis=0)
    assert np.allclose(np.sort(extent), np.sort(np.abs(index_to_scene[:3, :3] @ np.array(shape))), rtol=1e-4)
    # Blender's own bounding box is leaf-granular: within one 8-voxel leaf of the cell box
    from mathutils import Vector

    bb = np.array([tuple(obj.matrix_world @ Vector(c)) for c in obj.bound_box])
    assert np.all(np.abs(bb.min(0) - got.min(0)) <= 8.5 * voxel) and np.all(
        np.abs(bb.max(0) - got.max(0)) <= 8.5 * voxel
    )
    # at chosen voxels, the grid Blender loaded holds the file's value at the file voxel's world position
    grid = _read_grid(obj, shape)
    to_grid = np.linalg.inv(np.array(obj.matrix_world @ obj.data.grids[0].matrix_object))
    rng = np.random.default_rng(0)
    for _ in range(50):
        ijk = tuple(int(rng.integers(0, n)) for n in shape)
        scene_point = index_to_scene @ np.array([*ijk, 1.0])
        g = tuple(int(round(c)) for c in (to_grid @ scene_point)[:3])
        offset = settings.value_offset  # grids store value − the scan's outside value
        want = float(volume.data[ijk]) if np.isfinite(volume.data[ijk]) else offset
        got_value = float(grid[g]) + offset
        assert got_value == pytest.approx(want, rel=1e-6, abs=1e-6), ijk
    assert settings.units == volume.units and settings.modality == volume.modality
    assert settings.transfer_function_json
    # what the engine, OSL and the prepared grids read back: the file's own values, also those below the
    # offset (stored negative; cast to uint16 before the offset was added they wrapped to ~65 000)
    values = importlib.import_module(extension + ".adapter.volume_object").values_volume(obj).data
    finite = np.isfinite(volume.data)
    assert values.shape == volume.shape and np.all(values[~finite] == np.float32(settings.value_offset))
    ulp = np.finfo(np.float32).eps * max(float(np.abs(volume.data[finite]).max()), abs(settings.value_offset))
    np.testing.assert_allclose(values[finite], volume.data[finite], rtol=0, atol=2 * ulp)  # float32 (v − o) + o
    if volume.data.dtype.kind in "iu":
        np.testing.assert_array_equal(values, volume.data)
    if name == "microscopy_nuclei.tif":
        assert (volume.data < settings.value_offset).any()  # the case that wrapped


def test_raw_file_imports_with_raw_options(clean_scene, tmp_path):
    data = (np.arange(6 * 5 * 4).reshape(4, 5, 6) * 7).astype(">i2")  # stored z, y, x (x fastest), big-endian
    path = tmp_path / "scan data ünïcode.raw"
    path.write_bytes(b"HDR!" * 4 + data.tobytes())
    result = bpy.ops.voxel_optics.import_volume(
        filepath=str(path),
        raw_shape=(6, 5, 4),
        raw_dtype="int16",
        raw_byte_order="BIG",
        raw_offset=16,
        raw_spacing=(0.5, 0.5, 2.0),
    )
    assert result == {"FINISHED"}
    obj = bpy.context.active_object
    grid = _read_grid(obj, (6, 5, 4))
    assert grid[3, 2, 1] + obj.data.voxel_optics.value_offset == data[1, 2, 3]
    assert obj.data.voxel_optics.voxel_size == pytest.approx(1.0 / 1000.0)
    extent = np.ptp(_cell_box_world(obj, (6, 5, 4)), axis=0)
    assert np.allclose(extent, np.array([6 * 0.5, 5 * 0.5, 4 * 2.0]) * 0.001)


def test_4d_nifti_becomes_a_vdb_sequence(clean_scene, tmp_path):
    import nibabel

    data = np.random.default_rng(1).random((8, 9, 10, 3)).astype(np.float32)
    path = tmp_path / "series.nii.gz"
    nibabel.save(nibabel.Nifti1Image(data, np.diag([2.0, 2.0, 2.0, 1.0])), str(path))
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path)) == {"FINISHED"}
    volume = bpy.context.active_object.data
    assert volume.is_sequence and volume.frame_duration == 3
    cache = bpy.context.preferences.addons[os.environ.get("VO_MODULE", "bl_ext.user_default.voxel_optics")]
    folder = bpy.path.abspath(cache.preferences.cache_dir)
    assert len([f for f in os.listdir(folder) if f.endswith(".vdb")]) == 3


def _bad_inputs(tmp_path):
    cases = {}
    cases["missing file"] = (str(tmp_path / "nothing here.nii.gz"), {}, "nothing here")
    nifti = tmp_path / "truncated.nii"
    src = open(os.path.join(VOLUMES, "mri_head_colin27.nii.gz"), "rb").read()
    import gzip

    raw = gzip.decompress(src)
    nifti.write_bytes(raw[: len(raw) // 3])
    cases["truncated file"] = (str(nifti), {}, "truncated")
    wrong = tmp_path / "wrong magic.nii"
    wrong.write_bytes(b"\x00" * 400)
    cases["wrong magic"] = (str(wrong), {}, "wrong magic")
    rawfile = tmp_path / "short.raw"
    rawfile.write_bytes(b"\x00" * 100)
    cases["raw size mismatch"] = (str(rawfile), {"raw_shape": (10, 10, 10), "raw_dtype": "uint8"}, "short.raw")
    flat = tmp_path / "flat image.npy"
    np.save(flat, np.zeros((32, 32), np.float32))
    cases["2D image"] = (str(flat), {}, "2D")
    cplx = tmp_path / "complex.npy"
    np.save(cplx, np.zeros((4, 4, 4), np.complex64))
    cases["complex dtype"] = (str(cplx), {}, "complex")
    zero = tmp_path / "zero.npy"
    np.save(zero, np.zeros((0, 4, 4), np.float32))
    cases["zero-length axis"] = (str(zero), {}, "zero")
    empty = tmp_path / "empty folder"
    empty.mkdir()
    cases["folder without series"] = (str(empty), {}, "empty folder")
    nan = tmp_path / "only nan.npy"
    np.save(nan, np.full((4, 4, 4), np.nan, np.float32))
    cases["no finite value"] = (str(nan), {}, "at least one finite voxel")
    bomb = tmp_path / "header bomb.npy"
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (99999, 99999, 9), }".ljust(117) + "\n"
    bomb.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + bytes(200))
    cases["header claims more than the file"] = (str(bomb), {}, "335.3 GiB")
    return cases


BAD = [
    "missing file",
    "truncated file",
    "wrong magic",
    "raw size mismatch",
    "2D image",
    "complex dtype",
    "zero-length axis",
    "folder without series",
    "no finite value",
    "header claims more than the file",
]


@pytest.mark.parametrize("case", BAD)
def test_bad_input_gives_clear_error_and_leaves_scene_and_cache_unchanged(clean_scene, extension, tmp_path, case):
    path, options, must_mention = _bad_inputs(tmp_path)[case]
    cache = bpy.path.abspath(bpy.context.preferences.addons[extension].preferences.cache_dir)
    bpy.ops.voxel_optics.add_sample_volume(resolution=8)  # something in the scene and in the cache to keep
    before = scene_state(cache)
    with pytest.raises(RuntimeError) as error:
        bpy.ops.voxel_optics.import_volume(filepath=path, **options)
    message = str(error.value)
    assert os.path.basename(path.rstrip("/")) in message or path in message, message
    assert must_mention.lower() in message.lower() or case == "truncated file", message
    assert scene_state(cache) == before


def test_importing_the_chest_ct_holds_about_three_copies_at_peak(clean_scene):
    """Peak Python-side memory (numpy included, via tracemalloc) of the whole import operator, in units of the
    CT's int16 array (512×512×48 × 2 bytes): the reader's array, the float32 grid copy, little else."""
    import tracemalloc

    array_bytes = 512 * 512 * 48 * 2
    tracemalloc.start()
    try:
        assert bpy.ops.voxel_optics.import_volume(filepath=os.path.join(VOLUMES, "ct_chest_lung1.nrrd")) == {"FINISHED"}
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    copies = peak / array_bytes
    print(f"peak {peak / 1e6:.1f} MB = {copies:.2f} copies of the int16 array")
    assert copies <= 3.6, copies


def test_folder_with_several_dicom_series_imports_the_largest_and_says_so(clean_scene, tmp_path, capfd):
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    folder = tmp_path / "two series"
    folder.mkdir()
    for series, count in (("1.2.3.4.1", 3), ("1.2.3.4.2", 5)):
        for z in range(count):
            meta = FileMetaDataset()
            meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
            meta.MediaStorageSOPInstanceUID = generate_uid()
            meta.TransferSyntaxUID = ExplicitVRLittleEndian
            ds = pydicom.Dataset()
            ds.file_meta = meta
            ds.SOPClassUID, ds.SOPInstanceUID = meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID
            ds.SeriesInstanceUID, ds.StudyInstanceUID, ds.Modality = series, "1.2.3", "CT"
            ds.Rows = ds.Columns = 4
            ds.PixelSpacing, ds.SliceThickness = [0.5, 0.5], 2.0
            ds.ImageOrientationPatient, ds.ImagePositionPatient = [1, 0, 0, 0, 1, 0], [0, 0, 2.0 * z]
            ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
            ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
            ds.RescaleSlope, ds.RescaleIntercept = 1, -1024
            ds.PixelData = (np.full((4, 4), 1000 + z, np.int16)).tobytes()
            ds.save_as(str(folder / f"{series}_{z}.dcm"), enforce_file_format=True)
    bpy.ops.voxel_optics.import_volume(filepath=str(folder))
    obj = bpy.context.active_object
    assert obj is not None and obj.type == "VOLUME"
    grid = _read_grid(obj, (4, 4, 6))
    assert np.any(grid[:, :, 4] != 0) and np.all(grid[:, :, 5] == 0)  # five slices: the larger series
    printed = capfd.readouterr()
    assert "holds 2 DICOM series" in printed.out + printed.err and "1.2.3.4.1" in printed.out + printed.err


def test_nan_and_infinite_voxels_are_said_and_kept_with_the_volume(clean_scene, extension, tmp_path):
    data = np.linspace(0, 1, 4**3, dtype=np.float32).reshape(4, 4, 4)
    data[0, 0, 0], data[1, 2, 3], data[3, 3, 3] = np.inf, np.nan, np.nan
    path = tmp_path / "holes.npy"
    np.save(path, data)
    assert bpy.ops.voxel_optics.import_volume(filepath=str(path)) == {"FINISHED"}
    warnings = json.loads(bpy.context.active_object.data.voxel_optics.import_warnings_json)
    assert warnings[0].startswith("2 voxels are NaN: treated as empty") and warnings[1].startswith("1 voxel is +inf")


def test_a_second_volume_is_placed_where_its_file_says_and_the_overlap_is_said(clean_scene, extension, tmp_path):
    data = np.linspace(0, 1, 8**3, dtype=np.float32).reshape(8, 8, 8)
    first, second = tmp_path / "first.npy", tmp_path / "second.npy"
    np.save(first, data)
    np.save(second, data[::-1].copy())
    assert bpy.ops.voxel_optics.import_volume(filepath=str(first)) == {"FINISHED"}
    a = bpy.context.active_object
    volume_object = importlib.import_module(extension + ".adapter.volume_object")
    assert volume_object.overlapping_volumes(bpy.context.scene, a) == []
    assert bpy.ops.voxel_optics.import_volume(filepath=str(second)) == {"FINISHED"}
    b = bpy.context.active_object
    assert tuple(a.matrix_world.translation) == tuple(b.matrix_world.translation)  # where the files say: together
    assert volume_object.overlapping_volumes(bpy.context.scene, b) == [a]
    b.location.x += 2 * (volume_object.world_box(a)[1][0] - volume_object.world_box(a)[0][0])
    bpy.context.view_layer.update()
    assert volume_object.overlapping_volumes(bpy.context.scene, b) == []
