"""OME-Zarr: the extension's own Zarr and NGFF reader (core/io/zarr_array.py, core/io/ome_zarr.py) against stores
that zarr-python writes (tools/ome_zarr_writer.py), lazily: one level, only the chunks a region touches."""

import json
import os

import numpy as np
import pytest

zarr = pytest.importorskip("zarr")
numcodecs = pytest.importorskip("numcodecs")

import ome_zarr_writer  # noqa: E402  (tools/, on the path from tests/conftest.py)

from voxel_optics.core import io as core_io  # noqa: E402
from voxel_optics.core.io import ome_zarr  # noqa: E402
from voxel_optics.core.io.zarr_array import ZarrArray, ZarrError  # noqa: E402

RNG = np.random.default_rng(7)
VALUES = RNG.integers(0, 4000, size=(20, 33, 45)).astype(np.uint16)  # z, y, x
REGION = ((3, 17), (5, 30), (10, 44))


def _array(path, zarr_format, **options):
    array = zarr.create_array(
        path, shape=VALUES.shape, dtype=options.pop("dtype", VALUES.dtype), zarr_format=zarr_format, **options
    )
    array[...] = VALUES
    return array


@pytest.mark.parametrize(
    "zarr_format, options",
    [
        (2, {"chunks": (7, 8, 9), "compressors": numcodecs.Blosc(cname="lz4")}),
        (2, {"chunks": (7, 8, 9), "compressors": numcodecs.Zstd(), "order": "F", "dtype": ">u2"}),
        (
            2,
            {
                "chunks": (7, 8, 9),
                "compressors": numcodecs.Zlib(),
                "chunk_key_encoding": {"name": "v2", "separator": "/"},
            },
        ),
        (2, {"chunks": (7, 8, 9), "compressors": numcodecs.LZ4(), "filters": [numcodecs.Delta(dtype="<u2")]}),
        (2, {"chunks": (7, 8, 9), "compressors": None}),
        (3, {"chunks": (7, 8, 9), "compressors": zarr.codecs.GzipCodec()}),
        (
            3,
            {
                "chunks": (7, 8, 9),
                "compressors": zarr.codecs.ZstdCodec(),
                "serializer": zarr.codecs.BytesCodec(endian="big"),
            },
        ),
        (3, {"chunks": (4, 8, 8), "shards": (8, 16, 16), "compressors": zarr.codecs.BloscCodec(cname="zstd")}),
        (3, {"chunks": (7, 8, 9), "compressors": None, "chunk_key_encoding": {"name": "v2", "separator": "."}}),
    ],
    ids=[
        "v2-blosc",
        "v2-zstd-F-big",
        "v2-zlib-slash",
        "v2-delta-lz4",
        "v2-raw",
        "v3-gzip",
        "v3-zstd-big",
        "v3-shard-blosc",
        "v3-v2keys",
    ],
)
def test_arrays_read_as_zarr_python_wrote_them(tmp_path, zarr_format, options):
    _array(str(tmp_path / "a"), zarr_format, **options)
    array = ZarrArray(tmp_path / "a")
    assert np.array_equal(array.read(), VALUES)
    whole = array.chunks_read
    part = array.read(REGION)
    assert np.array_equal(part, VALUES[tuple(slice(lo, hi) for lo, hi in REGION)])
    assert 0 < array.chunks_read - whole < whole  # a region opens only the chunks it touches


def test_missing_chunks_are_the_fill_value(tmp_path):
    array = zarr.create_array(
        str(tmp_path / "a"), shape=(10, 10), dtype="f4", chunks=(5, 5), fill_value=np.nan, zarr_format=2
    )
    array[:5, :5] = 1.0
    read = ZarrArray(tmp_path / "a")
    values = read.read()
    assert np.all(values[:5, :5] == 1.0) and np.all(np.isnan(values[5:])) and np.all(np.isnan(values[:5, 5:]))
    assert read.chunks_read == 1 and read.chunks_missing == 3


def test_sharded_empty_inner_chunks_are_the_fill_value(tmp_path):
    array = zarr.create_array(
        str(tmp_path / "a"), shape=(16, 16), dtype="u1", chunks=(4, 4), shards=(16, 16), fill_value=9, zarr_format=3
    )
    array[0:4, 0:4] = 1
    read = ZarrArray(tmp_path / "a")
    values = read.read()
    assert np.all(values[:4, :4] == 1) and np.all(values[4:] == 9)
    assert read.chunks_read == 1 and read.chunks_missing == 15


def _image(tmp_path, version, **options):
    path = str(tmp_path / f"image_{version}.ome.zarr")
    defaults = {
        "axes": "zyx",
        "scale": (2.0, 0.5, 0.25),
        "units": "micrometer",
        "levels": 3,
        "chunks": (8, 8, 8),
        "translation": (10.0, 20.0, 30.0),
    }
    defaults.update(options)
    data = defaults.pop("data", VALUES)
    return path, ome_zarr_writer.write(path, data, version=version, **defaults)


@pytest.mark.parametrize("version", ["0.4", "0.5"])
def test_every_level_reads_true_to_size_and_place(tmp_path, version):
    path, pyramid = _image(tmp_path, version, shards=(16, 16, 16) if version == "0.5" else None)
    opened = ome_zarr.open_pyramid(path)
    assert opened.version == version and opened.zarr_format == (2 if version == "0.4" else 3)
    assert [lv.shape for lv in opened.levels] == [tuple(p.shape[::-1]) for p in pyramid]
    for number, values in enumerate(pyramid):
        volume = core_io.read(path, level=number)
        assert volume.metadata["format"] == "ome_zarr"
        assert np.array_equal(volume.data, np.transpose(values, (2, 1, 0)))  # z, y, x → i = x, j = y, k = z
        spacing_mm = np.array([0.25, 0.5, 2.0]) * 1e-3 * 2**number
        assert np.allclose(volume.spacing, spacing_mm)
        # level 0's first voxel centre stays where the translation puts it; a coarse voxel sits between its two
        assert np.allclose(
            volume.affine[:3, 3], (np.array([30.0, 20.0, 10.0]) * 1e-3) + 0.5 * (spacing_mm - spacing_mm / 2**number)
        )
        assert volume.metadata["pyramid"]["level"] == number


def test_automatic_level_is_the_finest_within_the_budget(tmp_path):
    path, pyramid = _image(tmp_path, "0.5")
    for budget, expected in ((VALUES.size, 0), (VALUES.size - 1, 1), (pyramid[1].size - 1, 2), (1, 2)):
        volume = core_io.read(path, max_voxels=budget)
        assert volume.metadata["pyramid"]["level"] == expected, budget
    assert core_io.read(path, downsample=2).metadata["pyramid"]["level"] == 1  # the import's factor picks a level


def test_a_crop_reads_only_its_chunks_at_every_level(tmp_path):
    path, pyramid = _image(tmp_path, "0.4")
    crop = ((8, 24), (0, 16), (4, 12))  # level-0 voxels, x y z
    volume = core_io.read(path, level=0, crop=crop)
    assert np.array_equal(volume.data, np.transpose(VALUES, (2, 1, 0))[8:24, 0:16, 4:12])
    info = volume.metadata["pyramid"]
    assert info["chunks_read"] == 2 * 2 * 2 < info["chunks_in_level"]  # x 8…24, y 0…16, z 4…12 in chunks of 8
    full = core_io.read(path, level=0)
    assert np.allclose(volume.affine[:3, 3], full.affine[:3, :3] @ [8, 0, 4] + full.affine[:3, 3])
    coarse = core_io.read(path, level=1, crop=crop)  # the same region of space at level 1: voxels 4…12, 0…8, 2…6
    assert coarse.shape == (8, 8, 4)
    assert np.allclose(coarse.corners_mm().min(axis=0), volume.corners_mm().min(axis=0))
    assert np.allclose(coarse.corners_mm().max(axis=0), volume.corners_mm().max(axis=0))


def test_cutting_planes_leave_cut_away_chunks_unread(tmp_path):
    path, _ = _image(tmp_path, "0.5")
    full = core_io.read(path, level=0)
    # keeps x > voxel 24.5: chunks 0–2 (voxels 0…23) are cut away, as far as voxel 24 whose samples blend them
    x_cut = float(full.affine[0, 3] + full.affine[0, 0] * 24.5)
    volume = core_io.read(path, level=0, planes=[((x_cut, 0, 0), (1.0, 0.0, 0.0))])
    info = volume.metadata["pyramid"]
    assert info["chunks_skipped"] == 3 * 5 * 3 and info["chunks_read"] == info["chunks_in_level"] - 45
    assert np.array_equal(volume.data[24:], full.data[24:])
    assert not np.any(volume.data[:24])  # unread: the fill value
    near = core_io.read(path, level=0, planes=[((x_cut - full.affine[0, 0], 0, 0), (1.0, 0.0, 0.0))])
    assert near.metadata["pyramid"]["chunks_skipped"] == 2 * 5 * 3  # at 23.5, voxel 23 is needed: chunk 2 is read


def test_channels_become_one_multichannel_volume(tmp_path):
    data = np.stack([VALUES, 4000 - VALUES])  # c, z, y, x
    path, _ = _image(
        tmp_path,
        "0.5",
        data=data,
        axes="czyx",
        chunks=(1, 8, 8, 8),
        scale=(1.0, 2.0, 0.5, 0.25),
        translation=None,
        channel_names=["DAPI", "GFP"],
    )
    volume = core_io.read(path, level=0)
    assert volume.channels == ("DAPI", "GFP")
    assert np.array_equal(volume.data[..., 1], np.transpose(4000 - VALUES, (2, 1, 0)))
    one = core_io.read(path, level=0, channel=1)
    assert one.data.ndim == 3 and np.array_equal(one.data, volume.data[..., 1])


def test_time_becomes_a_series_and_time_with_channels_one_time_point(tmp_path):
    data = np.stack([VALUES, VALUES // 2, VALUES // 4])  # t, z, y, x
    path, _ = _image(
        tmp_path, "0.4", data=data, axes="tzyx", chunks=(1, 8, 8, 8), scale=(1.0, 2.0, 0.5, 0.25), translation=None
    )
    series = core_io.read(path, level=0)
    assert series.is_series and series.data.shape[3] == 3
    assert np.array_equal(series.data[..., 2], np.transpose(VALUES // 4, (2, 1, 0)))
    assert np.array_equal(core_io.read(path, level=0, timepoint=1).data, series.data[..., 1])
    both = np.stack([data, data + 1], axis=1)  # t, c, z, y, x
    path, _ = _image(
        tmp_path,
        "0.5",
        data=both,
        axes="tczyx",
        chunks=(1, 1, 8, 8, 8),
        scale=(1.0, 1.0, 2.0, 0.5, 0.25),
        translation=None,
    )
    volume = core_io.read(path, level=0)
    assert len(volume.channels) == 2 and np.array_equal(volume.data[..., 1], np.transpose(VALUES + 1, (2, 1, 0)))
    assert any("time point 0 of 3" in w for w in volume.metadata["warnings"])
    assert np.array_equal(core_io.read(path, level=0, timepoint=2).data[..., 0], np.transpose(VALUES // 4, (2, 1, 0)))


def test_an_ngff_label_image_reads_as_a_label_map(tmp_path):
    from voxel_optics.core import labels

    segmentation = (VALUES // 1000).astype(np.uint8)  # labels 0 … 3
    path, _ = _image(tmp_path, "0.5", data=segmentation, levels=1)
    _edit(path, "zarr.json", lambda meta: meta["attributes"]["ome"].update({"image-label": {"version": "0.5"}}))
    volume = labels.as_label_map(core_io.read(path))
    assert volume.modality == "LABELS" and "label_table" in volume.metadata
    assert volume.data.dtype == np.uint8


def test_a_metadata_file_opens_its_image_and_the_format_is_detected(tmp_path):
    path, _ = _image(tmp_path, "0.5")
    assert core_io.detect(path) == "ome_zarr" and core_io.detect(os.path.join(path, "zarr.json")) == "ome_zarr"
    assert core_io.read(os.path.join(path, "zarr.json"), level=2).shape == (12, 9, 5)


def _edit(path, name, change):
    meta_path = os.path.join(path, name)
    with open(meta_path) as handle:
        meta = json.load(handle)
    change(meta)
    with open(meta_path, "w") as handle:
        json.dump(meta, handle)


def _bad_unit(meta):
    meta["attributes"]["ome"]["multiscales"][0]["axes"][2]["unit"] = "furlong"


def _no_x(meta):
    meta["attributes"]["ome"]["multiscales"][0]["axes"][2]["name"] = "w"


def _no_multiscales(meta):
    meta["attributes"] = {"something": 1}


def _zero_scale(meta):
    meta["attributes"]["ome"]["multiscales"][0]["datasets"][0]["coordinateTransformations"][0]["scale"][0] = 0


def _missing_level(meta):
    meta["attributes"]["ome"]["multiscales"][0]["datasets"][1]["path"] = "no-such-level"


@pytest.mark.parametrize(
    "change, expected, found",
    [
        (_bad_unit, "a length unit", "'furlong'"),
        (_no_x, "axes x, y and z", "['z', 'y', 'w']"),
        (_no_multiscales, "an OME-Zarr image", "a group with attributes ['something']"),
        (_zero_scale, "OME-NGFF multiscales metadata", "finite non-zero scales"),
        (_missing_level, "an OME-Zarr image its reader can parse", "expected a Zarr node"),
    ],
)
def test_bad_metadata_is_said_plainly(tmp_path, change, expected, found):
    path, _ = _image(tmp_path, "0.5")
    _edit(path, "zarr.json", change)
    with pytest.raises(core_io.VolumeReadError) as raised:
        core_io.read(path)
    assert expected in str(raised.value) and found in str(raised.value)


def test_bad_chunks_levels_and_options_are_said_plainly(tmp_path):
    path, _ = _image(tmp_path, "0.4")
    with pytest.raises(core_io.VolumeReadError, match=r"a pyramid level 0 … 2.*level 5"):
        core_io.read(path, level=5)
    with pytest.raises(core_io.VolumeReadError, match=r"a crop box inside level 0"):
        core_io.read(path, level=0, crop=((0, 99), (0, 8), (0, 8)))
    with pytest.raises(core_io.VolumeReadError, match=r"a channel 0 … 0"):
        core_io.read(path, channel=3)
    with open(os.path.join(path, "0", "0", "0", "0"), "wb") as handle:
        handle.write(b"not a blosc frame at all")
    with pytest.raises(core_io.VolumeReadError, match=r"does not decode"):
        core_io.read(path, level=0)
    assert core_io.read(path, level=1).shape == (23, 17, 10)  # the other levels still read
    os.makedirs(tmp_path / "plain")
    (tmp_path / "plain" / ".zgroup").write_text("{not json")
    with pytest.raises(core_io.VolumeReadError, match=r"expected JSON metadata"):
        core_io.read(str(tmp_path / "plain"))


def test_a_codec_it_does_not_know_is_named(tmp_path):
    _array(str(tmp_path / "a"), 2, chunks=(7, 8, 9), compressors=None)
    _edit(str(tmp_path / "a"), ".zarray", lambda meta: meta.update(compressor={"id": "imaginary"}))
    with pytest.raises(ZarrError, match="imaginary"):
        ZarrArray(tmp_path / "a")
