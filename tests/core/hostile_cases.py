"""The kinds of bad input the README's table lists, each as (label, a function of a temporary folder that makes the
input and returns the call that must refuse it or warn, a fragment of the message). tests/core/test_hostile_input.py
checks every row against the code and the README; `python tests/core/hostile_cases.py` prints the table's rows
with the messages the code gives now."""

import gzip
import json
import os
import struct

import numpy as np

NRRD_HEADER = b"NRRD0004\ntype: short\ndimension: 3\nsizes: 9 9 9\nendian: little\nencoding: raw\n\n"
NRRD_GZIP_HEADER = b"NRRD0004\ntype: float\ndimension: 3\nsizes: 30000 30000 30000\nendian: little\nencoding: gzip\n\n"
SPEC = {"format": "voxel_optics.RenderSpec/1", "input": {"path": "sample:HEAD_PHANTOM"}, "output": {"path": "a.png"}}


def _io():
    from voxel_optics.core import io

    return io


def _ome_zarr(folder, unit="micrometer", level_path="0", chunk=None):
    """A one-level NGFF 0.5 image of 4³ uint8 voxels in one gzip chunk (written by hand: no zarr-python)."""
    root = os.path.join(folder, "image.ome.zarr")
    os.makedirs(os.path.join(root, "0", "c", "0", "0"), exist_ok=True)
    axes = [{"name": a, "type": "space", "unit": unit} for a in "zyx"]
    datasets = [{"path": level_path, "coordinateTransformations": [{"type": "scale", "scale": [1.0, 1.0, 1.0]}]}]
    group = {
        "zarr_format": 3,
        "node_type": "group",
        "attributes": {"ome": {"version": "0.5", "multiscales": [{"axes": axes, "datasets": datasets}]}},
    }
    array = {
        "zarr_format": 3,
        "node_type": "array",
        "shape": [4, 4, 4],
        "data_type": "uint8",
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [4, 4, 4]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": 0,
        "codecs": [
            {"name": "bytes", "configuration": {"endian": "little"}},
            {"name": "gzip", "configuration": {"level": 1}},
        ],
    }
    for path, meta in ((os.path.join(root, "zarr.json"), group), (os.path.join(root, "0", "zarr.json"), array)):
        with open(path, "w") as handle:
            json.dump(meta, handle)
    with open(os.path.join(root, "0", "c", "0", "0", "0"), "wb") as handle:
        handle.write(gzip.compress(bytes(range(64))) if chunk is None else chunk)
    return root


def _read(path, **options):
    return lambda: _io().read(path, **options)


def _warns(path, **options):
    """The call gives a Volume whose warnings are the message (a warning, not a refusal)."""
    return lambda: "; ".join(_io().read(path, **options).metadata["warnings"])


def _file(folder, name, content):
    path = os.path.join(folder, name)
    with open(path, "wb") as handle:
        handle.write(content)
    return path


def _npy_claiming(folder, shape):
    header = f"{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple(shape)}, }}".ljust(117) + "\n"
    return _file(folder, "bomb.npy", b"\x93NUMPY\x01\x00" + bytes([len(header), 0]) + header.encode() + bytes(200))


def _npy(folder, name, array, **save):
    path = os.path.join(folder, name)
    np.save(path, array, **save)
    return path


def _nifti(folder, name, shape=None, compress=False, pixdim_zero=False):
    import nibabel

    image = nibabel.Nifti1Image(np.arange(64, dtype=np.int16).reshape(4, 4, 4), None if pixdim_zero else np.eye(4))
    plain = os.path.join(folder, "plain.nii")
    nibabel.save(image, plain)
    raw = bytearray(open(plain, "rb").read())
    if shape:
        raw[42:48] = struct.pack("<hhh", *shape)
    if pixdim_zero:
        raw[80:84] = struct.pack("<f", 0.0)
    return _file(folder, name, gzip.compress(bytes(raw)) if compress else bytes(raw))


def _mrc(folder, name, change):
    import mrcfile

    path = os.path.join(folder, name)
    with mrcfile.new(path, overwrite=True) as mrc:
        mrc.set_data(np.zeros((4, 4, 4), np.float32))
    raw = bytearray(open(path, "rb").read())
    change(raw)
    return _file(folder, name, bytes(raw))


def _tiff_cycle(folder):
    import tifffile

    path = os.path.join(folder, "cycle.tif")
    tifffile.imwrite(path, np.zeros((2, 4, 4), np.uint8))
    raw = bytearray(open(path, "rb").read())
    (first,) = struct.unpack_from("<I", raw, 4)
    (tags,) = struct.unpack_from("<H", raw, first)
    struct.pack_into("<I", raw, first + 2 + 12 * tags, first)  # the first page's next page is itself
    return _file(folder, "cycle.tif", bytes(raw))


def _tiff_tags(folder):
    import tifffile

    path = os.path.join(folder, "huge.tif")
    tifffile.imwrite(path, np.zeros((4, 4), np.uint8))
    raw = bytearray(open(path, "rb").read())
    (first,) = struct.unpack_from("<I", raw, 4)
    (tags,) = struct.unpack_from("<H", raw, first)
    for n in range(tags):
        at = first + 2 + 12 * n
        tag, kind = struct.unpack_from("<HH", raw, at)
        if tag in (256, 257):  # ImageWidth, ImageLength
            struct.pack_into("<HHII", raw, at, tag, 4, 1, 1_000_000)
    return _file(folder, "huge.tif", bytes(raw))


def _vdb_tiles(folder):
    from voxel_optics.core import vdbfile

    grid = vdbfile.FloatGrid(0.0)
    grid.name = "density"
    accessor = grid.getAccessor()
    accessor.setValueOn((0, 0, 0), 1.0)
    accessor.setValueOn((200_000, 200_000, 200_000), 1.0)
    path = os.path.join(folder, "far.vdb")
    vdbfile.write(path, [grid])
    return path


def _dicom_junk(folder):
    junk = os.path.join(folder, "junk series")
    os.makedirs(junk)
    for n in range(3):
        _file(junk, f"slice{n}.dcm", b"DICM" * 50)
    return junk


def _dicom_series(folder, patch=None, **change):
    """Three 4×4 CT slices written by pydicom, with the attributes in change set on each and the bytes of patch
    (old, new) replaced in each file (damaged headers that pydicom would not write)."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    where, series = os.path.join(folder, "series"), generate_uid()
    os.makedirs(where)
    for k in range(3):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID = CTImageStorage, generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.Modality, ds.SeriesInstanceUID = "CT", series
        ds.Rows, ds.Columns, ds.PixelSpacing = 4, 4, [0.5, 0.5]
        ds.ImagePositionPatient, ds.ImageOrientationPatient = [0, 0, k], [1, 0, 0, 0, 1, 0]
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.RescaleSlope, ds.RescaleIntercept = 1, -1024
        for name, value in change.items():
            setattr(ds, name, value)
        ds.PixelData = np.full((4, 4), k, dtype="<i2").tobytes()
        path = os.path.join(where, f"slice{k}.dcm")
        ds.save_as(path, enforce_file_format=True)
        if patch:
            with open(path, "rb") as handle:
                raw = handle.read()
            with open(path, "wb") as handle:
                handle.write(raw.replace(*patch))
    return where


def _spec(folder, change, raw=None):
    path = os.path.join(folder, "spec.json")
    with open(path, "w") as handle:
        handle.write(raw if raw is not None else json.dumps({**SPEC, **change}))
    from voxel_optics.core import spec

    return lambda: spec.RenderSpec.load(path).check_files()


def _transfer(folder, name, content, loader):
    path = _file(folder, name, content)
    from voxel_optics.core import transfer_import

    return lambda: getattr(transfer_import, loader)(path)


def _raw(folder):
    return _read(_file(folder, "short.raw", bytes(100)), raw_shape=(10, 10, 10), raw_dtype="uint8")


def _limit(folder):
    os.environ["VOXEL_OPTICS_MAX_VOLUME_BYTES"] = "lots"
    path = _npy(folder, "v.npy", np.zeros((4, 4, 4), np.float32))

    def call():
        try:
            return _io().read(path)
        finally:
            del os.environ["VOXEL_OPTICS_MAX_VOLUME_BYTES"]

    return call


def _inf(folder):
    data = np.ones((4, 4, 4), np.float32)
    data[0, 0, 0] = np.inf
    return _warns(_npy(folder, "one inf.npy", data))


CASES = [
    ("a file that does not exist", lambda d: _read(os.path.join(d, "absent.nii")), "no such file"),
    ("an empty file", lambda d: _read(_file(d, "empty.nii", b"")), "an empty file (0 bytes)"),
    ("a broken link", lambda d: _read(_link(d)), "a broken link"),
    ("a format nobody reads", lambda d: _read(_file(d, "notes.xyz", b"hello" * 20)), "expected a volume format"),
    ("a file with another format's name", lambda d: _read(_file(d, "x.nii", b"not NIfTI" * 60)), "NIfTI header"),
    ("a truncated NIfTI", lambda d: _read(_file(d, "cut.nii", open(_nifti(d, "a.nii"), "rb").read()[:400])), "NIfTI"),
    ("a NIfTI header claiming 30000³ voxels", lambda d: _read(_nifti(d, "big.nii", (30000,) * 3)), "49.1 TiB"),
    (
        "a .nii.gz claiming more than the memory limit",
        lambda d: _read(_nifti(d, "big.nii.gz", (30000,) * 3, compress=True)),
        "$VOXEL_OPTICS_MAX_VOLUME_BYTES",
    ),
    ("a .npy header claiming 335 GiB", lambda d: _read(_npy_claiming(d, (99999, 99999, 9))), "335.3 GiB"),
    (
        "a pickled .npy",
        lambda d: _read(_npy(d, "p.npy", np.array([[[{"a": 1}]]], dtype=object), allow_pickle=True)),
        "without pickled objects",
    ),
    ("a 2D image", lambda d: _read(_npy(d, "flat.npy", np.zeros((8, 8)))), "a 3D volume"),
    ("complex voxels", lambda d: _read(_npy(d, "c.npy", np.zeros((4, 4, 4), np.complex64))), "real-valued voxels"),
    ("an axis of length 0", lambda d: _read(_npy(d, "z.npy", np.zeros((0, 4, 4)))), "at least one voxel on each"),
    (
        "a .npz with two volumes",
        lambda d: _read(_npz(d)),
        "one 3D array, or array_name to pick one",
    ),
    ("only NaN voxels", lambda d: _read(_npy(d, "nan.npy", np.full((4, 4, 4), np.nan))), "at least one finite"),
    ("an infinite voxel (a warning)", _inf, "1 voxel is +inf: treated as empty"),
    ("a spacing of 0 (a warning)", lambda d: _warns(_nifti(d, "z.nii", pixdim_zero=True)), "is 0: 1 mm used"),
    ("raw data shorter than its shape", _raw, "short.raw"),
    (
        "an NRRD with less data than its sizes",
        lambda d: _read(_file(d, "s.nrrd", NRRD_HEADER)),
        "Size of the data does not equal",
    ),
    (
        "a gzip NRRD claiming more than the memory limit",
        lambda d: _read(_file(d, "g.nrrd", NRRD_GZIP_HEADER + gzip.compress(bytes(100)))),
        "as claimed by the NRRD header's sizes",
    ),
    (
        "an MRC with negative dimensions",
        lambda d: _read(_mrc(d, "neg.mrc", lambda raw: struct.pack_into("<i", raw, 0, -4))),
        "expected positive NC, NR, NS",
    ),
    (
        "an MRC extended header past the file's end",
        lambda d: _read(_mrc(d, "ext.mrc", lambda raw: struct.pack_into("<i", raw, 92, 1 << 30))),
        "extended header (NSYMBT) within the file",
    ),
    ("a TIFF whose pages loop", lambda d: _read(_tiff_cycle(d)), "a chain of TIFF pages that ends"),
    ("TIFF tags claiming a 10¹² pixel page", lambda d: _read(_tiff_tags(d)), "the TIFF's tags"),
    (
        "an OpenDX file with fewer values than its counts",
        lambda d: _read(
            _file(
                d,
                "c.dx",
                b"object 1 class gridpositions counts 3 3 3\norigin 0 0 0\n"
                b"delta 1 0 0\ndelta 0 1 0\ndelta 0 0 1\n"
                b"object 3 class array type double rank 0 items 27 data follows\n1 2 3\n",
            )
        ),
        "27",
    ),
    ("a folder of files that are not DICOM", lambda d: _read(_dicom_junk(d)), "DICOM"),
    (
        "a DICOM series whose NumberOfFrames holds two numbers",
        lambda d: _read(_dicom_series(d, NumberOfFrames=[2, 3])),
        "expected one NumberOfFrames value, found 2 values",
    ),
    (
        "a DICOM series whose RescaleSlope is not a number",
        lambda d: _read(_dicom_series(d, (b"1.25", b"stee"), RescaleSlope="1.25")),
        "expected a numeric RescaleSlope",
    ),
    ("an OME-Zarr in furlongs", lambda d: _read(_ome_zarr(d, unit="furlong")), "expected a length unit among"),
    (
        "an OME-Zarr whose level is missing",
        lambda d: _read(_ome_zarr(d, level_path="gone")),
        "expected a Zarr node (zarr.json, or .zarray / .zgroup), found none",
    ),
    (
        "an OME-Zarr chunk that does not decode",
        lambda d: _read(_ome_zarr(d, chunk=b"not gzip")),
        "values, found one that does not decode",
    ),
    ("a corrupt .vdb", lambda d: _read(_file(d, "bad.vdb", b" BDV" + bytes(60))), "OpenVDB"),
    ("a .vdb whose voxels span 200 000³", lambda d: _read(_vdb_tiles(d)), "active box"),
    ("a reader option it does not take", lambda d: _read(_nifti(d, "a.nii"), array_name="v"), "takes no option"),
    ("a memory limit that is not a number", _limit, "expected a number of bytes, found 'lots'"),
    ("a spec that is not JSON", lambda d: _spec(d, {}, raw='{"format": '), "JSON"),
    ("a spec field nobody knows", lambda d: _spec(d, {"modee": "XRAY"}), "modee"),
    ("a preset that does not exist", lambda d: _spec(d, {"transfer_function": {"preset": "ct_bones"}}), "ct_bones"),
    ("a spec whose volume is missing", lambda d: _spec(d, {"input": {"path": "gone.nii"}}), "does not exist"),
    (
        "a 3D Slicer preset file that is not XML",
        lambda d: _transfer(d, "p.xml", b"<VolumeProperty", "load_slicer_presets"),
        "not valid XML",
    ),
    (
        "a Slicer preset in an encoding Python lacks",
        lambda d: _transfer(d, "e.xml", b'<?xml version="1.0" encoding="utf-9"?><a/>', "load_slicer_presets"),
        "not valid XML",
    ),
    (
        "a ParaView colour map that is not JSON",
        lambda d: _transfer(d, "c.json", b"[{", "load_paraview_colormaps"),
        "not valid JSON",
    ),
    (
        "a ParaView colour map whose NaN colour is not a colour",
        lambda d: _transfer(
            d, "n.json", b'[{"Name": "m", "RGBPoints": [0, 0, 0, 0], "NanColor": true}]', "load_paraview_colormaps"
        ),
        "NanColor must be 3 numbers",
    ),
    ("a LUT of the wrong size", lambda d: _transfer(d, "x.lut", bytes(100), "load_lut"), "x.lut"),
    (
        "a label colour table with a line that is not a label",
        lambda d: _labels(d, "colours.ctbl", b"1 liver 300 0 0 255\n"),
        "expected R in 0–255, found 300",
    ),
    (
        "a label map that is not whole numbers",
        lambda d: _label_volume(d),
        "a label map holds whole numbers, found fractions",
    ),
    (
        "a time series whose frames differ in shape",
        lambda d: _read(_frames(d, differ=True)),
        "expected frame 2 of the series with the shape of vol_0.npz ((4, 4, 4)), found (4, 4, 5)",
    ),
    (
        "a time series pattern that matches one file",
        lambda d: _read(_one_frame(d)),
        "expected a pattern matching two or more files, one per frame, found 1 matching file(s)",
    ),
    (
        "a time series selected in part",
        lambda d: _part_of_series(d),
        "expected the selected files to be every file the pattern matches",
    ),
    (
        "a TIFF with both channels and frames",
        lambda d: _read(_hyperstack(d, "TZCYX", (3, 4, 2, 5, 6))),
        "expected channels or frames, not both",
    ),
    (
        "a TIFF with more channels than one volume holds",
        lambda d: _read(_hyperstack(d, "ZCYX", (4, 9, 5, 6))),
        "expected at most 8 channels (or pass channel=N), found 9 channels",
    ),
]


def _hyperstack(folder, axes, shape):
    import tifffile

    path = os.path.join(folder, "stack.tif")
    tifffile.imwrite(path, np.zeros(shape, np.uint8), imagej=True, metadata={"axes": axes})
    return path


def _frames(folder, differ=False):
    for t, shape in enumerate(((4, 4, 4), (4, 4, 5) if differ else (4, 4, 4), (4, 4, 4))):
        np.savez(os.path.join(folder, f"vol_{t}.npz"), volume=np.zeros(shape, np.float32))
    return os.path.join(folder, "vol_*.npz")


def _one_frame(folder):
    np.savez(os.path.join(folder, "one_0.npz"), volume=np.zeros((4, 4, 4), np.float32))
    return os.path.join(folder, "one_*.npz")


def _part_of_series(folder):
    _frames(folder)
    from voxel_optics.core.io import series

    return lambda: series.pattern_of([os.path.join(folder, f"vol_{t}.npz") for t in (0, 1)])


def _labels(folder, name, content):
    path = _file(folder, name, content)
    from voxel_optics.core import labels

    return lambda: labels.read_table(path)


def _label_volume(folder):
    import numpy as np

    from voxel_optics.core import labels
    from voxel_optics.core.volume import Volume

    return lambda: labels.as_label_map(Volume(np.array([[[0.0, 1.5]]]), np.eye(4), "f", "", "", {}), "LABELS")


def _link(folder):
    path = os.path.join(folder, "link.nii")
    os.symlink(os.path.join(folder, "nowhere.nii"), path)
    return path


def _npz(folder):
    path = os.path.join(folder, "two.npz")
    np.savez(path, a=np.zeros((4, 4, 4)), b=np.ones((4, 4, 4)))
    return path


def message(case, folder):
    """What the code says for one case: the refusal's message, or the warnings of a Volume read with them."""
    label, build, _ = case
    call = build(folder)
    try:
        result = call()
    except (ValueError, TypeError) as error:
        return str(error)
    if isinstance(result, str):
        return result
    raise AssertionError(f"{label}: nothing was refused or said")


if __name__ == "__main__":  # the README table's rows, with today's messages
    import sys
    import tempfile

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tools"))
    import source_package

    source_package.install()
    for case in CASES:
        with tempfile.TemporaryDirectory() as folder:
            text = message(case, folder).replace(folder + "/", "").replace("|", "\\|").replace("\n", " ")
        print(f"| {case[0]} | {text} |")
