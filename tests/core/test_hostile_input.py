"""Files that lie, and values that are not numbers: every reader checks the size a header claims before it makes an
array (against the file, or a stated memory limit for compressed data), no MemoryError leaves core.io.read, NaN and
infinite voxels are counted and said, a volume with no finite value is refused, a zero spacing becomes 1 mm with a
warning."""

import gzip
import os
import struct
import time

import hostile_cases
import nibabel
import numpy as np
import pytest

from voxel_optics.core import io as core_io
from voxel_optics.core.io import _common
from voxel_optics.core.io._common import MAX_BYTES_VARIABLE, VolumeReadError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def npy_claiming(path, shape, dtype="<f4", payload=200):
    header = f"{{'descr': '{dtype}', 'fortran_order': False, 'shape': {tuple(shape)}, }}".ljust(117) + "\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + bytes(payload))
    return path


def nifti_claiming(path, shape, compress=False):
    nibabel.save(nibabel.Nifti1Image(np.zeros((4, 4, 4), np.int16), np.eye(4)), str(path.with_suffix(".tmp.nii")))
    raw = bytearray(path.with_suffix(".tmp.nii").read_bytes())
    raw[42:48] = struct.pack("<hhh", *shape)  # dim[1..3]
    path.write_bytes(gzip.compress(bytes(raw)) if compress else bytes(raw))
    return path


def test_an_npy_header_claiming_more_than_the_file_is_refused_before_allocating(tmp_path):
    path = npy_claiming(tmp_path / "bomb.npy", (99999, 99999, 9))
    started = time.perf_counter()
    with pytest.raises(
        VolumeReadError, match=r"335\.3 GiB of voxels after the header, as claimed by the \.npy header.*found 200 bytes"
    ):
        core_io.read(path)
    assert time.perf_counter() - started < 1.0


def test_an_npz_member_claiming_more_than_it_inflates_to_is_refused(tmp_path):
    import zipfile

    member = npy_claiming(tmp_path / "v.npy", (4000, 4000, 4000))
    with zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as archive:
        archive.write(member, "v.npy")
    with pytest.raises(VolumeReadError, match=r"claimed by the header of 'v' \(shape \(4000, 4000, 4000\)\)"):
        core_io.read(tmp_path / "bomb.npz")


def test_a_nifti_header_claiming_30000_cubed_is_refused_before_allocating(tmp_path):
    with pytest.raises(VolumeReadError, match=r"49\.1 TiB of voxels after the header, as claimed by the NIfTI header"):
        core_io.read(nifti_claiming(tmp_path / "big.nii", (30000, 30000, 30000)))
    with pytest.raises(
        VolumeReadError, match=rf"at most .*\${MAX_BYTES_VARIABLE}.*49\.1 TiB, as claimed by the NIfTI header"
    ):
        core_io.read(nifti_claiming(tmp_path / "big.nii.gz", (30000, 30000, 30000), compress=True))


def test_the_memory_limit_is_set_by_its_variable_and_named_in_the_refusal(tmp_path, monkeypatch):
    small, large = tmp_path / "small.npy", tmp_path / "large.npy"
    np.save(small, np.zeros((4, 4, 4), np.float64))  # 512 bytes
    np.save(large, np.zeros((8, 8, 8), np.float32))  # 2048 bytes
    monkeypatch.setenv(MAX_BYTES_VARIABLE, "1000")
    assert core_io.read(small).shape == (4, 4, 4)
    with pytest.raises(VolumeReadError, match=rf"at most 1000 bytes \(\${MAX_BYTES_VARIABLE}.*2\.0 KiB"):
        core_io.read(large)
    monkeypatch.delenv(MAX_BYTES_VARIABLE)
    assert 2**30 < _common.max_volume_bytes()  # 80 % of this machine's memory


def test_a_memory_error_inside_a_reader_becomes_a_message(tmp_path, monkeypatch):
    path = tmp_path / "v.npy"
    np.save(path, np.zeros((4, 4, 4), np.float32))

    def out_of_memory(*args, **kwargs):
        raise MemoryError("Unable to allocate 12.0 GiB for an array")

    monkeypatch.setattr(np, "load", out_of_memory)
    with pytest.raises(VolumeReadError, match="expected a volume that fits in memory.*found Unable to allocate"):
        core_io.read(path)


@pytest.mark.parametrize("fill", [np.nan, np.inf, -np.inf])
def test_a_volume_with_no_finite_value_is_refused(tmp_path, fill):
    path = tmp_path / "v.npy"
    np.save(path, np.full((4, 4, 4), fill, np.float32))
    with pytest.raises(VolumeReadError, match="expected at least one finite voxel value, found all 64 voxels"):
        core_io.read(path)


def test_nan_and_infinite_voxels_are_counted_and_said(tmp_path):
    data = np.linspace(0, 1, 1000, dtype=np.float32).reshape(10, 10, 10)
    data[0, 0, 0], data[5, 5, 5], data[9, 9, 9], data[1, 2, 3] = np.inf, -np.inf, np.nan, np.nan
    np.save(tmp_path / "v.npy", data)
    volume = core_io.read(tmp_path / "v.npy")
    assert volume.metadata["non_finite"] == {"NaN": 2, "+inf": 1, "-inf": 1}
    assert volume.metadata["warnings"] == [
        "2 voxels are NaN: treated as empty (the grid's background, outside the value range and every transfer "
        "function)",
        "1 voxel is +inf: treated as empty (the grid's background, outside the value range and every transfer "
        "function)",
        "1 voxel is -inf: treated as empty (the grid's background, outside the value range and every transfer "
        "function)",
    ]
    low, high = volume.metadata["value_range"]
    assert 0 < low < 0.01 and 0.99 < high < 1  # the finite values' range, the corners' ±inf left out


def test_a_nifti_with_zero_pixdim_gets_1_mm_and_says_so(tmp_path):
    image = nibabel.Nifti1Image(np.arange(64, dtype=np.float32).reshape(4, 4, 4), None)
    nibabel.save(image, str(tmp_path / "z.nii"))
    raw = bytearray((tmp_path / "z.nii").read_bytes())
    raw[80:84] = struct.pack("<f", 0.0)  # pixdim[1], no sform or qform to override it
    (tmp_path / "z.nii").write_bytes(bytes(raw))
    volume = core_io.read(tmp_path / "z.nii")
    assert list(volume.spacing) == [1.0, 1.0, 1.0]
    assert "the header's pixdim along i is 0: 1 mm used" in volume.metadata["warnings"]


def test_an_affine_with_a_zero_column_gets_1_mm_along_that_axis(tmp_path):
    affine = np.diag([0.5, 0.0, 2.0, 1.0])
    np.savez(tmp_path / "v.npz", volume=np.ones((4, 4, 4), np.float32), affine=affine)
    volume = core_io.read(tmp_path / "v.npz")
    assert list(volume.spacing) == [0.5, 1.0, 2.0]
    assert volume.metadata["warnings"] == ["the file gives spacing 0.0 mm along j: 1 mm used"]


# -- the README's table of bad input: every row against the code ----------------------------------------------


@pytest.mark.parametrize("case", hostile_cases.CASES, ids=[case[0] for case in hostile_cases.CASES])
def test_every_kind_of_bad_input_in_the_readme_is_refused_or_said(case, tmp_path, readme_rows):
    label, _, fragment = case
    text = hostile_cases.message(case, str(tmp_path))
    assert fragment in text, text
    assert label in readme_rows, f"the README's table has no row for {label!r}"
    assert fragment.replace("|", "\\|") in readme_rows[label], f"the README's row for {label!r} is out of date"


def test_the_readme_table_has_no_row_without_a_case(readme_rows):
    assert sorted(readme_rows) == sorted(case[0] for case in hostile_cases.CASES)
    assert len(readme_rows) >= 30


@pytest.fixture(scope="module")
def readme_rows():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    table = text.split("<!-- bad input table -->")[1].strip()
    rows = {}
    for line in table.splitlines()[2:]:  # after the header and its |---| line
        if not line.startswith("| "):
            break
        label, message = line[2:-2].split(" | ", 1)
        rows[label] = message
    return rows
