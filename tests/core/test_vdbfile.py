"""core.vdbfile, the pure-Python OpenVDB writer/reader: round trips through core.vdb with it forced
(VOXEL_OPTICS_VDB=builtin), its tree semantics, its file layout, Blosc refusal, speed, and — where the compiled
openvdb module imports (the bpy 4.4+ wheels) — cross-checks against it in both directions.

The compiled module always writes Blosc, so its files are read here through a small Blosc-LZ4 decoder of the
test's own, and transcoded into the zip and uncompressed files OpenVDB would write with those settings (the
compiled module reading each transcoded file back unchanged proves the transcoding).
"""

import os
import struct
import time

import numpy as np
import pytest

from voxel_optics.core import _deps, vdb, vdbfile
from voxel_optics.core.io import VolumeReadError
from voxel_optics.core.volume import Volume


@pytest.fixture
def builtin(monkeypatch):
    monkeypatch.setenv(_deps.VDB_ENV, "builtin")
    assert _deps.openvdb() is vdbfile
    return vdbfile


@pytest.fixture(scope="module")
def real():
    try:
        return _deps.compiled_openvdb()
    except ImportError as exc:
        pytest.skip(f"no compiled OpenVDB module here: {exc}")


def quiet(module):
    if hasattr(module, "setLoggingLevel"):
        module.setLoggingLevel("error")
    return module


# ---------------------------------------------------------------------------------------------------------------
# Blosc (test only): the LZ4 + byte-shuffle chunks OpenVDB writes, and a transcoder to zip / uncompressed files.


def lz4_block(src, size):
    src, dst, i = bytes(src), bytearray(), 0
    while i < len(src):
        token = src[i]
        i += 1
        literal = token >> 4
        if literal == 15:
            while True:
                literal += src[i]
                i += 1
                if src[i - 1] != 255:
                    break
        dst += src[i : i + literal]
        i += literal
        if i >= len(src):
            break
        offset = src[i] | (src[i + 1] << 8)
        i += 2
        match = token & 15
        if match == 15:
            while True:
                match += src[i]
                i += 1
                if src[i - 1] != 255:
                    break
        match += 4
        start = len(dst) - offset
        pattern = bytes(dst[start : start + match]) if offset >= match else bytes(dst[start:])
        dst += (pattern * (match // len(pattern) + 1))[:match]
    if len(dst) != size:
        raise ValueError(f"lz4 gave {len(dst)} bytes, expected {size}")
    return bytes(dst)


def blosc_decompress(chunk, nbytes):
    chunk = bytes(chunk)
    _, _, flags, typesize, total, blocksize, _ = struct.unpack_from("<BBBBIII", chunk)
    assert total == nbytes
    if flags & 0x02:  # stored
        return chunk[16 : 16 + total]
    assert flags >> 5 == 1, "OpenVDB compresses Blosc chunks with LZ4"
    nblocks = -(-total // blocksize) if total else 0
    starts = struct.unpack_from(f"<{nblocks}i", chunk, 16)
    out = bytearray()
    for b in range(nblocks):
        size = min(blocksize, total - b * blocksize)
        end = starts[b + 1] if b + 1 < nblocks else len(chunk)
        for splits in (typesize, 1):
            if size % splits:
                continue
            pos, part = starts[b], bytearray()
            try:
                for _ in range(splits):
                    (compressed,) = struct.unpack_from("<i", chunk, pos)
                    pos += 4
                    stream = chunk[pos : pos + compressed]
                    part += stream if compressed == size // splits else lz4_block(stream, size // splits)
                    pos += compressed
            except (ValueError, IndexError, struct.error):
                continue
            if pos == end or (b + 1 == nblocks and pos <= end):
                break
        else:
            raise ValueError("undecodable Blosc block")
        if flags & 0x01 and typesize > 1:
            n = size // typesize
            body = np.frombuffer(bytes(part[: n * typesize]), np.uint8).reshape(typesize, n).T.reshape(-1)
            part = bytearray(body.tobytes()) + part[n * typesize :]
        out += part
    return bytes(out)


class RecordingReader(vdbfile._Reader):
    """The built-in reader with a Blosc decoder, recording where each grid and each Blosc chunk lie."""

    def __init__(self, data, path=""):
        super().__init__(data, path, blosc=blosc_decompress)
        self.grid_starts, self.chunks = [], []

    def grid(self, *args):
        self.grid_starts.append(self.pos)  # the grid's compression flags
        return super().grid(*args)

    def chunk(self, nbytes):
        start = self.pos
        data = super().chunk(nbytes)
        if self.compression & vdbfile.COMPRESS_BLOSC:
            self.chunks.append((start, self.pos, bytes(data)))
        return data


def read_blosc(path):
    with open(path, "rb") as handle:
        reader = RecordingReader(handle.read(), path)
    reader.header()
    return reader.grids(), reader


def transcode(path, target, compression):
    """Rewrite a Blosc .vdb as OpenVDB writes it with ``compression`` (ZIP | ACTIVE_MASK or ACTIVE_MASK)."""
    with open(path, "rb") as handle:
        source = handle.read()
    _, reader = read_blosc(path)
    out, cursor, marks, shift = bytearray(), 0, [], 0
    for start, end, data in reader.chunks:
        out += source[cursor:start]
        new = vdbfile._chunk(data, compression)
        out += new
        shift += len(new) - (end - start)
        marks.append((end, shift))
        cursor = end
    out += source[cursor:]

    def moved(old):
        return old + next((s for end, s in reversed(marks) if end <= old), 0)

    for start in reader.grid_starts:
        position = moved(start)
        (flags,) = struct.unpack_from("<I", out, position)
        struct.pack_into("<I", out, position, (flags & vdbfile.COMPRESS_ACTIVE_MASK) | compression)
        offsets = struct.unpack_from("<qqq", out, position - 24)
        struct.pack_into("<qqq", out, position - 24, *[moved(v) for v in offsets])
    with open(target, "wb") as handle:
        handle.write(out)
    return target


# ---------------------------------------------------------------------------------------------------------------
# Helpers


def dense(grid, low, shape):
    shape = tuple(shape) + ((3,) if grid.valueTypeName.startswith("vec3") else ())
    dtype = {
        "double": np.float64,
        "int32": np.int32,
        "int64": np.int64,
        "bool": np.bool_,
        "vec3d": np.float64,
        "vec3i": np.int32,
    }.get(grid.valueTypeName, np.float32)
    array = np.zeros(shape, dtype)
    grid.copyToArray(array, ijk=tuple(int(v) for v in low))
    return array


def active_mask_of_real(grid, low, shape):
    mask = np.zeros(shape, bool)
    for item in grid.citerOnValues():
        a = np.maximum(np.array(item.min) - low, 0)
        b = np.minimum(np.array(item.max) - low + 1, shape)
        if np.all(b > a):
            mask[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = True
    return mask


def summary(grid):
    return (
        grid.name,
        grid.valueTypeName,
        grid.activeVoxelCount(),
        grid.evalActiveVoxelBoundingBox(),
        grid.leafCount(),
        grid.nonLeafCount(),
        grid.memUsage(),
        grid.background,
    )


def assert_same_grids(ours, theirs, margin=3):
    """Same names, types, counts, bounds, tree shape, values around the active box, transform and metadata."""
    assert [g.name for g in ours] == [g.name for g in theirs]
    for a, b in zip(ours, theirs):
        assert summary(a) == summary(b)
        low, high = b.evalActiveVoxelBoundingBox()
        if b.activeVoxelCount():
            lo = np.array(low) - margin
            shape = np.array(high) - np.array(low) + 1 + 2 * margin
            np.testing.assert_array_equal(dense(a, lo, shape), dense(b, lo, shape))
        assert a.transform.typeName == b.transform.typeName
        for ijk in [(0, 0, 0), (1, 2, 3), (-7, 40, 5)]:
            assert a.transform.indexToWorld(ijk) == b.transform.indexToWorld(ijk)
        assert typed(a.metadata) == typed(b.metadata)


def typed(metadata):
    """Metadata with the type of every value (and tuple element): (0, 0, 0) vec3i is not (0.0, 0.0, 0.0) vec3d."""

    def one(value):
        return tuple(one(v) for v in value) if isinstance(value, tuple) else (type(value).__name__, repr(value))

    return {key: one(value) for key, value in metadata.items()}


def rotation(axis, degrees):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = np.radians(degrees)
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def scan(shape=(21, 18, 13), mirrored=False, seed=4):
    rng = np.random.default_rng(seed)
    data = rng.normal(40, 30, size=shape).astype(np.float32)
    data[:, :, :2] = -1000  # below the mask
    affine = np.eye(4)
    affine[:3, :3] = rotation((1, 2, 3), 25) @ np.diag([0.7, 0.8, -2.5 if mirrored else 2.5])
    affine[:3, 3] = (-12.5, 33.25, 7.0)
    return Volume(
        data=data, affine=affine, name="scan", units="HU", modality="CT", metadata={"path": "/data/scan.nrrd"}
    )


def blob_mask(shape, seed=9):
    i, j, k = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    centre = np.array(shape) / 2
    return ((i - centre[0]) / 6) ** 2 + ((j - centre[1]) / 5) ** 2 + ((k - centre[2]) / 4) ** 2 < 1


def rich_write(path, volume, **options):
    """write_vdb with a sparse mask, keep_bounds, a float and a vec3 extra grid and a pyramid level."""
    mask = blob_mask(volume.data.shape)
    rng = np.random.default_rng(2)
    extra = {
        "vo_light": rng.random(volume.data.shape, dtype=np.float32),
        "vo_gradient": rng.normal(size=volume.data.shape + (3,)).astype(np.float32),
        "density_lod1": Volume(
            data=volume.data[::2, ::2, ::2].copy(), affine=volume.affine @ np.diag([2.0, 2.0, 2.0, 1.0]), name="lod1"
        ),
    }
    metadata = {
        "text": "é ü",
        "flag": False,
        "count": 12,
        "huge": 2**40,
        "ratio": 0.125,
        "table": {"a": [1, 2]},
        "items": [1.5, "x"],
    }
    return vdb.write_vdb(
        volume,
        path,
        scene_units_per_mm=0.01,
        background=-1000.0,
        active_mask=mask,
        keep_bounds=True,
        extra_grids=extra,
        extra_background=0.0,
        metadata=metadata,
        **options,
    ), mask


# ---------------------------------------------------------------------------------------------------------------
# _deps


def test_deps_choose_and_name_the_module(monkeypatch):
    monkeypatch.setenv(_deps.VDB_ENV, "builtin")
    assert _deps.openvdb() is vdbfile and _deps.is_builtin_openvdb()
    assert _deps.openvdb_provider() == vdbfile.__name__ == "voxel_optics.core.vdbfile"

    def missing():
        raise ImportError("no openvdb here")

    monkeypatch.setattr(_deps, "compiled_openvdb", missing)
    monkeypatch.delenv(_deps.VDB_ENV)
    assert _deps.openvdb() is vdbfile  # nothing compiled imports (the bpy 4.2 wheel): the built-in module
    monkeypatch.setenv(_deps.VDB_ENV, "openvdb")
    with pytest.raises(ImportError):
        _deps.openvdb()
    monkeypatch.setenv(_deps.VDB_ENV, "pyopenvdb-please")
    with pytest.raises(ValueError, match="VOXEL_OPTICS_VDB"):
        _deps.openvdb()


def test_deps_prefers_the_compiled_module(real, monkeypatch):
    monkeypatch.delenv(_deps.VDB_ENV, raising=False)
    assert _deps.openvdb() is real and _deps.openvdb_provider() in ("openvdb", "pyopenvdb")
    monkeypatch.setenv(_deps.VDB_ENV, "auto")
    assert not _deps.is_builtin_openvdb()


# ---------------------------------------------------------------------------------------------------------------
# Round trips through core.vdb with the built-in module


@pytest.mark.parametrize("compression", ["active", "zip", "none"])
def test_round_trip_sparse_keep_bounds_extra_and_vector_grids(builtin, tmp_path, monkeypatch, compression):
    monkeypatch.setattr(vdbfile, "DEFAULT_COMPRESSION", compression)
    volume = scan()
    path = tmp_path / "scan.vdb"
    report, mask = rich_write(path, volume)
    assert report["grid_names"] == ["density", "vo_light", "vo_gradient", "density_lod1"]
    corners = np.zeros(volume.data.shape, bool)
    corners[:: volume.data.shape[0] - 1, :: volume.data.shape[1] - 1, :: volume.data.shape[2] - 1] = True
    assert report["active_voxel_count"] == np.count_nonzero(mask | corners) == report["active_mask_voxels"] + 8
    volumes = vdb.read_vdb_grids(path)
    density = volumes["density"]
    assert density.data.dtype == np.float32 and density.data.shape == volume.data.shape
    expected = np.where(mask, volume.data, -1000.0).astype(np.float32)  # corners: active, masked to background
    np.testing.assert_array_equal(density.data, expected)
    np.testing.assert_array_equal(density.affine, volume.affine)
    assert density.metadata["text"] == "é ü" and density.metadata["flag"] is False
    assert density.metadata["count"] == 12 and density.metadata["huge"] == 2**40
    assert density.metadata["ratio"] == 0.125 and density.metadata["table"] == '{"a": [1, 2]}'
    assert density.metadata["items"] == '[1.5, "x"]'
    assert density.metadata["shape"] == [21.0, 18.0, 13.0]  # a tuple of ints is stored as vec3d, as openvdb does
    assert (
        density.metadata["file_compression"]
        == {"none": "none", "active": "active values", "zip": "zip + active values"}[compression]
    )
    assert density.metadata["file_voxel_count"] == report["active_voxel_count"]
    assert density.metadata["file_bbox_min"] == [0, 0, 0]
    assert density.metadata["file_bbox_max"] == [20, 17, 12]  # keep_bounds: the whole grid
    light = volumes["vo_light"].data
    rng = np.random.default_rng(2)
    light_in = rng.random(volume.data.shape, dtype=np.float32)
    gradient_in = rng.normal(size=volume.data.shape + (3,)).astype(np.float32)
    np.testing.assert_array_equal(light, np.where(mask, light_in, 0))
    gradient = volumes["vo_gradient"].data
    assert gradient.shape == volume.data.shape + (3,) and volumes["vo_gradient"].metadata["vdb_value_type"] == "vec3s"
    np.testing.assert_array_equal(gradient, np.where(mask[..., None], gradient_in, 0))
    lod = volumes["density_lod1"]
    np.testing.assert_array_equal(lod.data, volume.data[::2, ::2, ::2])
    np.testing.assert_allclose(lod.affine, volume.affine @ np.diag([2.0, 2.0, 2.0, 1.0]), atol=1e-12)
    assert not vdb.vdb_is_current(path, volume, scene_units_per_mm=0.01, background=-1000.0)  # other options
    grids = vdbfile.readAllGridMetadata(str(path))
    assert [g.name for g in grids] == sorted(report["grid_names"])  # by name, as io::File lists them
    assert all(g.activeVoxelCount() == 0 for g in grids)
    assert grids[0].metadata["content_hash"] == report["content_hash"]


def test_round_trip_mirrored_affine_nan_and_is_current(builtin, tmp_path):
    volume = scan(mirrored=True)
    volume.data[3, 4, 5] = np.nan
    volume.data[6, 7, 8] = -np.inf
    path = tmp_path / "mirrored.vdb"
    report = vdb.write_vdb(volume, path, background=-1000.0)
    assert report["nan_count"] == 2
    back = vdb.read_vdb(path)
    expected = volume.data.copy()
    expected[3, 4, 5] = expected[6, 7, 8] = -1000.0
    np.testing.assert_array_equal(back.data, expected)
    np.testing.assert_array_equal(back.affine, volume.affine)
    assert back.metadata["index_flipped_axis"] == 2 and back.metadata["reader"] == "openvdb"
    grid = vdbfile.readAll(str(path))[0][0]
    assert (
        np.linalg.det(
            np.array([grid.transform.indexToWorld(e) for e in np.eye(3)])
            - np.array(grid.transform.indexToWorld((0, 0, 0)))
        )
        > 0
    )  # stored unmirrored
    assert vdb.vdb_is_current(path, volume, background=-1000.0)
    assert not vdb.vdb_is_current(path, volume, background=0.0)


def test_integer_source_restored_and_values_equal_to_background_inactive(builtin, tmp_path):
    data = np.zeros((9, 10, 11), np.int16)
    data[2:5, 3:9, 1:4] = 700
    data[8, 9, 10] = -3
    volume = Volume(data=data, affine=np.diag([0.5, 0.5, 0.5, 1.0]), name="ints")
    report = vdb.write_vdb(volume, tmp_path / "ints.vdb")
    assert report["active_voxel_count"] == 3 * 6 * 3 + 1
    back = vdb.read_vdb(tmp_path / "ints.vdb")
    assert back.data.dtype == np.int16
    np.testing.assert_array_equal(back.data, data)


# ---------------------------------------------------------------------------------------------------------------
# The tree (numbers from the compiled module: OpenVDB 13 gives the same)


def test_tiles_counts_memory_and_set_value_inside_a_tile():
    values = np.zeros((20, 17, 9), np.float32)
    values[:16, :16, :8] = 2.0  # four constant 8³ blocks: active tiles
    values[19, 16, 8] = 1.0
    grid = vdbfile.FloatGrid(0.0)
    grid.copyFromArray(values)
    assert (grid.activeVoxelCount(), grid.leafCount(), grid.nonLeafCount(), grid.memUsage()) == (2049, 1, 3, 307600)
    assert grid.evalActiveVoxelBoundingBox() == ((0, 0, 0), (19, 16, 8))
    accessor = grid.getAccessor()
    assert accessor.probeValue((3, 3, 3)) == (2.0, True) and accessor.probeValue((3, 3, 8)) == (0.0, False)
    accessor.setValueOn((3, 3, 3), 2.0)  # the tile's own value: nothing to split
    assert grid.leafCount() == 1
    accessor.setValueOn((3, 3, 3), 5.0)
    assert (grid.activeVoxelCount(), grid.leafCount()) == (2049, 2)
    out = np.full((21, 18, 10), -7.0, np.float32)
    grid.copyToArray(out, ijk=(-1, -1, -1))
    assert (out[1, 1, 1], out[0, 0, 0], out[20, 17, 9], out[4, 4, 4]) == (2.0, 0.0, 1.0, 5.0)
    grid.prune()
    assert grid.leafCount() == 2  # a leaf with one different value stays a leaf


def test_constant_volume_becomes_one_node_with_tiles_and_prune_with_tolerance():
    grid = vdbfile.FloatGrid(0.0)
    grid.copyFromArray(np.ones((128, 128, 128), np.float32))
    assert (grid.leafCount(), grid.nonLeafCount(), grid.activeVoxelCount(), grid.memUsage()) == (0, 2, 128**3, 271652)
    noisy = vdbfile.FloatGrid(0.0)
    ramp = (1.0 + 1e-4 * np.arange(512, dtype=np.float32)).reshape(8, 8, 8)
    noisy.copyFromArray(ramp)
    assert noisy.leafCount() == 1
    noisy.prune(0.1)
    assert noisy.leafCount() == 0 and noisy.activeVoxelCount() == 512
    assert noisy.getAccessor().getValue((0, 0, 0)) == pytest.approx(float(np.sort(ramp.ravel())[255]))


def test_copy_from_array_tolerance_nan_offset_and_vectors():
    grid = vdbfile.FloatGrid(0.25)
    values = np.full((5, 6, 7), 0.3, np.float32)
    values[0, 0, 0] = np.nan  # OpenVDB: NaN is "approximately equal" to the background: inactive
    values[1, 1, 1] = 2.0
    grid.copyFromArray(values, ijk=(-3, 100, 7), tolerance=0.1)
    assert grid.activeVoxelCount() == 1
    assert grid.evalActiveVoxelBoundingBox() == ((-2, 101, 8), (-2, 101, 8))
    assert grid.getAccessor().getValue((-3, 100, 7)) == 0.25  # inactive voxels hold the background
    vectors = vdbfile.Vec3SGrid()
    field = np.zeros((4, 4, 4, 3), np.float32)
    field[1, 2, 3] = (0.0, 0.0, 1.0)
    vectors.copyFromArray(field)
    assert vectors.activeVoxelCount() == 1 and vectors.background == (0.0, 0.0, 0.0)
    assert vectors.getAccessor().getValue((1, 2, 3)) == (0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="ndim"):
        vectors.copyFromArray(np.zeros((4, 4, 4), np.float32))
    empty = vdbfile.FloatGrid()
    assert empty.evalActiveVoxelBoundingBox() == ((2**31 - 1,) * 3, (-(2**31),) * 3)
    assert empty.memUsage() == 1304 and vdbfile.Vec3SGrid().memUsage() == 1320


def test_transforms_are_simplified_as_openvdb_does():
    cases = {
        "UniformScaleMap": [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]],
        "ScaleMap": [[2, 0, 0, 0], [0, 3, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]],
        "UniformScaleTranslateMap": [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [1, 0, 0, 1]],
        "ScaleTranslateMap": [[2, 0, 0, 0], [0, 3, 0, 0], [0, 0, 4, 0], [1, 2, 3, 1]],
        "AffineMap": [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [5, 6, 7, 1]],
    }
    for name, rows in cases.items():
        transform = vdbfile.createLinearTransform(rows)
        assert transform.typeName == name
        m = np.array(rows, float)
        assert transform.indexToWorld((1, 2, 3)) == tuple(np.array([1, 2, 3, 1.0]) @ m)[:3]
        assert transform.worldToIndex(transform.indexToWorld((1, 2, 3))) == pytest.approx((1, 2, 3))
    assert vdbfile.createLinearTransform(0.5).voxelSize() == (0.5, 0.5, 0.5)
    with pytest.raises(ArithmeticError, match="non-affine"):
        vdbfile.createLinearTransform([[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    with pytest.raises(ArithmeticError, match="singular"):
        vdbfile.createLinearTransform([[1e-6, 0, 0, 0], [0, 1e-6, 0, 0], [0, 0, 1e-6, 0], [0, 0, 0, 1]])
    with pytest.raises(ValueError, match="4 x 4"):
        vdbfile.createLinearTransform([[1, 0, 0], [0, 1, 0], [0, 0, 1]])


def test_metadata_types_and_grid_names_survive_a_file(tmp_path):
    grid = vdbfile.FloatGrid(1.5)
    values = {
        "s": "text",
        "t": True,
        "i": -7,
        "big": -(2**40),
        "f": 0.1,
        "v2": (1, 2),
        "v3": (1, 2, 3),
        "v4": [1.5, 2, 3, 4],
        "np": np.float32(0.5),
        "npi": np.int64(3),
        "npb": np.bool_(True),
    }
    for key, value in values.items():
        grid[key] = value
    assert grid["v3"] == (1.0, 2.0, 3.0) and grid["np"] == 0.5 and grid["npi"] == 3 and grid["npb"] is True
    assert grid["f"] == float(np.float32(0.1))  # the real module's item setter rounds floats to single precision
    with pytest.raises(TypeError):
        grid["bad"] = {"a": 1}
    by_dict = vdbfile.FloatGrid()
    by_dict.metadata = {"f": 0.1, "shape": (4, 5, 6), "mixed": (4, 5.5, 6)}  # the dict path keeps doubles, vec3i
    assert by_dict.metadata == {"f": 0.1, "shape": (4, 5, 6), "mixed": (4.0, 5.5, 6.0)}
    assert by_dict._meta["shape"][0] == "vec3i" and by_dict._meta["mixed"][0] == "vec3d"
    unnamed, first, second = grid, vdbfile.Vec3DGrid(), vdbfile.Int32Grid(4)
    first.name = second.name = "twin"
    first.getAccessor().setValueOn((1, 2, 3), (0.5, 0.25, 2.0))
    second.getAccessor().setValueOn((-4, 5, 6), 9)
    path = str(tmp_path / "meta.vdb")
    vdbfile.write(
        path, [unnamed, first, second, by_dict], metadata={"creator": "tests", "n": 2**33, "x": 0.1, "at": (1, 2, 3)}
    )
    grids, file_metadata = vdbfile.readAll(path)
    assert file_metadata == {"creator": "tests", "n": 2**33, "x": 0.1, "at": (1, 2, 3)}
    assert [g.name for g in grids] == ["", "", "twin", "twin"]  # sorted by name, stably, as io::File lists them
    typed_back = grids.pop(1)
    assert typed_back["shape"] == (4, 5, 6) and all(type(v) is int for v in typed_back["shape"])
    assert typed_back["f"] == 0.1 and typed_back["mixed"] == (4.0, 5.5, 6.0)
    assert [g.name for g in grids] == ["", "twin", "twin"]
    assert [g.valueTypeName for g in grids] == ["float", "vec3d", "int32"]
    back = grids[0].metadata
    for key in values:
        assert back[key] == grid[key] and type(back[key]) is type(grid[key])
    assert back["file_bbox_min"] == (2**31 - 1,) * 3 and back["file_voxel_count"] == 0  # an empty grid
    assert typed(back)["file_bbox_min"] == (("int", repr(2**31 - 1)),) * 3  # vec3i, as OpenVDB writes it
    assert grids[0].background == 1.5
    assert grids[1].getAccessor().probeValue((1, 2, 3)) == ((0.5, 0.25, 2.0), True)
    assert grids[2].getAccessor().probeValue((-4, 5, 6)) == (9, True) and grids[2].background == 4
    assert vdbfile.readMetadata(path) == file_metadata
    assert vdbfile.readGridMetadata(path, "twin").valueTypeName == "vec3d"
    one = vdbfile.read(path, "twin")  # the first grid of that name, with its voxels
    assert one.valueTypeName == "vec3d" and one.activeVoxelCount() == 1
    with pytest.raises(KeyError):
        vdbfile.read(path, "absent")


def test_other_value_types_round_trip(tmp_path):
    rng = np.random.default_rng(7)
    made = []
    for n, (cls, values) in enumerate(
        [
            (vdbfile.DoubleGrid, rng.random((9, 10, 11))),
            (vdbfile.Int64Grid, rng.integers(-3, 3, (9, 10, 11)).astype(np.int64)),
            (vdbfile.BoolGrid, rng.random((9, 10, 11)) > 0.5),
            (vdbfile.Vec3IGrid, rng.integers(-2, 2, (9, 10, 11, 3)).astype(np.int32)),
        ]
    ):
        grid = cls()
        grid.copyFromArray(values)
        grid.name = f"{n} {cls.__name__}"  # readAll lists grids by name
        made.append((grid, values))
    path = str(tmp_path / "types.vdb")
    vdbfile.write(path, [g for g, _ in made])
    for (grid, values), back in zip(made, vdbfile.readAll(path)[0]):
        assert summary(back) == summary(grid)
        np.testing.assert_array_equal(dense(back, (0, 0, 0), values.shape[:3]), values)


# ---------------------------------------------------------------------------------------------------------------
# The file


def test_file_layout_header_offsets_and_compression_flags(tmp_path):
    grid = vdbfile.FloatGrid()
    grid.copyFromArray(np.arange(1000, dtype=np.float32).reshape(10, 10, 10))
    grid.name = "density"
    for compression, flags in vdbfile.COMPRESSIONS.items():
        path = tmp_path / f"{compression}.vdb"
        vdbfile.write(str(path), [grid, grid], compression=compression)
        data = path.read_bytes()
        magic, version, major, minor = struct.unpack_from("<qIII", data)
        assert (magic, version, (major, minor)) == (0x56444220, 224, (11, 0)) and data[20] == 1
        assert data[21:57].decode("ascii").count("-") == 4
        reader = vdbfile._Reader(data)
        reader.header()
        (count,) = reader.unpack("<i")
        assert count == 2
        ends = []
        for n in range(count):
            assert reader.string() == f"density\x1e{n}" and reader.string() == "Tree_float_5_4_3"
            assert reader.string() == ""
            grid_pos, block_pos, end_pos = reader.unpack("<qqq")
            assert grid_pos == reader.pos and struct.unpack_from("<I", data, grid_pos)[0] == flags
            assert grid_pos < block_pos < end_pos
            ends.append(end_pos)
            reader.pos = end_pos
        assert ends[-1] == len(data)
    sizes = {c: os.path.getsize(tmp_path / f"{c}.vdb") for c in vdbfile.COMPRESSIONS}
    assert sizes["zip"] < sizes["active"] <= sizes["none"]


def test_blosc_and_broken_files_are_refused_clearly(builtin, tmp_path):
    volume = scan()
    path = tmp_path / "scan.vdb"
    vdb.write_vdb(volume, path)
    data = bytearray(path.read_bytes())
    grid = vdbfile.readAllGridMetadata(str(path))[0]
    assert grid.name == "density"
    reader = vdbfile._Reader(bytes(data))
    reader.header()
    reader.unpack("<i")
    reader.string(), reader.string(), reader.string()
    grid_pos = reader.unpack("<qqq")[0]
    struct.pack_into("<I", data, grid_pos, vdbfile.COMPRESS_BLOSC | vdbfile.COMPRESS_ACTIVE_MASK)
    blosc = tmp_path / "blosc.vdb"
    blosc.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="Blosc-compressed; reading it needs Blender 4.4"):
        vdbfile.readAll(str(blosc))
    with pytest.raises(VolumeReadError, match="Blosc"):
        vdb.read_vdb(blosc)
    assert vdbfile.readAllGridMetadata(str(blosc))[0].metadata["content_hash"] == grid.metadata["content_hash"]
    truncated = tmp_path / "truncated.vdb"
    truncated.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(ValueError, match="truncated"):
        vdbfile.readAll(str(truncated))
    with pytest.raises(VolumeReadError):
        vdb.read_vdb(truncated)


def test_writes_256_cubed_in_seconds(tmp_path):
    values = np.random.default_rng(0).random((256, 256, 256), dtype=np.float32)
    started = time.perf_counter()
    grid = vdbfile.FloatGrid(0.0)
    grid.copyFromArray(values)
    grid.prune(0.0)
    vdbfile.write(str(tmp_path / "big.vdb"), [grid])
    seconds = time.perf_counter() - started
    assert grid.leafCount() == 32**3
    assert seconds < 20, f"writing a 256³ grid took {seconds:.1f} s"  # ~2–3 s here; a per-voxel loop takes minutes
    back = vdbfile.readAll(str(tmp_path / "big.vdb"))[0][0]
    out = np.empty_like(values)
    back.copyToArray(out)
    np.testing.assert_array_equal(out, values)


# ---------------------------------------------------------------------------------------------------------------
# Against the compiled module


def test_same_tree_as_the_compiled_module(real):
    rng = np.random.default_rng(1)
    for case in range(24):
        vector = case % 4 == 3
        shape = tuple(int(v) for v in rng.integers(1, 36, 3))
        ijk = tuple(int(v) for v in rng.integers(-20, 20, 3)) if case % 3 else (0, 0, 0)
        background = 0.0 if vector else float(rng.choice([0.0, 0.25, -1.0]))
        tolerance = float(rng.choice([0.0, 0.0, 0.1]))
        values = rng.random(shape + ((3,) if vector else ()), dtype=np.float32)
        kind = case % 6
        if kind in (1, 2):
            values[values < 0.7] = background
        if kind == 2:
            values[:, : shape[1] // 2] = 0.5
        if kind == 3:
            values[...] = 0.5
        if kind == 4:
            values[values > 0.9] = np.nan
        if kind == 5:
            values = np.round(values * 3) / 3
        if vector:
            theirs, ours, tol = real.Vec3SGrid(), vdbfile.Vec3SGrid(), (tolerance,) * 3
        else:
            theirs, ours, tol = real.FloatGrid(background), vdbfile.FloatGrid(background), tolerance
        for grid in (theirs, ours):
            grid.copyFromArray(values, ijk=ijk, tolerance=tol)
        low, shape_out = np.array(ijk) - 9, tuple(np.array(shape) + 18)
        for stage in ("copy", "prune", "set"):
            for grid in (theirs, ours):
                if stage == "prune":
                    grid.prune(tol)
                if stage == "set":
                    accessor = grid.getAccessor()
                    for p in [ijk, tuple(np.array(ijk) + np.array(shape) - 1), (500, 3, -7)]:
                        accessor.setValueOn(p, (1.5, 2.5, 3.5) if vector else 1.5)
                    accessor.setValueOff(ijk)
            assert summary(ours) == summary(theirs), (case, stage)
            np.testing.assert_array_equal(dense(ours, low, shape_out), dense(theirs, low, shape_out))
            _, active = ours._tree.dense_region(low, shape_out)
            np.testing.assert_array_equal(active, active_mask_of_real(theirs, low, shape_out))
    for rows in (
        [[0.3, 0, 0, 0], [0, 0.3, 0, 0], [0, 0, 0.3, 0], [1e5, -3, 0.1, 1]],
        [[0.3, 1e-17, 0, 0], [0, 0.7, 0, 0], [0, 0, 0.3, 0], [0, 0, 0, 1]],
        rotation((1, 1, 0), 30).tolist(),
    ):
        if len(rows) == 3:
            rows = [row + [0.0] for row in rows] + [[4.0, 5.0, 6.0, 1.0]]
        ours, theirs = vdbfile.createLinearTransform(rows), real.createLinearTransform(rows)
        assert ours.typeName == theirs.typeName
        for ijk in [(1, 2, 3), (-100, 7, 0.5)]:
            assert ours.indexToWorld(ijk) == theirs.indexToWorld(ijk)


@pytest.mark.parametrize("compression", ["active", "zip", "none"])
def test_compiled_module_reads_our_files_as_its_own(real, tmp_path, monkeypatch, compression):
    quiet(real)
    monkeypatch.setattr(vdbfile, "DEFAULT_COMPRESSION", compression)
    volume = scan(mirrored=True)
    monkeypatch.setenv(_deps.VDB_ENV, "builtin")
    ours_report, _ = rich_write(tmp_path / "ours.vdb", volume)
    monkeypatch.setenv(_deps.VDB_ENV, "openvdb")
    theirs_report, _ = rich_write(tmp_path / "theirs.vdb", volume)
    for key in ("active_voxel_count", "mem_bytes", "grid_names", "content_hash", "nan_count"):
        assert ours_report[key] == theirs_report[key]
    ours, ours_file = real.readAll(str(tmp_path / "ours.vdb"))
    theirs, theirs_file = real.readAll(str(tmp_path / "theirs.vdb"))
    assert ours_file == theirs_file == {}
    for grid in ours + theirs:
        del grid["file_compression"]  # "blosc + active values" in theirs
    assert_same_grids(ours, theirs)
    a, b = vdb.read_vdb_grids(tmp_path / "ours.vdb"), vdb.read_vdb_grids(tmp_path / "theirs.vdb")
    for name in a:
        np.testing.assert_array_equal(a[name].data, b[name].data)
        np.testing.assert_array_equal(a[name].affine, b[name].affine)


def real_grids(real):
    """Grids of every kind the compiled module writes: tiles, a sparse float grid, half floats, vectors,
    an unnamed grid and twins, an empty grid, several transforms and metadata types."""
    rng = np.random.default_rng(3)
    values = rng.random((40, 30, 20), dtype=np.float32)
    values[values < 0.5] = 0
    values[:16, :16, :8] = 0.75
    values[30:, 20:, 10:] = 0.25
    dense_grid = real.FloatGrid(0.0)
    dense_grid.copyFromArray(values, ijk=(-5, 3, -130))
    dense_grid.name = "density"
    dense_grid["shape"] = (40, 30, 20)
    dense_grid["note"] = "x"
    dense_grid["flag"] = True
    dense_grid["count"] = 2**35
    dense_grid.transform = real.createLinearTransform([[0, 0.5, 0, 0], [0.5, 0, 0, 0], [0, 0, 2, 0], [1, 2, 3, 1]])
    half = real.FloatGrid(-1.0)
    smooth = np.linspace(-3, 3, 12**3, dtype=np.float32).reshape(12, 12, 12)
    half.copyFromArray(smooth)
    half.saveFloatAsHalf = True
    half.name = "half"
    half.transform = real.createLinearTransform([[0.1, 0, 0, 0], [0, 0.2, 0, 0], [0, 0, 0.3, 0], [0, 0, 0, 1]])
    vectors = real.Vec3SGrid()
    vectors.copyFromArray(rng.normal(size=(9, 17, 9, 3)).astype(np.float32))
    twin_a, twin_b, empty = real.Int32Grid(2), real.DoubleGrid(0.5), real.FloatGrid()
    twin_a.name = twin_b.name = "twin"
    twin_a.getAccessor().setValueOn((1000, -1000, 5), 7)
    twin_b.copyFromArray(rng.random((10, 9, 8)))
    empty.name = "empty"
    return [dense_grid, half, vectors, twin_a, twin_b, empty]


def without(grids, key):
    for grid in grids:
        if key in grid:
            del grid[key]
    return grids


def test_we_read_compiled_module_files(real, tmp_path, monkeypatch):
    quiet(real)
    monkeypatch.setenv("OPENVDB_DISABLE_DELAYED_LOAD", "1")  # transcoded files keep Blosc chunk sizes there
    grids = real_grids(real)
    path = str(tmp_path / "real.vdb")
    real.write(path, grids=grids, metadata={"who": "openvdb", "n": 3})
    theirs, theirs_file = real.readAll(path)
    assert [g.name for g in theirs] == ["", "density", "empty", "half", "twin", "twin"]  # sorted by name
    assert theirs[3].metadata["file_compression"] == "blosc + active values" and theirs[3].saveFloatAsHalf
    with pytest.raises(ValueError, match="Blosc-compressed; reading it needs Blender 4.4"):
        vdbfile.readAll(path)  # the compiled module's default: refused, clearly
    metadata_only = vdbfile.readAllGridMetadata(path)
    assert [typed(g.metadata) for g in metadata_only] == [typed(g.metadata) for g in theirs]
    ours, _ = read_blosc(path)  # our parser on their bytes (Blosc decoded by the test)
    assert_same_grids(ours, theirs)
    assert ours[3].valueTypeName == "float" and ours[3].saveFloatAsHalf
    without(theirs, "file_compression")
    for name, flags in (("zip", vdbfile.COMPRESS_ZIP), ("none", vdbfile.COMPRESS_NONE)):
        target = transcode(path, str(tmp_path / f"real-{name}.vdb"), flags)
        with open(target, "rb") as handle:
            reader = RecordingReader(handle.read())
        reader.header()
        reader.grids()
        assert reader.chunks == []  # no Blosc chunk left
        assert {struct.unpack_from("<I", reader.data, p)[0] for p in reader.grid_starts} == {
            flags | vdbfile.COMPRESS_ACTIVE_MASK
        }
        again, again_file = real.readAll(target)  # the transcoded file is a valid file of that compression …
        assert_same_grids(without(again, "file_compression"), theirs)
        ours, ours_file = vdbfile.readAll(target)  # … and the built-in reader reads it
        assert ours_file == theirs_file == again_file == {"who": "openvdb", "n": 3}
        assert_same_grids(without(ours, "file_compression"), theirs)


def test_blender_style_volume_written_both_ways_reads_the_same_everywhere(real, tmp_path, monkeypatch):
    """read_vdb of each writer's file, by each module, gives the same Volume."""
    quiet(real)
    volume = scan()
    mask = blob_mask(volume.data.shape)
    paths = {}
    for choice in ("builtin", "openvdb"):
        monkeypatch.setenv(_deps.VDB_ENV, choice)
        paths[choice] = tmp_path / f"{choice}.vdb"
        vdb.write_vdb(volume, paths[choice], active_mask=mask, keep_bounds=True)
    monkeypatch.setenv(_deps.VDB_ENV, "builtin")
    with pytest.raises(VolumeReadError, match="Blosc"):
        vdb.read_vdb(paths["openvdb"])  # the compiled module's (Blosc) file: refused by the built-in reader
    ours = vdb.read_vdb(paths["builtin"])
    monkeypatch.setenv(_deps.VDB_ENV, "openvdb")
    for path in paths.values():
        other = vdb.read_vdb(path)
        np.testing.assert_array_equal(other.data, ours.data)
        np.testing.assert_array_equal(other.affine, ours.affine)
        assert other.metadata["content_hash"] == ours.metadata["content_hash"]


def test_a_blosc_file_is_checked_before_openvdb_reads_it(real, tmp_path):
    """OpenVDB's reader allocates what a Blosc chunk's header claims: a file whose chunk claims 1 GiB for a leaf of
    2 kB is refused by the built-in structure check first (each chunk's sizes against its leaf and the bytes
    stored), while an intact Blosc file passes and reads as before."""
    grid = real.FloatGrid()
    grid.copyFromArray(np.random.default_rng(2).random((20, 20, 20)).astype(np.float32))
    grid.name = "density"
    path = tmp_path / "blosc.vdb"
    real.write(str(path), grids=[grid])  # OpenVDB writes Blosc
    vdbfile.check_blosc_structure(str(path))
    np.testing.assert_array_equal(vdb.read_vdb(path, untrusted=True).data.shape, (20, 20, 20))
    _, reader = read_blosc(str(path))
    start, _, _ = reader.chunks[0]
    data = bytearray(path.read_bytes())
    struct.pack_into("<I", data, start + 8 + 4, 1 << 30)  # (after its int64 size) the header's nbytes: 1 GiB
    bad = tmp_path / "claims.vdb"
    bad.write_bytes(bytes(data))
    with pytest.raises(vdbfile.CorruptFile, match="Blosc chunk claiming 1073741824 bytes"):
        vdbfile.check_blosc_structure(str(bad))
    with pytest.raises(VolumeReadError, match="Blosc chunk claiming"):
        vdb.read_vdb_file(bad)
