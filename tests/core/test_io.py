"""core.io: every format read from a real file, checked against its README facts and an independent parse."""

import gzip
import json
import os
import struct
import tracemalloc
import zlib

import numpy as np
import pytest

from voxel_optics.core import io
from voxel_optics.core.io import VolumeReadError
from voxel_optics.core.io._common import crop_and_downsample
from voxel_optics.core.volume import Volume

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VOLUMES = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes")
MM_PER_ANGSTROM = 1e-7


def shared(name):
    path = os.path.join(VOLUMES, name)
    if not os.path.exists(path):
        pytest.skip(f"shared data {name} is not here")
    return path


@pytest.fixture
def odd_dir(tmp_path):
    """A folder whose name has spaces and non-ASCII characters."""
    folder = tmp_path / "Daten mit Lücken – 体积"
    folder.mkdir()
    return folder


def voxel_world(volume, ijk):
    return (volume.affine @ np.array([*ijk, 1.0]))[:3]


def assert_extent(volume, extent_mm):
    """Physical size n·spacing within one voxel of the README's."""
    assert np.all(np.abs(volume.extent_mm() - np.asarray(extent_mm)) <= volume.spacing + 1e-12)


def assert_jsonable(volume):
    json.dumps(volume.metadata)


# ---------------------------------------------------------------- shared real files


@pytest.fixture(scope="module")
def mri():
    return io.read(shared("mri_head_colin27.nii.gz"))


@pytest.fixture(scope="module")
def ct():
    return io.read(shared("ct_chest_lung1.nrrd"))


@pytest.fixture(scope="module")
def nuclei():
    return io.read(shared("microscopy_nuclei.tif"))


@pytest.fixture(scope="module")
def potential():
    return io.read(shared("protein_potential_mache.dx.gz"))


@pytest.fixture(scope="module")
def density():
    return io.read(shared("xray_density_1jzv.ccp4"))


def test_every_shared_volume_is_detected():
    expected = {
        "mri_head_colin27.nii.gz": "nifti",
        "ct_chest_lung1.nrrd": "nrrd",
        "microscopy_nuclei.tif": "tiff",
        "microscopy_nuclei_labels.tif": "tiff",
        "protein_potential_mache.dx.gz": "opendx",
        "xray_density_1jzv.ccp4": "mrc",
    }
    assert sorted(os.listdir(VOLUMES)) == sorted(expected)
    for name, fmt in expected.items():
        assert io.detect(shared(name)) == fmt


def test_nifti_mri_matches_readme_and_raw_bytes(mri):
    assert mri.shape == (181, 217, 181) and mri.data.dtype == np.uint8
    np.testing.assert_allclose(mri.spacing, [1, 1, 1])
    assert_extent(mri, [181, 217, 181])
    assert mri.modality == "MR" and mri.metadata["space"] == "RAS"
    raw = gzip.decompress(open(shared("mri_head_colin27.nii.gz"), "rb").read())
    assert raw[344:348] == b"n+1\0"
    vox_offset = int(struct.unpack_from("<f", raw, 108)[0]) or 352
    sform_code = struct.unpack_from("<h", raw, 254)[0]
    srows = np.array(struct.unpack_from("<12f", raw, 280)).reshape(3, 4)
    assert sform_code > 0 and mri.metadata["affine_source"] == "sform"
    np.testing.assert_allclose(mri.affine[:3], srows)
    independent = np.frombuffer(raw, np.uint8, offset=vox_offset, count=181 * 217 * 181).reshape(
        (181, 217, 181), order="F"
    )
    np.testing.assert_array_equal(mri.data, independent)
    assert tuple(mri.metadata["value_range"]) == (float(independent.min()), float(independent.max()))
    np.testing.assert_allclose(voxel_world(mri, (90, 125, 71)), [0, 0, 0])  # MNI origin voxel
    assert_jsonable(mri)


def _nrrd_independent(path):
    content = open(path, "rb").read()
    header, body = content.split(b"\n\n", 1)
    fields = dict(line.split(b": ", 1) for line in header.splitlines()[1:] if b": " in line)
    sizes = [int(n) for n in fields[b"sizes"].split()]
    directions = [[float(v) for v in d.strip(b"()").split(b",")] for d in fields[b"space directions"].split()]
    origin = [float(v) for v in fields[b"space origin"].strip(b"()").split(b",")]
    values = np.frombuffer(gzip.decompress(body), "<i2").reshape(sizes, order="F")
    return fields, np.array(directions), np.array(origin), values


def test_nrrd_ct_matches_readme_and_gzip_parse(ct):
    fields, directions, origin, values = _nrrd_independent(shared("ct_chest_lung1.nrrd"))
    assert fields[b"encoding"] == b"gzip" and fields[b"space"] == b"left-posterior-superior"
    assert ct.shape == (512, 512, 48) and ct.data.dtype == np.int16
    np.testing.assert_allclose(ct.spacing, [0.57, 0.57, 5.0], atol=0.005)
    assert_extent(ct, [512 * 0.5703125, 512 * 0.5703125, 240])
    assert ct.value_range == (-1024.0, 3071.0) and tuple(ct.metadata["value_range"]) == (-1024.0, 3071.0)
    assert (ct.units, ct.modality, ct.metadata["space"]) == ("HU", "CT", "LPS")
    np.testing.assert_allclose(ct.affine[:3, :3], directions.T)
    np.testing.assert_allclose(ct.affine[:3, 3], origin)
    for ijk in [(0, 0, 0), (255, 300, 20), (511, 511, 47), (100, 400, 5)]:
        assert ct.data[ijk] == values[ijk]
    np.testing.assert_array_equal(ct.data[:, :, 24], values[:, :, 24])
    np.testing.assert_allclose(voxel_world(ct, (511, 511, 47)), origin + directions.T @ [511, 511, 47])
    assert_jsonable(ct)


def test_reading_the_ct_holds_at_most_three_copies():
    path = shared("ct_chest_lung1.nrrd")
    tracemalloc.start()
    try:
        volume = io.read(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= 3.2 * volume.data.nbytes, f"peak {peak / 1e6:.1f} MB for a {volume.data.nbytes / 1e6:.1f} MB array"


def _tiff_page_independent(path, page_index):
    """Page `page_index` of a little-endian, deflate-compressed, strip-organised uint16 TIFF, parsed by hand."""
    content = open(path, "rb").read()
    assert content[:4] == b"II*\0"
    offset = struct.unpack_from("<I", content, 4)[0]
    for _ in range(page_index):
        count = struct.unpack_from("<H", content, offset)[0]
        offset = struct.unpack_from("<I", content, offset + 2 + 12 * count)[0]
    count = struct.unpack_from("<H", content, offset)[0]
    tags = {}
    for n in range(count):
        tag, kind, number, value = struct.unpack_from("<HHII", content, offset + 2 + 12 * n)
        size = {3: 2, 4: 4}.get(kind, 1)
        if number * size <= 4:
            values = struct.unpack_from(
                "<" + {3: "H", 4: "I"}.get(kind, "B") * number, content, offset + 2 + 12 * n + 8
            )
        else:
            values = struct.unpack_from("<" + {3: "H", 4: "I"}.get(kind, "B") * number, content, value)
        tags[tag] = values
    assert tags[259] == (8,) and tags[258] == (16,)
    pixels = b"".join(zlib.decompress(content[o : o + c]) for o, c in zip(tags[273], tags[279]))
    return np.frombuffer(pixels, "<u2").reshape(tags[257][0], tags[256][0])


def test_tiff_microscopy_matches_readme_and_strip_parse(nuclei):
    assert nuclei.shape == (256, 256, 60) and nuclei.data.dtype == np.uint16
    assert nuclei.modality == "MICROSCOPY"
    assert nuclei.metadata["spacing_source"].startswith("default")
    np.testing.assert_allclose(nuclei.spacing, [1, 1, 1])
    for k in (0, 31, 59):
        page = _tiff_page_independent(shared("microscopy_nuclei.tif"), k)
        np.testing.assert_array_equal(nuclei.data[:, :, k], page.T)
    assert nuclei.data[10, 200, 31] == _tiff_page_independent(shared("microscopy_nuclei.tif"), 31)[200, 10]
    assert_jsonable(nuclei)


def test_tiff_spacing_option_gives_the_documented_physical_size():
    volume = io.read(shared("microscopy_nuclei.tif"), spacing=(0.26e-3, 0.26e-3, 0.29e-3))
    assert volume.metadata["spacing_source"] == "option"
    assert_extent(volume, [256 * 0.26e-3, 256 * 0.26e-3, 60 * 0.29e-3])


def _dx_independent_values(path, flat_indices):
    text = gzip.decompress(open(path, "rb").read()).decode()
    block = text.split("data follows", 1)[1].split("attribute", 1)[0].split()
    return [float(block[n]) for n in flat_indices], len(block)


def test_opendx_potential_matches_readme_and_text_parse(potential):
    assert potential.shape == (129, 129, 129)
    assert (potential.units, potential.modality) == ("kT/e", "POTENTIAL")
    np.testing.assert_allclose(potential.metadata["voxel_size_angstrom"], [0.78125] * 3)
    np.testing.assert_allclose(potential.spacing, [0.78125 * MM_PER_ANGSTROM] * 3)
    assert_extent(potential, [129 * 0.78 * MM_PER_ANGSTROM] * 3)
    np.testing.assert_allclose(potential.affine[:3, 3], np.array([-51.982, -52.503, -54.1825]) * MM_PER_ANGSTROM)
    low, high = potential.value_range
    assert round(low) == -1272 and round(high) == 1048
    picks = [(0, 0, 0), (64, 64, 64), (128, 0, 5), (3, 100, 128)]
    values, count = _dx_independent_values(
        shared("protein_potential_mache.dx.gz"), [i * 129 * 129 + j * 129 + k for i, j, k in picks]
    )
    assert count == 129**3
    for ijk, value in zip(picks, values):
        assert potential.data[ijk] == pytest.approx(value)
    assert_jsonable(potential)


def test_ccp4_density_matches_readme_and_header_parse(density):
    raw = open(shared("xray_density_1jzv.ccp4"), "rb").read()
    nc, nr, ns, mode = struct.unpack_from("<4i", raw, 0)
    mapc, mapr, maps = struct.unpack_from("<3i", raw, 64)
    nsymbt = struct.unpack_from("<i", raw, 92)[0]
    assert (nc, nr, ns, mode, raw[208:212]) == (96, 76, 70, 2, b"MAP ")
    assert density.shape == (96, 76, 70) and density.data.dtype == np.float32
    assert density.modality == "DENSITY"
    values = np.frombuffer(raw, "<f4", offset=1024 + nsymbt, count=nc * nr * ns).reshape(ns, nr, nc)
    for i, j, k in [(0, 0, 0), (95, 75, 69), (40, 30, 20)]:
        assert density.data[i, j, k] == values[k, j, i]
    # columns run along crystal Y, rows along X (MAPC/MAPR/MAPS = 2, 1, 3)
    assert (mapc, mapr, maps) == (2, 1, 3)
    step = np.array(density.metadata["voxel_size_angstrom"])
    np.testing.assert_allclose(step, [0.5452381, 0.5452381, 0.5603125], rtol=1e-6)  # README: 0.55 Å
    np.testing.assert_allclose(density.affine[:3, 0], [0, 0.5452381 * MM_PER_ANGSTROM, 0], rtol=1e-6)
    np.testing.assert_allclose(density.affine[:3, 1], [0.5452381 * MM_PER_ANGSTROM, 0, 0], rtol=1e-6)
    # the origin GridDataFormats' tests (checked in ChimeraX) give for this very map
    np.testing.assert_allclose(density.affine[:3, 3] / MM_PER_ANGSTROM, [-12.5404758, -2.1809523, 57.151876], rtol=1e-6)
    assert_extent(
        density, [96 * 0.5452381 * MM_PER_ANGSTROM, 76 * 0.5452381 * MM_PER_ANGSTROM, 70 * 0.5603125 * MM_PER_ANGSTROM]
    )
    assert_jsonable(density)


def test_crop_and_downsample_keep_the_volume_in_place(ct):
    path = shared("ct_chest_lung1.nrrd")
    cropped = io.read(path, crop=((100, 300), (50, 251), (10, 30)))
    assert cropped.shape == (200, 201, 20)
    np.testing.assert_array_equal(cropped.data, ct.data[100:300, 50:251, 10:30])
    np.testing.assert_allclose(voxel_world(cropped, (0, 0, 0)), voxel_world(ct, (100, 50, 10)))
    small = io.read(path, crop=((0, 10), None, (0, 5)), downsample=3)
    assert small.shape == (4, 171, 2)
    np.testing.assert_allclose(small.spacing, ct.spacing * 3)
    block = ct.data[0:3, 3:6, 0:3].astype(np.float64).mean()
    assert small.data[0, 1, 0] == np.int16(np.rint(block))
    partial = ct.data[9:10, 0:3, 3:5].astype(np.float64).mean()  # edge blocks average what they have
    assert small.data[3, 0, 1] == np.int16(np.rint(partial))
    np.testing.assert_allclose(voxel_world(small, (0, 0, 0)), voxel_world(ct, (1, 1, 1)))
    assert np.all(np.abs(small.extent_mm() - np.array([10, 512, 5]) * ct.spacing) < small.spacing)
    assert small.metadata["downsample"] == 3 and small.metadata["crop"] == [[0, 10], [0, 512], [0, 5]]


# ---------------------------------------------------------------- NIfTI written here


def test_nifti_4d_and_uncompressed(odd_dir):
    import nibabel

    data = np.arange(4 * 5 * 6 * 3, dtype=np.int16).reshape(4, 5, 6, 3)
    affine = np.array([[-2.0, 0, 0, 10], [0, 2.5, 0, -20], [0, 0, 3, 5], [0, 0, 0, 1]])
    image = nibabel.Nifti1Image(data, affine)
    image.header.set_xyzt_units("mm", "sec")
    image.header["pixdim"][4] = 2.0
    for name in ("series 4d.nii.gz", "séries.nii"):
        nibabel.save(image, str(odd_dir / name))
        volume = io.read(odd_dir / name)
        assert volume.data.shape == (4, 5, 6, 3) and volume.shape == (4, 5, 6)
        np.testing.assert_array_equal(volume.data, data)
        np.testing.assert_allclose(volume.affine, affine)
        assert volume.metadata["frame_count"] == 3 and volume.metadata["frame_interval"] == [2.0, "sec"]
        assert_jsonable(volume)


def test_nifti_vector_axis_and_channels_option_read_channels(tmp_path):
    """NIfTI's 5D vector layout (x, y, z, 1, c) reads as channels; a 4D file stays a time series unless
    channels=True says its 4th axis is channels; more channels than one volume holds are refused."""
    import nibabel

    data = np.arange(4 * 5 * 6 * 2, dtype=np.float32).reshape(4, 5, 6, 1, 2)
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(tmp_path / "vector.nii.gz"))
    volume = io.read(tmp_path / "vector.nii.gz")
    assert volume.data.shape == (4, 5, 6, 2) and volume.channels == ("channel 1", "channel 2")
    np.testing.assert_array_equal(volume.data, data[:, :, :, 0, :])
    assert "frame_count" not in volume.metadata and volume.metadata["channel_count"] == 2

    nibabel.save(nibabel.Nifti1Image(data[:, :, :, 0, :], np.eye(4)), str(tmp_path / "four.nii.gz"))
    assert io.read(tmp_path / "four.nii.gz").is_series
    assert io.read(tmp_path / "four.nii.gz", channels=True).channels == ("channel 1", "channel 2")
    nibabel.save(nibabel.Nifti1Image(np.zeros((4, 5, 6, 9), np.uint8), np.eye(4)), str(tmp_path / "nine.nii.gz"))
    with pytest.raises(io.VolumeReadError, match="at most 8 channels"):
        io.read(tmp_path / "nine.nii.gz", channels=True)
    nibabel.save(nibabel.Nifti1Image(np.zeros((4, 5, 6), np.uint8), np.eye(4)), str(tmp_path / "three.nii.gz"))
    with pytest.raises(io.VolumeReadError, match="4th axis of channels"):
        io.read(tmp_path / "three.nii.gz", channels=True)


def test_nifti_qform_pixdim_and_micron_units(tmp_path):
    import nibabel

    data = np.ones((3, 4, 5), np.float32)
    image = nibabel.Nifti1Image(data, None)
    qform = np.array([[0, 0, 2.0, 1], [0, 3.0, 0, 2], [-4.0, 0, 0, 3], [0, 0, 0, 1]])
    image.set_qform(qform, code=1)
    image.set_sform(None, code=0)
    nibabel.save(image, str(tmp_path / "q.nii"))
    volume = io.read(tmp_path / "q.nii")
    assert volume.metadata["affine_source"] == "qform"
    np.testing.assert_allclose(volume.affine, qform, atol=1e-6)
    image = nibabel.Nifti1Image(data, np.diag([2.0, 2.0, 2.0, 1.0]))
    image.header.set_xyzt_units("micron")
    nibabel.save(image, str(tmp_path / "p.nii"))
    content = bytearray((tmp_path / "p.nii").read_bytes())
    content[252:256] = struct.pack("<hh", 0, 0)  # qform_code, sform_code: neither transform is valid
    (tmp_path / "p.nii").write_bytes(bytes(content))
    volume = io.read(tmp_path / "p.nii")
    assert volume.metadata["affine_source"] == "pixdim"
    np.testing.assert_allclose(volume.spacing, [0.002, 0.002, 0.002])


# ---------------------------------------------------------------- DICOM written here


def _dicom_slice(
    path,
    pixels,
    position,
    orientation,
    pixel_spacing,
    series_uid,
    instance,
    intercept=-1024.0,
    slope=1.0,
    description="axial",
):
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = CTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID, ds.SeriesInstanceUID = "1.2.3.4", series_uid
    ds.Modality, ds.SeriesDescription, ds.InstanceNumber = "CT", description, instance
    ds.ImagePositionPatient = [float(v) for v in position]
    ds.ImageOrientationPatient = [float(v) for v in orientation]
    ds.PixelSpacing = [float(v) for v in pixel_spacing]
    ds.Rows, ds.Columns = pixels.shape
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
    ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
    ds.PixelData = pixels.astype("<u2").tobytes()
    ds.save_as(str(path), enforce_file_format=True)


ANGLE = np.radians(20)
ROW_DIR = np.array([np.cos(ANGLE), np.sin(ANGLE), 0.0])
COL_DIR = np.array([0.0, 0.0, -1.0])  # a tilted coronal series
NORMAL = np.cross(ROW_DIR, COL_DIR)


def _dicom_series(
    folder,
    uid,
    count,
    rows=5,
    columns=6,
    spacing=(0.8, 0.6),
    step=2.5,
    seed=0,
    origin=(10, -20, 30),
    slope=1.0,
    intercept=-1024.0,
):
    """Writes `count` slices in shuffled order and file names; returns the stored pixel stacks by position."""
    rng = np.random.default_rng(seed)
    stacks = [rng.integers(0, 4000, size=(rows, columns)) for _ in range(count)]
    for n, k in enumerate(rng.permutation(count)):
        position = np.array(origin) + k * step * NORMAL
        _dicom_slice(
            folder / f"IM{n:04d}",
            stacks[k],
            position,
            np.concatenate([ROW_DIR, COL_DIR]),
            spacing,
            uid,
            instance=count - k,
            description=f"series {uid[-1]}",
            slope=slope,
            intercept=intercept,
        )
    return stacks


def test_dicom_fractional_rescale_gives_float32(tmp_path):
    stacks = _dicom_series(tmp_path, "1.2.3.4.5.7", 3, slope=0.5, intercept=-10.25)
    volume = io.read(tmp_path)
    assert volume.data.dtype == np.float32
    np.testing.assert_allclose(volume.data[:, :, 2], stacks[2].T * 0.5 - 10.25)


def test_dicom_folder_sorted_along_the_normal_in_lps_and_hu(odd_dir):
    stacks = _dicom_series(odd_dir, "1.2.3.4.5.1", 4)
    assert io.detect(odd_dir) == "dicom"
    volume = io.read(odd_dir)
    assert volume.shape == (6, 5, 4) and volume.data.dtype == np.int16
    assert (volume.units, volume.modality, volume.metadata["space"]) == ("HU", "CT", "LPS")
    for k, stack in enumerate(stacks):
        np.testing.assert_array_equal(volume.data[:, :, k], stack.T - 1024)
    # DICOM's own pixel → patient formula: P = IPP + c·Δc·row + r·Δr·col
    for r, c, k in [(0, 0, 0), (4, 5, 3), (2, 1, 2)]:
        expected = np.array([10, -20, 30]) + k * 2.5 * NORMAL + c * 0.6 * ROW_DIR + r * 0.8 * COL_DIR
        np.testing.assert_allclose(voxel_world(volume, (c, r, k)), expected, atol=1e-9)
    np.testing.assert_allclose(volume.spacing, [0.6, 0.8, 2.5])
    assert volume.metadata["series_count"] == 1 and volume.metadata["other_series"] == []
    assert_jsonable(volume)


def test_dicom_single_slice_path_reads_its_series(tmp_path):
    _dicom_series(tmp_path, "1.2.3.4.5.1", 3)
    volume = io.read(tmp_path / "IM0001")
    assert volume.shape == (6, 5, 3)


def test_dicom_several_series_default_to_the_largest(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _dicom_series(tmp_path / "a", "1.2.3.4.5.1", 3)
    _dicom_series(tmp_path / "b", "1.2.3.4.5.2", 5, seed=1)
    (tmp_path / "notes.txt").write_text("not DICOM")
    volume = io.read(tmp_path)
    assert volume.shape[2] == 5 and volume.metadata["series_uid"] == "1.2.3.4.5.2"
    assert volume.metadata["series_count"] == 2
    assert [s["series_uid"] for s in volume.metadata["other_series"]] == ["1.2.3.4.5.1"]
    other = io.read(tmp_path, series_uid="1.2.3.4.5.1")
    assert other.shape[2] == 3
    with pytest.raises(VolumeReadError, match="1.2.3.4.5.9"):
        io.read(tmp_path, series_uid="1.2.3.4.5.9")


def test_dicom_enhanced_multiframe_file(odd_dir):
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    enhanced_ct = "1.2.840.10008.5.1.4.1.1.2.1"
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 3000, size=(3, 4, 5)).astype(np.uint16)
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID = enhanced_ct, generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = enhanced_ct, meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.Modality = "1.2.3", "1.2.3.9", "CT"
    ds.NumberOfFrames, ds.Rows, ds.Columns = 3, 4, 5
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
    shared_group = Dataset()
    shared_group.PixelMeasuresSequence = [Dataset()]
    shared_group.PixelMeasuresSequence[0].PixelSpacing = [0.5, 0.25]
    shared_group.PlaneOrientationSequence = [Dataset()]
    shared_group.PlaneOrientationSequence[0].ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    shared_group.PixelValueTransformationSequence = [Dataset()]
    transform = shared_group.PixelValueTransformationSequence[0]
    transform.RescaleSlope, transform.RescaleIntercept, transform.RescaleType = 1, -1000, "HU"
    ds.SharedFunctionalGroupsSequence = [shared_group]
    per_frame = []
    for z in (6.0, 0.0, 3.0):  # frames stored out of order
        group = Dataset()
        group.PlanePositionSequence = [Dataset()]
        group.PlanePositionSequence[0].ImagePositionPatient = [1.0, 2.0, z]
        per_frame.append(group)
    ds.PerFrameFunctionalGroupsSequence = per_frame
    ds.PixelData = frames.astype("<u2").tobytes()
    ds.save_as(str(odd_dir / "enhanced ct.dcm"), enforce_file_format=True)
    volume = io.read(odd_dir / "enhanced ct.dcm")
    assert volume.shape == (5, 4, 3) and volume.metadata["frame_source"] == "enhanced"
    for k, frame in enumerate((1, 2, 0)):  # sorted by z: 0, 3, 6
        np.testing.assert_array_equal(volume.data[:, :, k], frames[frame].T.astype(np.int32) - 1000)
    np.testing.assert_allclose(volume.affine, [[0.25, 0, 0, 1], [0, 0.5, 0, 2], [0, 0, 3, 0], [0, 0, 0, 1]])
    assert volume.units == "HU"


# ---------------------------------------------------------------- NRRD written here


def test_nrrd_detached_raw_and_gzip(odd_dir):
    data = np.arange(3 * 4 * 5, dtype=">f4").reshape((3, 4, 5), order="F")
    (odd_dir / "dätä.raw").write_bytes(data.tobytes(order="F"))
    (odd_dir / "dätä.raw.gz").write_bytes(gzip.compress(np.asarray(data, "<f4").tobytes(order="F")))
    header = (
        "NRRD0004\ntype: float\ndimension: 3\nspace: right-anterior-superior\nsizes: 3 4 5\n"
        'space directions: (0,2,0) (1.5,0,0) (0,0,-3)\nspace origin: (1,2,3)\nspace units: "cm" "cm" "cm"\n'
    )
    (odd_dir / "raw header.nhdr").write_text(
        header + "endian: big\nencoding: raw\ndata file: dätä.raw\n", encoding="utf-8"
    )
    (odd_dir / "gz header.nhdr").write_text(
        header + "endian: little\nencoding: gzip\ndata file: dätä.raw.gz\n", encoding="utf-8"
    )
    for name in ("raw header.nhdr", "gz header.nhdr"):
        volume = io.read(odd_dir / name)
        np.testing.assert_array_equal(volume.data, data.astype("=f4"))
        assert volume.data.dtype.isnative and volume.metadata["space"] == "RAS"
        np.testing.assert_allclose(volume.affine, [[0, 15, 0, 10], [20, 0, 0, 20], [0, 0, -30, 30], [0, 0, 0, 1]])


def test_nrrd_attached_raw_with_a_list_axis(tmp_path):
    data = np.arange(2 * 3 * 4 * 5, dtype="<u2").reshape((2, 3, 4, 5), order="F")
    header = (
        b"NRRD0004\ntype: ushort\ndimension: 4\nspace: left-posterior-superior\nsizes: 2 3 4 5\n"
        b"kinds: list domain domain domain\nspace directions: none (1,0,0) (0,1,0) (0,0,1)\n"
        b"endian: little\nencoding: raw\n\n"
    )
    (tmp_path / "vectors.nrrd").write_bytes(header + data.tobytes(order="F"))
    volume = io.read(tmp_path / "vectors.nrrd")
    assert volume.data.shape == (3, 4, 5, 2) and volume.metadata["frame_count"] == 2
    np.testing.assert_array_equal(volume.data[..., 1], data[1])


# ---------------------------------------------------------------- TIFF written here


def test_tiff_folder_of_numbered_slices_in_natural_order(odd_dir):
    import tifffile

    slices = [np.full((4, 3), k, dtype=np.uint8) for k in range(12)]
    for k, page in enumerate(slices):
        tifffile.imwrite(str(odd_dir / f"slice_{k + 1}.tif"), page)
    (odd_dir / "readme.txt").write_text("x")
    assert io.detect(odd_dir) == "tiff"
    volume = io.read(odd_dir, spacing=(0.1, 0.1, 0.5))
    assert volume.shape == (3, 4, 12)
    np.testing.assert_array_equal(volume.data[0, 0, :], np.arange(12))
    np.testing.assert_allclose(volume.spacing, [0.1, 0.1, 0.5])


def test_ome_tiff_physical_sizes(odd_dir):
    import tifffile

    stack = np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7)
    tifffile.imwrite(
        str(odd_dir / "cells.ome.tif"),
        stack,
        ome=True,
        metadata={
            "axes": "ZYX",
            "PhysicalSizeX": 0.26,
            "PhysicalSizeY": 0.25,
            "PhysicalSizeZ": 0.29,
            "PhysicalSizeXUnit": "µm",
            "PhysicalSizeYUnit": "µm",
            "PhysicalSizeZUnit": "µm",
        },
    )
    volume = io.read(odd_dir / "cells.ome.tif")
    assert volume.metadata["spacing_source"] == "OME-XML"
    assert volume.shape == (7, 6, 5)
    np.testing.assert_allclose(volume.spacing, [0.26e-3, 0.25e-3, 0.29e-3])
    assert volume.data[6, 5, 4] == stack[4, 5, 6]


def test_multichannel_tiff_reads_every_channel_as_one_volume(tmp_path):
    """An OME-TIFF with a channel axis (ZCYX) reads as one Volume of shape (x, y, z, C), the channels named from
    the OME-XML; an ImageJ hyperstack too; channel=N still reads one channel alone."""
    import tifffile

    stack = np.arange(5 * 2 * 6 * 7, dtype=np.uint16).reshape(5, 2, 6, 7)  # z, c, y, x
    tifffile.imwrite(
        str(tmp_path / "two.ome.tif"), stack, ome=True, metadata={"axes": "ZCYX", "Channel": {"Name": ["DAPI", "GFP"]}}
    )
    volume = io.read(tmp_path / "two.ome.tif")
    assert volume.shape == (7, 6, 5) and volume.data.shape == (7, 6, 5, 2)
    assert volume.channels == ("DAPI", "GFP") and volume.is_multichannel and not volume.is_series
    assert volume.metadata["channel_count"] == 2 and "frame_count" not in volume.metadata
    assert volume.data[6, 5, 4, 1] == stack[4, 1, 5, 6]
    one = io.read(tmp_path / "two.ome.tif", channel=1)
    assert one.data.shape == (7, 6, 5) and not one.channels
    np.testing.assert_array_equal(one.data, volume.data[..., 1])

    tifffile.imwrite(str(tmp_path / "hyper.tif"), stack.astype(np.uint8), imagej=True, metadata={"axes": "ZCYX"})
    hyper = io.read(tmp_path / "hyper.tif")
    assert hyper.data.shape == (7, 6, 5, 2) and hyper.channels == ("channel 1", "channel 2")


@pytest.mark.parametrize(
    "crop, factor", [(((3, 40), (0, 0), (10, 30)), 1), (None, 3), (((5, 44), (2, 31), (7, 64)), 4)]
)
def test_a_tiff_stack_is_cropped_and_downsampled_page_by_page(tmp_path, crop, factor):
    """A stack of one page per slice is read only where the crop keeps it, a block of pages at a time: the same
    values and affine as the whole stack read and then cropped and downsampled, in a fraction of its memory."""
    import tifffile

    stack = np.random.default_rng(3).integers(0, 4000, size=(64, 200, 220), dtype=np.uint16)  # z, y, x
    path = str(tmp_path / "stack.tif")
    tifffile.imwrite(
        path, stack, imagej=True, resolution=(2.0, 2.0), metadata={"axes": "ZYX", "spacing": 1.5, "unit": "um"}
    )
    whole = io.read(path)
    cut = None if crop is None else tuple((lo, hi or n) for (lo, hi), n in zip(crop, whole.shape))
    expected = crop_and_downsample(whole, cut, factor)
    tracemalloc.start()
    try:
        streamed = io.read(path, crop=crop, downsample=factor)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(streamed.data, expected.data)
    np.testing.assert_allclose(streamed.affine, expected.affine, rtol=1e-12)
    assert streamed.metadata["pages_read"] == (64 if crop is None else crop[2][1] - crop[2][0])
    if crop is not None:
        assert peak < 0.5 * stack.nbytes, peak  # (the whole stack read first would take it all, and more)


def test_a_hyperstack_is_read_whole_then_cropped(tmp_path):
    import tifffile

    stack = np.arange(5 * 2 * 6 * 7, dtype=np.uint16).reshape(5, 2, 6, 7)  # z, c, y, x
    tifffile.imwrite(str(tmp_path / "hyper.tif"), stack, imagej=True, metadata={"axes": "ZCYX"})
    volume = io.read(tmp_path / "hyper.tif", crop=((1, 0), (0, 4), (2, 5)))
    assert volume.data.shape == (6, 4, 3, 2) and "pages_read" not in volume.metadata
    np.testing.assert_array_equal(volume.data[..., 1], np.transpose(stack[2:5, 1, 0:4, 1:7], (2, 1, 0)))


def test_multichannel_time_series_tiff_asks_for_one_channel(tmp_path):
    import tifffile

    tifffile.imwrite(
        str(tmp_path / "tc.tif"), np.zeros((3, 4, 2, 5, 6), np.uint8), imagej=True, metadata={"axes": "TZCYX"}
    )
    with pytest.raises(io.VolumeReadError, match="channels or frames, not both"):
        io.read(tmp_path / "tc.tif")
    assert io.read(tmp_path / "tc.tif", channel=0).data.shape == (6, 5, 4, 3)


def test_imagej_tiff_spacing(tmp_path):
    import tifffile

    stack = np.zeros((4, 5, 6), np.uint8)
    tifffile.imwrite(
        str(tmp_path / "ij.tif"),
        stack,
        imagej=True,
        resolution=(1 / 0.5, 1 / 0.5),
        metadata={"spacing": 2.0, "unit": "um", "axes": "ZYX"},
    )
    volume = io.read(tmp_path / "ij.tif")
    assert volume.metadata["spacing_source"] == "ImageJ"
    np.testing.assert_allclose(volume.spacing, [0.5e-3, 0.5e-3, 2e-3])


# ---------------------------------------------------------------- raw, NumPy, MRC, OpenDX written here


def test_raw_big_endian_with_offset(odd_dir):
    data = np.arange(-30, 30, dtype=np.int16).reshape((3, 4, 5), order="F")
    path = odd_dir / "scan bytes.raw"
    path.write_bytes(b"H" * 17 + data.astype(">i2").tobytes(order="F"))
    volume = io.read(
        path, raw_shape=(3, 4, 5), raw_dtype="int16", raw_byte_order="BIG", raw_offset=17, raw_spacing=(0.5, 0.5, 2.0)
    )
    np.testing.assert_array_equal(volume.data, data)
    assert volume.data.dtype == np.int16 and volume.data.dtype.isnative
    np.testing.assert_allclose(volume.spacing, [0.5, 0.5, 2.0])
    assert volume.metadata["format"] == "raw"


def test_numpy_npy_and_npz(odd_dir):
    data = np.random.default_rng(0).random((4, 5, 6)).astype(np.float32)
    np.save(odd_dir / "feld.npy", data)
    volume = io.read(odd_dir / "feld.npy", spacing=(1, 2, 3))
    np.testing.assert_array_equal(volume.data, data)
    np.testing.assert_allclose(volume.spacing, [1, 2, 3])
    affine = np.diag([0.5, 0.5, 0.5, 1.0])
    np.savez(odd_dir / "two.npz", ct=data, mask=(data > 0.5), affine=affine)
    with pytest.raises(VolumeReadError, match="array_name"):
        io.read(odd_dir / "two.npz")
    mask = io.read(odd_dir / "two.npz", array_name="mask")
    assert mask.data.dtype == np.uint8 and mask.metadata["spacing_source"] == "npz 'affine'"
    np.testing.assert_array_equal(mask.data, data > 0.5)
    np.testing.assert_allclose(mask.affine, affine)
    np.savez_compressed(odd_dir / "one.npz", volume=data, spacing=np.array([2.0, 2.0, 4.0]))
    single = io.read(odd_dir / "one.npz")
    np.testing.assert_allclose(single.spacing, [2, 2, 4])


@pytest.mark.parametrize("name", ["map.mrc", "map file.map", "maß.ccp4"])
def test_mrc_axis_order_and_origin(tmp_path, name):
    import mrcfile

    sections = np.arange(4 * 5 * 6, dtype=np.float32).reshape(4, 5, 6)  # (sections, rows, columns)
    with mrcfile.new(str(tmp_path / name)) as mrc:
        mrc.set_data(sections)
        mrc.header.mapc, mrc.header.mapr, mrc.header.maps = 3, 1, 2  # columns along Z, rows along X
        mrc.header.cella = (10.0, 20.0, 30.0)  # Å
        mrc.header.mx, mrc.header.my, mrc.header.mz = 10, 10, 10
        mrc.header.nxstart, mrc.header.nystart, mrc.header.nzstart = 2, 3, 4
    volume = io.read(tmp_path / name)
    assert volume.shape == (6, 5, 4)
    assert volume.data[5, 4, 3] == sections[3, 4, 5]
    step = np.array([1.0, 2.0, 3.0]) * MM_PER_ANGSTROM  # along X, Y, Z
    np.testing.assert_allclose(volume.affine[:3, :3], np.array([[0, step[0], 0], [0, 0, step[1]], [step[2], 0, 0]]))
    # column start 2 along Z, row start 3 along X, section start 4 along Y
    np.testing.assert_allclose(volume.affine[:3, 3], [3 * step[0], 4 * step[1], 2 * step[2]])


def _dx_text(values, origin, deltas):
    nx, ny, nz = values.shape
    lines = [
        "# Comments",
        "# POTENTIAL (kT/e)",
        f"object 1 class gridpositions counts {nx} {ny} {nz}",
        "origin " + " ".join(map(str, origin)),
    ]
    lines += ["delta " + " ".join(map(str, d)) for d in deltas]
    lines += [
        f"object 2 class gridconnections counts {nx} {ny} {nz}",
        f"object 3 class array type double rank 0 items {values.size} data follows",
    ]
    flat = values.ravel(order="C")
    lines += [" ".join(f"{v:e}" for v in flat[n : n + 3]) for n in range(0, flat.size, 3)]
    lines += [
        'attribute "dep" string "positions"',
        'object "regular positions regular connections" class field',
        'component "positions" value 1',
        'component "connections" value 2',
        'component "data" value 3',
    ]
    return "\n".join(lines) + "\n"


def test_opendx_plain_and_gzip(odd_dir):
    values = np.random.default_rng(1).normal(size=(3, 4, 5))
    text = _dx_text(values, (1.0, -2.0, 3.0), [(0.5, 0, 0), (0, 0.25, 0.1), (0, 0, 2.0)])
    (odd_dir / "pot é.dx").write_text(text)
    (odd_dir / "pot é.dx.gz").write_bytes(gzip.compress(text.encode()))
    for name in ("pot é.dx", "pot é.dx.gz"):
        volume = io.read(odd_dir / name)
        np.testing.assert_allclose(volume.data, values, rtol=1e-6)
        np.testing.assert_allclose(volume.affine[:3, 1], np.array([0, 0.25, 0.1]) * MM_PER_ANGSTROM)
        np.testing.assert_allclose(volume.affine[:3, 3], np.array([1.0, -2.0, 3.0]) * MM_PER_ANGSTROM)
        assert volume.units == "kT/e"


# ---------------------------------------------------------------- bad input


def _assert_error(path, *fragments, **options):
    with pytest.raises(VolumeReadError) as caught:
        io.read(path, **options)
    message = str(caught.value)
    assert os.fspath(path) in message and "expected" in message and "found" in message
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_missing_empty_and_broken_link(odd_dir):
    _assert_error(odd_dir / "nowhere.nii", "no such file")
    (odd_dir / "empty.nrrd").write_bytes(b"")
    _assert_error(odd_dir / "empty.nrrd", "empty")
    os.symlink(odd_dir / "gone.nii", odd_dir / "link.nii")
    _assert_error(odd_dir / "link.nii", "broken link")


def test_unreadable_file(tmp_path, monkeypatch):
    path = tmp_path / "locked.nii"
    path.write_bytes(b"x" * 400)
    monkeypatch.setattr(os, "access", lambda *args, **kwargs: False)  # as root, chmod 000 would still read
    _assert_error(path, "without read permission")


def test_folder_with_no_readable_series(tmp_path):
    _assert_error(tmp_path, "no readable series")
    (tmp_path / "a.txt").write_text("hello")
    (tmp_path / "b.jpg").write_bytes(b"\xff\xd8\xff")
    _assert_error(tmp_path, "no readable series")


def test_unknown_format(tmp_path):
    (tmp_path / "thing.xyz").write_bytes(b"hello world" * 10)
    _assert_error(tmp_path / "thing.xyz", "volume format")


@pytest.mark.parametrize(
    "name, fragment",
    [
        ("bad.nii", "NIfTI header"),
        ("bad.nii.gz", "NIfTI header"),
        ("bad.nrrd", "NRRD header"),
        ("bad.tif", "TIFF header"),
        ("bad.npy", "NumPy"),
        ("bad.vdb", "OpenVDB"),
        ("bad.dcm", "DICOM"),
        ("bad.dx", "OpenDX header"),
        ("bad.mrc", "MRC"),
    ],
)
def test_wrong_magic(tmp_path, name, fragment):
    content = b"this is not what the extension promises\n" * 40
    if name.endswith(".gz"):
        content = gzip.compress(content)
    (tmp_path / name).write_bytes(content)
    _assert_error(tmp_path / name, fragment)


def test_truncated_files(tmp_path):
    import nibabel
    import tifffile

    data = np.arange(20 * 20 * 20, dtype=np.int16).reshape(20, 20, 20)
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(tmp_path / "full.nii"))
    content = (tmp_path / "full.nii").read_bytes()
    (tmp_path / "cut.nii").write_bytes(content[: len(content) // 2])
    _assert_error(tmp_path / "cut.nii", "(20, 20, 20)")
    (tmp_path / "cut.nii.gz").write_bytes(gzip.compress(content)[:3000])
    _assert_error(tmp_path / "cut.nii.gz")
    header = b"NRRD0004\ntype: short\ndimension: 3\nsizes: 20 20 20\nendian: little\nencoding: gzip\n\n"
    (tmp_path / "cut.nrrd").write_bytes(header + gzip.compress(data.tobytes())[:2000])
    _assert_error(tmp_path / "cut.nrrd", "gzip data for sizes [20, 20, 20]")
    tifffile.imwrite(str(tmp_path / "full.tif"), data.astype(np.uint16))
    content = (tmp_path / "full.tif").read_bytes()
    (tmp_path / "cut.tif").write_bytes(content[: len(content) // 3])
    _assert_error(tmp_path / "cut.tif")
    np.save(tmp_path / "full.npy", data)
    (tmp_path / "cut.npy").write_bytes((tmp_path / "full.npy").read_bytes()[:1000])
    _assert_error(tmp_path / "cut.npy")
    text = _dx_text(np.zeros((3, 4, 5)), (0, 0, 0), np.eye(3))
    (tmp_path / "cut.dx").write_text(text[: len(text) // 2])
    _assert_error(tmp_path / "cut.dx", "60 values")


def test_truncated_mrc(tmp_path):
    import mrcfile

    with mrcfile.new(str(tmp_path / "full.mrc")) as mrc:
        mrc.set_data(np.zeros((10, 10, 10), np.float32))
    content = (tmp_path / "full.mrc").read_bytes()
    (tmp_path / "cut.mrc").write_bytes(content[: 1024 + 1000])
    _assert_error(tmp_path / "cut.mrc")


def test_header_and_size_mismatch(tmp_path):
    header = b"NRRD0004\ntype: short\ndimension: 3\nsizes: 4 4 4\nendian: little\nencoding: raw\n\n"
    (tmp_path / "short.nrrd").write_bytes(header + b"\0" * 100)
    _assert_error(tmp_path / "short.nrrd", "sizes [4, 4, 4]")
    text = _dx_text(np.zeros((3, 4, 5)), (0, 0, 0), np.eye(3)).replace("items 60", "items 61")
    (tmp_path / "items.dx").write_text(text)
    _assert_error(tmp_path / "items.dx", "items 61")


def test_raw_parameters_that_do_not_fit_the_file(tmp_path):
    path = tmp_path / "v.raw"
    path.write_bytes(b"\0" * 1000)
    message = _assert_error(path, raw_shape=(10, 10, 10), raw_dtype="int16")
    assert "2000 bytes" in message and "1000 bytes" in message
    _assert_error(path, "raw_byte_order", raw_shape=(10, 10, 10), raw_byte_order="MIDDLE")
    _assert_error(path, "raw_shape", raw_shape=(10, 10))
    _assert_error(path, "raw_spacing", raw_shape=(10, 10, 10), raw_spacing=(1, 0, 1))
    _assert_error(path, "raw_shape", raw_dtype="uint8")
    assert io.read(path, raw_shape=(10, 10, 10)).shape == (10, 10, 10)


def test_zero_length_axes(tmp_path):
    np.save(tmp_path / "empty.npy", np.zeros((0, 4, 4), np.float32))
    _assert_error(tmp_path / "empty.npy", "shape (0, 4, 4)")
    header = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 0 4\nencoding: raw\n\n"
    (tmp_path / "empty.nrrd").write_bytes(header)
    _assert_error(tmp_path / "empty.nrrd")


def test_unsupported_dtypes(tmp_path):
    np.save(tmp_path / "complex.npy", np.zeros((3, 3, 3), np.complex64))
    _assert_error(tmp_path / "complex.npy", "complex")
    np.save(tmp_path / "structured.npy", np.zeros((3, 3, 3), dtype=[("a", "<f4"), ("b", "<i2")]))
    _assert_error(tmp_path / "structured.npy", "structured")
    np.save(tmp_path / "objects.npy", np.array([[[None]]], dtype=object), allow_pickle=True)
    _assert_error(tmp_path / "objects.npy", "pickled")
    (tmp_path / "c.raw").write_bytes(b"\0" * 216)
    _assert_error(tmp_path / "c.raw", "complex", raw_shape=(3, 3, 3), raw_dtype="complex64")


def test_2d_images_are_not_volumes(tmp_path):
    import nibabel
    import tifffile

    tifffile.imwrite(str(tmp_path / "page.tif"), np.zeros((8, 9), np.uint8))
    _assert_error(tmp_path / "page.tif", "2D image")
    np.save(tmp_path / "image.npy", np.zeros((8, 9)))
    _assert_error(tmp_path / "image.npy", "2D image")
    nibabel.save(nibabel.Nifti1Image(np.zeros((8, 9, 1), np.uint8), np.eye(4)), str(tmp_path / "slice.nii"))
    _assert_error(tmp_path / "slice.nii", "2D image")
    (tmp_path / "dicom").mkdir()
    _dicom_series(tmp_path / "dicom", "1.2.3.4.5.1", 1)
    _assert_error(tmp_path / "dicom", "single 2D image")


def test_options_a_reader_does_not_take_are_refused():
    with pytest.raises(TypeError, match="series_uid"):
        io.read(shared("mri_head_colin27.nii.gz"), series_uid="1.2")


def test_bad_crop_and_downsample():
    path = shared("xray_density_1jzv.ccp4")
    with pytest.raises(VolumeReadError, match="crop on axis 1"):
        io.read(path, crop=((0, 10), (5, 5), (0, 10)))
    with pytest.raises(VolumeReadError, match="downsample"):
        io.read(path, downsample=1.5)


def test_formats_registry_lists_every_family():
    assert set(io.FORMATS) == {"nifti", "dicom", "nrrd", "tiff", "raw", "numpy", "mrc", "opendx", "vdb", "ome_zarr"}
    for fmt in io.FORMATS.values():
        assert callable(fmt.reader()) and fmt.extensions
    assert issubclass(VolumeReadError, ValueError)
    assert isinstance(Volume(np.zeros((2, 2, 2))), Volume)


# -- a time series of one file per frame (core.io.series) ---------------------------------------------


def _series(folder, count=3, name="vol_{:d}.npz", shape=(4, 5, 6)):
    paths = []
    for t in range(count):
        path = os.path.join(folder, name.format(t))
        np.savez(path, volume=np.full(shape, float(t + 1), np.float32), affine=np.diag([2.0, 2.0, 3.0, 1.0]))
        paths.append(path)
    return paths


def test_a_pattern_reads_its_files_as_the_frames_of_one_4d_volume_in_natural_order(tmp_path):
    _series(tmp_path, count=11)  # vol_0 … vol_10: vol_10 after vol_9, not after vol_1
    volume = io.read(str(tmp_path / "vol_*.npz"))
    assert volume.data.shape == (4, 5, 6, 11) and volume.name == "vol"
    assert [float(volume.data[0, 0, 0, t]) for t in range(11)] == [float(t + 1) for t in range(11)]
    assert np.allclose(volume.spacing, (2.0, 2.0, 3.0)) and len(volume.metadata["series"]) == 11


def test_a_selection_of_files_is_the_series_pattern_only_when_it_is_every_frame(tmp_path):
    paths = _series(tmp_path, name="frame_{:03d}.nii.npz")
    assert io.series.pattern_of(reversed(paths)) == str(tmp_path / "frame_*.nii.npz")
    with pytest.raises(VolumeReadError, match="every file the pattern matches.*3 files match, 2 selected"):
        io.series.pattern_of(paths[:2])


@pytest.mark.parametrize(
    "change, said",
    [
        ("shape", "frame 2 of the series with the shape of vol_0.npz"),
        ("affine", "frame 2 of the series with the affine of vol_0.npz"),
        ("dtype", "frame 2 of the series with the data type of vol_0.npz"),
        ("none", "a pattern matching two or more files"),
    ],
)
def test_a_series_whose_frames_differ_or_that_matches_too_little_is_refused(tmp_path, change, said):
    paths = _series(tmp_path)
    if change == "shape":
        np.savez(paths[1], volume=np.zeros((4, 5, 7), np.float32), affine=np.diag([2.0, 2.0, 3.0, 1.0]))
    elif change == "affine":
        np.savez(paths[1], volume=np.zeros((4, 5, 6), np.float32), affine=np.eye(4))
    elif change == "dtype":
        np.savez(paths[1], volume=np.zeros((4, 5, 6), np.int16), affine=np.diag([2.0, 2.0, 3.0, 1.0]))
    pattern = str(tmp_path / ("nothing_*.npz" if change == "none" else "vol_*.npz"))
    with pytest.raises(VolumeReadError, match=said):
        io.read(pattern)
