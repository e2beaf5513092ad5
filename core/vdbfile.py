"""A pure-Python (numpy) OpenVDB file writer and reader: the part of the OpenVDB Python API that core/vdb.py uses.

core/_deps.openvdb() returns this module when neither ``openvdb`` (Blender 4.4+) nor ``pyopenvdb`` can be
imported, e.g. in the bpy 4.2 LTS wheel, whose Blender still renders .vdb files through its own C++ OpenVDB.
It needs numpy and the standard library only (no bpy, no compiled code).

What it implements, with the semantics of OpenVDB 11–13 (checked against the real module, see
tests/core/test_vdbfile.py):

* Grids ``FloatGrid``, ``DoubleGrid``, ``Int32Grid``, ``Int64Grid``, ``BoolGrid``, ``Vec3SGrid``,
  ``Vec3DGrid``, ``Vec3IGrid`` with ``copyFromArray(array, ijk=, tolerance=)`` (voxels within ``tolerance``
  of the background become inactive and take the background value; constant 8³ blocks become tiles, tiles
  are merged upwards as ``tools::copyFromDense`` does), ``copyToArray``, ``prune``, ``getAccessor()``
  (``getValue``, ``setValueOn``, ``setValueOff``, ``isValueOn``, ``probeValue``), metadata by item and
  ``.metadata``, ``name``, ``transform``, ``background``, ``valueTypeName``, ``activeVoxelCount``,
  ``evalActiveVoxelBoundingBox``, ``memUsage`` (the real module's byte counts), ``leafCount``,
  ``nonLeafCount``.
* The tree ``Tree_<type>_5_4_3``: root → 32³ internal nodes → 16³ internal nodes → 8³ leaves, child and
  value masks, tiles at every level; stored as arrays (leaf origins, values (N, 512), masks (N, 512)
  and tiles per level), so building, writing and reading are vectorised (no Python loop per voxel).
* Transforms from ``createLinearTransform(matrix_rows)`` (row-vector convention, simplified to the map
  type OpenVDB picks: UniformScaleMap, ScaleMap, (Uniform)ScaleTranslateMap or AffineMap) and
  ``createLinearTransform(voxel_size)``, with ``indexToWorld``/``worldToIndex``/``voxelSize``.
* Metadata typed as the real module types it: str → string, bool, int → int32 or int64 (by range), float →
  double, tuples/lists of 2–4 numbers → vec2d/3d/4d. ``grid[key] = value`` (what core/vdb uses) rounds a
  float to single precision first and stores a tuple of 3 ints as vec3d (read back as floats), as the real
  module's setter does; ``grid.metadata = {…}``, ``updateMetadata`` and file metadata keep doubles and store
  int tuples as vec3i. Reading also gives float, vec2i/3i/4i, vec2s/3s/4s and mat4s/mat4d. numpy scalars are
  stored as the Python value they equal.
* ``write(path, grids, metadata=None, compression=...)``: file format 224 (what OpenVDB 6.1–12 write and
  Blender 4.2's OpenVDB 11 reads without a warning), grid offsets, the grid statistics metadata the real
  writer adds (file_bbox_min/max, file_mem_bytes, file_voxel_count, file_compression), active-mask
  compression and optionally zlib ("zip"). Never Blosc.
* ``readAll``, ``read``, ``readAllGridMetadata``, ``readGridMetadata``, ``readMetadata``: files of format
  222–225 that are uncompressed or zip-compressed (every file this writer writes; files of the real
  module only if written without Blosc), half-float grids included. A Blosc-compressed grid raises
  ValueError (:data:`BLOSC_MESSAGE`); its metadata can still be read.

Not implemented: Blosc, frustum transforms (read, but indexToWorld raises), point and mask grids (read
as metadata-only grids whose valueTypeName names their type), grid instancing on write, iterators and
the tools (level sets, meshing, combine, …).
"""

import mmap
import os
import struct
import uuid
import zlib

import numpy as np

FILE_FORMAT_VERSION = 224
"""The file format version written (OPENVDB_FILE_VERSION_MULTIPASS_IO; OpenVDB 13 writes 225, HALF_GRID)."""
LIBRARY_VERSION = (11, 0, 0)
"""The OpenVDB library version stamped in written files (Blender 4.2's OpenVDB, which writes format 224)."""
MIN_READ_VERSION = 222
"""Oldest file format read (NODE_MASK_COMPRESSION, OpenVDB 3); newer than 225 is read as 225 (OpenVDB warns)."""

COMPRESS_NONE, COMPRESS_ZIP, COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC = 0, 0x1, 0x2, 0x4
COMPRESSIONS = {"none": COMPRESS_NONE, "active": COMPRESS_ACTIVE_MASK, "zip": COMPRESS_ZIP | COMPRESS_ACTIVE_MASK}
DEFAULT_COMPRESSION = "active"
"""Active-mask compression without zlib: zlib per 8³ leaf costs several times the rest of a write (a dense
256³ float grid: ~1 s without, ~6 s with zip on a slow core) for files 1–2× smaller; pass compression="zip"
to write() for smaller files."""
ZIP_LEVEL = 1
"""zlib level of written zip chunks (OpenVDB writes 6; any level reads the same, 1 is faster)."""

BLOSC_MESSAGE = (
    "this .vdb is Blosc-compressed; reading it needs Blender 4.4+ (its openvdb module) or another "
    "OpenVDB Python module (openvdb / pyopenvdb): the built-in reader (core/vdbfile) reads "
    "uncompressed and zip-compressed files only"
)

_MAGIC = 0x56444220
_HALF_SUFFIX = "_HalfFloat"
_SEP = "\x1e"  # GridDescriptor's unique-name separator
_INT_MAX, _INT_MIN = 2**31 - 1, -(2**31)

# The 5_4_3 tree: 8³ leaves, 16³ internal nodes (level 1) of leaves, 32³ internal nodes (level 2), a root map.
_LEAF_SIZE = 512
_TILE_LOG2 = {1: 3, 2: 7, 3: 12}  # a tile of level L (an entry of a level-L node) covers 2**_TILE_LOG2[L] voxels
_NODE_LOG2 = {1: 7, 2: 12}  # an internal node of level L covers 2**_NODE_LOG2[L] voxels
_NODE_DIM_LOG2 = {1: 4, 2: 5}  # …as 16³ or 32³ entries
_NODE_SIZE = {1: 4096, 2: 32768}


class BloscCompressed(ValueError):
    """A grid compressed with Blosc, which this reader does not decode (:data:`BLOSC_MESSAGE`)."""


class CorruptFile(ValueError):
    """A .vdb file whose sizes point past its end or whose structure is not OpenVDB's (the reader checks every
    count against the bytes there are before it allocates)."""


class _ValueType:
    """One grid value type: its name in tree type names, numpy dtype and number of components."""

    def __init__(self, token, dtype, components, half=None):
        self.token = token
        self.dtype = np.dtype(dtype)
        self.components = components
        self.shape = () if components == 1 else (components,)
        self.itemsize = self.dtype.itemsize * components
        self.half = np.dtype(half) if half else None
        self.is_bool = self.dtype == np.bool_
        self.is_float = self.dtype.kind == "f"

    def array(self, value):
        """value as an array of this type (shape () or (components,))."""
        if value is None:
            return np.zeros(self.shape, self.dtype)
        result = np.asarray(value, dtype=np.float64 if self.is_float else None)
        if result.shape != self.shape:
            result = np.broadcast_to(result, self.shape) if result.ndim == 0 else result
        if result.shape != self.shape:
            raise TypeError(f"a {self.token} value needs {self.components} component(s), got {value!r}")
        return np.array(result, dtype=self.dtype)

    def python(self, value):
        value = np.asarray(value)
        if self.components > 1:
            return tuple(_python_scalar(v) for v in value.tolist())
        return _python_scalar(value.item())

    def memory(self):
        """(grid base, leaf, 16³ node, 32³ node) bytes as the real module's memUsage counts them."""
        union = max(8, -(-self.itemsize // 8) * 8)  # an internal node's table entry: value or child pointer
        leaf = 144 if self.is_bool else _LEAF_SIZE * self.itemsize + 96
        return 1288 + 2 * union, leaf, 4096 * union + 1036, 32768 * union + 8204


def _python_scalar(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    return float(value)


_VALUE_TYPES = {
    t.token: t
    for t in (
        _ValueType("float", "<f4", 1, "<f2"),
        _ValueType("double", "<f8", 1, "<f2"),
        _ValueType("int32", "<i4", 1),
        _ValueType("int64", "<i8", 1),
        _ValueType("bool", "?", 1),
        _ValueType("vec3s", "<f4", 3, "<f2"),
        _ValueType("vec3d", "<f8", 3, "<f2"),
        _ValueType("vec3i", "<i4", 3),
        _ValueType("half", "<f2", 1, "<f2"),
    )
}


# ---------------------------------------------------------------------------------------------------------------
# Transforms


class Transform:
    """A linear OpenVDB transform: world = (i, j, k, 1) @ matrix (OpenVDB's row-vector convention)."""

    def __init__(self, map_type="UniformScaleMap", matrix=None, frustum=None):
        self._type = map_type
        self._matrix = np.eye(4) if matrix is None else np.array(matrix, dtype=np.float64)
        self._frustum = frustum  # raw bytes of a NonlinearFrustumMap (read only)

    @property
    def typeName(self):
        return self._type

    @property
    def isLinear(self):
        return self._frustum is None

    @property
    def matrix(self):
        """The 4×4 row-vector matrix (a copy)."""
        return self._matrix.copy()

    def _scale_translation(self):
        m = self._matrix
        return np.array([m[0, 0], m[1, 1], m[2, 2]]), m[3, :3].copy()

    def _apply(self, xyz):
        if self._frustum is not None:
            raise NotImplementedError("the built-in OpenVDB module does not evaluate frustum transforms")
        xyz = np.asarray(xyz, dtype=np.float64)
        if self._type in ("AffineMap", "UnitaryMap"):
            m = self._matrix
            return ((xyz[..., 0:1] * m[0, :3] + xyz[..., 1:2] * m[1, :3]) + xyz[..., 2:3] * m[2, :3]) + m[3, :3]
        scale, translation = self._scale_translation()
        if self._type in ("ScaleMap", "UniformScaleMap"):
            return xyz * scale
        if self._type == "TranslationMap":
            return xyz + translation
        return xyz * scale + translation

    def indexToWorld(self, xyz):
        return tuple(float(v) for v in self._apply(xyz))

    def worldToIndex(self, xyz):
        xyz = np.asarray(xyz, dtype=np.float64)
        if self._frustum is not None:
            raise NotImplementedError("the built-in OpenVDB module does not evaluate frustum transforms")
        if self._type in ("AffineMap", "UnitaryMap"):
            result = np.append(xyz, 1.0) @ np.linalg.inv(self._matrix)
            return tuple(float(v) for v in result[:3])
        scale, translation = self._scale_translation()
        return tuple(float(v) for v in (xyz - translation) / scale)

    def voxelSize(self):
        if self._type in ("AffineMap", "UnitaryMap"):
            origin = self._apply(np.zeros(3))
            return tuple(float(np.linalg.norm(self._apply(np.eye(3)[axis]) - origin)) for axis in range(3))
        scale, _ = self._scale_translation()
        return tuple(float(abs(v)) for v in scale)

    def voxelVolume(self):
        return float(np.prod(self.voxelSize()))

    def deepCopy(self):
        return Transform(self._type, self._matrix, self._frustum)

    def info(self):
        return f"{self._type}\nindex to world:\n{self._matrix}"

    def __eq__(self, other):
        return (
            isinstance(other, Transform)
            and self._frustum == other._frustum
            and np.allclose(self._matrix, other._matrix, rtol=0, atol=1e-15)
        )

    def __repr__(self):
        return f"<vdbfile.Transform {self._type} {self._matrix.tolist()}>"

    # serialisation -------------------------------------------------------------------------------------------
    def _payload(self):
        if self._frustum is not None:
            return self._frustum
        if self._type in ("AffineMap", "UnitaryMap"):
            return self._matrix.astype("<f8").tobytes()
        scale, translation = self._scale_translation()
        if self._type == "TranslationMap":
            return translation.astype("<f8").tobytes()
        inverse = 1.0 / scale
        scale_part = np.concatenate([scale, np.abs(scale), inverse, inverse * inverse, inverse / 2])
        if self._type in ("ScaleMap", "UniformScaleMap"):
            return scale_part.astype("<f8").tobytes()
        return np.concatenate([translation, scale_part]).astype("<f8").tobytes()


def _map_from_matrix(matrix):
    """The Transform OpenVDB makes of a 4×4 row-vector matrix (math::simplify of an AffineMap)."""
    m = np.array(matrix, dtype=np.float64)
    if m[0, 3] != 0 or m[1, 3] != 0 or m[2, 3] != 0 or m[3, 3] != 1:
        raise ArithmeticError("Tried to initialize an affine transform from a non-affine 4x4 matrix")
    if abs(np.linalg.det(m[:3, :3])) < 3e-15:
        raise ArithmeticError("Tried to initialize an affine transform from a nearly singular matrix")
    off4 = np.abs(m - np.diag(np.diag(m))).sum()
    off3 = np.abs(m[:3, :3] - np.diag(np.diag(m[:3, :3]))).sum()
    ones = ((m[0, :3] + m[1, :3]) + m[2, :3]) + m[3, :3]  # (1, 1, 1) @ m, summed in OpenVDB's order
    if off4 <= 1e-15 or off3 <= 1e-15:
        translation = m[3, :3].copy() if off4 > 1e-15 else np.zeros(3)
        scale = ones - translation if off4 > 1e-15 else ones
        uniform = abs(scale[0] - scale[1]) <= 1e-15 and abs(scale[0] - scale[2]) <= 1e-15
        if uniform:
            scale = np.full(3, scale[0])
        if abs(scale[0] * scale[1] * scale[2]) < 3e-15:
            raise ArithmeticError("Non-zero scale values required")
        result = np.eye(4)
        result[[0, 1, 2], [0, 1, 2]] = scale
        result[3, :3] = translation
        if off4 <= 1e-15:
            return Transform("UniformScaleMap" if uniform else "ScaleMap", result)
        return Transform("UniformScaleTranslateMap" if uniform else "ScaleTranslateMap", result)
    return Transform("AffineMap", m)


def createLinearTransform(matrix=1.0, voxelSize=None):
    """A linear transform from a 4×4 sequence of rows (row-vector convention) or from a voxel size."""
    if voxelSize is not None:
        matrix = voxelSize
    if isinstance(matrix, (int, float, np.integer, np.floating)):
        size = float(matrix)
        if abs(size**3) < 3e-15:
            raise ArithmeticError("Non-zero scale values required")
        return Transform("UniformScaleMap", np.diag([size, size, size, 1.0]))
    try:
        rows = [[float(v) for v in row] for row in matrix]
    except (TypeError, ValueError):
        raise ValueError("expected a 4 x 4 sequence of numeric values") from None
    if len(rows) != 4 or any(len(row) != 4 for row in rows):
        raise ValueError("expected a 4 x 4 sequence of numeric values")
    return _map_from_matrix(rows)


# ---------------------------------------------------------------------------------------------------------------
# Metadata: kept as {name: (type name, Python value)} so values read from a file keep their type on rewrite.

_META_FORMATS = {
    "bool": "<?",
    "int32": "<i",
    "int64": "<q",
    "float": "<f",
    "double": "<d",
    "vec2i": "<2i",
    "vec2s": "<2f",
    "vec2d": "<2d",
    "vec3i": "<3i",
    "vec3s": "<3f",
    "vec3d": "<3d",
    "vec4i": "<4i",
    "vec4s": "<4f",
    "vec4d": "<4d",
    "mat4s": "<16f",
    "mat4d": "<16d",
}


def _meta_from_python(value, item=False):
    """(type name, value) of a Python metadata value, typed as the real module types it.

    ``item`` is the path of ``grid[key] = value``: the real module's setter goes through a C++ variant that takes
    a Python float as a single-precision float (then stores it as double) and any tuple as floats (vec3d). The
    dict paths (``grid.metadata = …``, ``updateMetadata``, a file's metadata) keep doubles and store tuples of
    ints as vec2i/vec3i/vec4i.
    """
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str):
        return "string", value
    if isinstance(value, bool):
        return "bool", value
    if isinstance(value, int):
        if _INT_MIN <= value <= _INT_MAX:
            return "int32", value
        if -(2**63) <= value < 2**63:
            return "int64", value
        raise OverflowError(f"metadata integer {value} does not fit 64 bits")
    if isinstance(value, float):
        if item:
            with np.errstate(over="ignore"):
                value = float(np.float32(value))
        return "double", value
    if isinstance(value, (tuple, list)) and len(value) in (2, 3, 4):
        values = [v.item() if isinstance(v, np.generic) else v for v in value]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            if not item and all(isinstance(v, int) for v in values):
                if all(_INT_MIN <= v <= _INT_MAX for v in values):
                    return f"vec{len(values)}i", tuple(values)
            return f"vec{len(values)}d", tuple(float(v) for v in values)
    raise TypeError(f"metadata values must be str, bool, int, float or a tuple of 2–4 numbers, got {value!r}")


def _meta_bytes(type_name, value):
    if type_name == "string":
        return value.encode("utf-8")
    fmt = _META_FORMATS[type_name]
    if type_name.startswith("mat4"):
        return struct.pack(fmt, *[float(v) for row in value for v in row])
    if isinstance(value, tuple):
        return struct.pack(fmt, *value)
    return struct.pack(fmt, value)


def _meta_value(type_name, raw):
    if type_name == "string":
        return raw.decode("utf-8", errors="replace")
    values = struct.unpack(_META_FORMATS[type_name], raw)
    if type_name.startswith("mat4"):
        return tuple(tuple(values[r * 4 : (r + 1) * 4]) for r in range(4))
    return values if len(values) > 1 else values[0]


def _string(text):
    data = text.encode("utf-8") if isinstance(text, str) else text
    return struct.pack("<I", len(data)) + data


def _metamap_bytes(meta):
    parts = [struct.pack("<I", len(meta))]
    for name in sorted(meta):
        type_name, value = meta[name]
        payload = _meta_bytes(type_name, value)
        parts += [_string(name), _string(type_name), struct.pack("<I", len(payload)), payload]
    return b"".join(parts)


# ---------------------------------------------------------------------------------------------------------------
# The tree


class _Tiles:
    """Tiles of one tree level: origins (M, 3) int32, values (M,)+shape, active (M,) bool."""

    def __init__(self, vt, origins=None, values=None, active=None):
        self.origins = np.zeros((0, 3), np.int32) if origins is None else np.asarray(origins, np.int32).reshape(-1, 3)
        self.values = (
            np.zeros((0,) + vt.shape, vt.dtype)
            if values is None
            else np.asarray(values, vt.dtype).reshape((-1,) + vt.shape)
        )
        self.active = np.zeros(0, bool) if active is None else np.asarray(active, bool).reshape(-1)

    def __len__(self):
        return len(self.active)

    def select(self, keep, vt):
        return _Tiles(vt, self.origins[keep], self.values[keep], self.active[keep])

    def extend(self, vt, origins, values, active):
        return _Tiles(
            vt,
            np.concatenate([self.origins, np.asarray(origins, np.int32).reshape(-1, 3)]),
            np.concatenate([self.values, np.asarray(values, vt.dtype).reshape((-1,) + vt.shape)]),
            np.concatenate([self.active, np.asarray(active, bool).reshape(-1)]),
        )


def _equal(a, b, vt):
    """Exact equality (math::isExactlyEqual), all components."""
    result = a == b
    return result.all(axis=-1) if vt.components > 1 else result


def _approx(a, b, tolerance, vt):
    """math::isApproxEqual(a, b, tolerance): no component differs by more than tolerance, computed in the value
    type as OpenVDB does (a NaN difference counts as equal)."""
    if vt.is_bool:
        return _equal(a, b, vt)
    differs = _differs(a, b, tolerance, vt)
    return ~(differs.any(axis=-1) if vt.components > 1 else differs)


def _differs(a, b, tolerance, vt):
    """Per component: |a − b| > tolerance in the value type (NaN differences are not)."""
    tol = np.asarray(tolerance, vt.dtype if vt.is_float else np.int64)
    if not np.any(tol):  # |a − b| > 0 ⇔ a ≠ b and neither is NaN (inf − inf is NaN): no float temporaries
        differs = np.not_equal(a, b)
        if vt.is_float:
            differs &= ~np.isnan(a)
            if np.isnan(np.asarray(b)).any():
                differs &= ~np.isnan(b)
        return differs
    if vt.is_float:
        with np.errstate(invalid="ignore", over="ignore"):
            diff = np.subtract(a, b, dtype=vt.dtype)
            np.abs(diff, out=diff)
            return diff > tol
    return np.abs(np.subtract(a, b, dtype=np.int64)) > tol


def _rows_key(origins, shift):
    return np.right_shift(origins.astype(np.int64), shift)


def _pack_key(keys):
    """One sortable int64 per row of (N, 3) node keys (origin >> 7 or more: each |key| < 2**20)."""
    k = np.asarray(keys, np.int64).reshape(-1, 3) + (1 << 20)
    if k.size and (k.min() < 0 or k.max() >= 1 << 21):
        raise ValueError("voxel coordinates beyond ±2**27 are not supported by the built-in OpenVDB module")
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def _unpack_key(packed):
    mask = (1 << 21) - 1
    return np.stack([(packed >> 42) & mask, (packed >> 21) & mask, packed & mask], axis=1) - (1 << 20)


class _Tree:
    """A Tree_<type>_5_4_3 as arrays: leaves (origin, 512 values, 512-bit mask) and tiles of levels 1–3.

    Regions that hold neither a leaf nor a tile are inactive background, so inactive tiles whose value is
    exactly the background are never stored. Leaves may come in any order; writing sorts them.
    """

    def __init__(self, vt, background=None):
        self.vt = vt
        self.background = vt.array(background)
        self.origins = np.zeros((0, 3), np.int32)
        self.values = np.zeros((0, _LEAF_SIZE) + vt.shape, vt.dtype)
        self.masks = np.zeros((0, _LEAF_SIZE), bool)
        self.tiles = {level: _Tiles(vt) for level in (1, 2, 3)}
        self._index = None
        self._room = None

    # queries ---------------------------------------------------------------------------------------------------
    def empty(self):
        return len(self.origins) == 0 and not any(len(t) for t in self.tiles.values())

    def leaf_index(self):
        if self._index is None:
            self._index = {tuple(o): n for n, o in enumerate(self.origins.tolist())}
        return self._index

    def active_voxel_count(self):
        count = int(np.count_nonzero(self.masks))
        for level, tiles in self.tiles.items():
            count += int(np.count_nonzero(tiles.active)) << (3 * _TILE_LOG2[level])
        return count

    def active_bbox(self):
        lows, highs = [], []
        if len(self.origins):
            occupied = self.masks.reshape(-1, 8, 8, 8)
            has = occupied.any(axis=1)
            rows = np.flatnonzero(has.any(axis=(1, 2)))
            if len(rows):
                occupied = occupied[rows]
                per_axis = [occupied.any(axis=(2, 3)), occupied.any(axis=(1, 3)), occupied.any(axis=(1, 2))]
                first = np.stack([a.argmax(axis=1) for a in per_axis], axis=1)
                last = np.stack([7 - a[:, ::-1].argmax(axis=1) for a in per_axis], axis=1)
                origins = self.origins[rows].astype(np.int64)
                lows.append((origins + first).min(axis=0))
                highs.append((origins + last).max(axis=0))
        for level, tiles in self.tiles.items():
            if np.any(tiles.active):
                origins = tiles.origins[tiles.active].astype(np.int64)
                lows.append(origins.min(axis=0))
                highs.append(origins.max(axis=0) + (1 << _TILE_LOG2[level]) - 1)
        if not lows:
            return (_INT_MAX,) * 3, (_INT_MIN,) * 3
        return tuple(int(v) for v in np.min(lows, axis=0)), tuple(int(v) for v in np.max(highs, axis=0))

    def node_keys(self, level):
        """Unique keys (origin >> _NODE_LOG2[level], (M, 3) int64) of the internal nodes of a level that exist."""
        shift = _NODE_LOG2[level]
        parts = [_rows_key(self.origins, shift)]
        parts += [_rows_key(self.tiles[tile_level].origins, shift) for tile_level in range(1, level + 1)]
        packed = np.unique(np.concatenate([_pack_key(p) for p in parts]))
        return _unpack_key(packed)

    def leaf_count(self):
        return len(self.origins)

    def non_leaf_count(self):
        return 1 + len(self.node_keys(1)) + len(self.node_keys(2))

    def mem_usage(self):
        base, leaf, node1, node2 = self.vt.memory()
        return base + leaf * len(self.origins) + node1 * len(self.node_keys(1)) + node2 * len(self.node_keys(2))

    def covering_tile(self, ijk):
        """(level, row) of the tile holding voxel ijk, or None."""
        ijk = np.asarray(ijk, np.int64)
        for level, tiles in self.tiles.items():
            if len(tiles):
                mask = ~((1 << _TILE_LOG2[level]) - 1)
                rows = np.flatnonzero((tiles.origins == (ijk & mask)).all(axis=1))
                if len(rows):
                    return level, int(rows[0])
        return None

    def probe(self, ijk):
        origin = tuple(int(v) & ~7 for v in ijk)
        row = self.leaf_index().get(origin)
        if row is not None:
            offset = _leaf_offset(ijk)
            return self.values[row, offset], bool(self.masks[row, offset])
        found = self.covering_tile(ijk)
        if found is not None:
            tiles = self.tiles[found[0]]
            return tiles.values[found[1]], bool(tiles.active[found[1]])
        return self.background, False

    # edits -----------------------------------------------------------------------------------------------------
    def _set_leaves(self, origins, values, masks, count=None):
        """Hold these leaf arrays (the first ``count`` rows; the rest is room for leaves added one by one)."""
        count = len(origins) if count is None else count
        self._room = (origins, values, masks) if count < len(origins) else None
        self.origins, self.values, self.masks = origins[:count], values[:count], masks[:count]
        self._index = None

    def _add_leaves(self, origins, values, masks):
        origins = np.asarray(origins, np.int32).reshape(-1, 3)
        n, added = len(self.origins), len(origins)
        if not n:
            self._set_leaves(origins, values, masks)  # no copy into an empty tree
            return
        room = getattr(self, "_room", None)
        if room is None or n + added > len(room[0]):  # grow by an eighth: adding leaves one by one stays cheap
            size = n + added + max(16, n // 8)
            room = tuple(np.empty((size,) + a.shape[1:], a.dtype) for a in (self.origins, self.values, self.masks))
            for target, source in zip(room, (self.origins, self.values, self.masks)):
                target[:n] = source
        for target, source in zip(room, (origins, values, masks)):
            target[n : n + added] = source
        self._set_leaves(*room, count=n + added)

    def _keep_leaves(self, keep):
        self._set_leaves(self.origins[keep], self.values[keep], self.masks[keep])

    def _add_tiles(self, level, origins, values, active):
        """Add tiles, dropping inactive ones that equal the background (they are implicit)."""
        values = np.asarray(values, self.vt.dtype).reshape((-1,) + self.vt.shape)
        active = np.asarray(active, bool).reshape(-1)
        keep = active | ~_equal(values, self.background, self.vt)
        if np.any(keep):
            self.tiles[level] = self.tiles[level].extend(
                self.vt, np.asarray(origins).reshape(-1, 3)[keep], values[keep], active[keep]
            )

    def _split_tile(self, level, row):
        """Replace a tile of level ≥ 2 by the tiles of the level below (the child node OpenVDB would create)."""
        tiles = self.tiles[level]
        origin, value, active = tiles.origins[row].astype(np.int64), tiles.values[row], tiles.active[row]
        self.tiles[level] = tiles.select(np.arange(len(tiles)) != row, self.vt)
        step = 1 << _TILE_LOG2[level - 1]
        n = 1 << (_TILE_LOG2[level] - _TILE_LOG2[level - 1])
        grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
        self._add_tiles(
            level - 1,
            origin + grid * step,
            np.broadcast_to(value, (len(grid),) + self.vt.shape),
            np.full(len(grid), active),
        )

    def ensure_leaf(self, ijk):
        """The row of the leaf holding voxel ijk, made (from its tile, or background) if missing."""
        origin = tuple(int(v) & ~7 for v in ijk)
        row = self.leaf_index().get(origin)
        if row is not None:
            return row
        found = self.covering_tile(ijk)
        while found is not None and found[0] > 1:
            self._split_tile(*found)
            found = self.covering_tile(ijk)
        value, active = self.background, False
        if found is not None:
            tiles = self.tiles[1]
            value, active = tiles.values[found[1]], bool(tiles.active[found[1]])
            self.tiles[1] = tiles.select(np.arange(len(tiles)) != found[1], self.vt)
        self._add_leaves(
            [origin], np.broadcast_to(value, (1, _LEAF_SIZE) + self.vt.shape).copy(), np.full((1, _LEAF_SIZE), active)
        )
        return len(self.origins) - 1

    def set_voxel(self, ijk, value, active):
        """setValueOn/Off: value None keeps the voxel's value."""
        current, current_active = self.probe(ijk)
        if value is not None:
            value = self.vt.array(value)
        if current_active == active and (value is None or bool(np.all(value == current))):
            return  # nothing changes (OpenVDB does not split a tile for it either)
        row = self.ensure_leaf(ijk)
        offset = _leaf_offset(ijk)
        if value is not None:
            self.values[row, offset] = value
        self.masks[row, offset] = active

    # dense arrays ----------------------------------------------------------------------------------------------
    def copy_from_dense(self, array, origin, tolerance):
        """tools::copyFromDense: voxels within tolerance of the background become inactive background, the
        others active; constant 8³ blocks become tiles, merged upwards (pruneTiles)."""
        vt = self.vt
        array = np.asarray(array)
        ndim = 3 + (vt.components > 1)
        if array.ndim != ndim or (ndim == 4 and array.shape[3] != 3):
            raise ValueError(f"Expected array with ndim = {ndim}, found array with ndim = {array.ndim}")
        if array.dtype.kind not in "fiub":
            raise TypeError(f"copyFromArray needs a numeric array, got {array.dtype}")
        shape = np.array(array.shape[:3], np.int64)
        if np.any(shape == 0):
            return
        origin = np.array([int(v) for v in origin], np.int64)
        tol = vt.array(tolerance)
        lo = origin >> 3
        blocks = ((origin + shape - 1) >> 3) - lo + 1
        pad = origin - (lo << 3)
        padded_shape = tuple(int(b) * 8 for b in blocks)
        values = array.astype(vt.dtype, copy=False)
        inside = tuple(slice(int(p), int(p + s)) for p, s in zip(pad, shape))
        if not self.empty():  # merge with what is there: the region takes the array, its blocks' rest stays
            dense, active = self.dense_region(lo << 3, padded_shape)
            self._clear_blocks(lo, blocks)
            region_active = ~_approx(values, self.background, tol, vt)
            keep = region_active[..., None] if vt.components > 1 else region_active
            dense[inside] = np.where(keep, values, self.background)
            active[inside] = region_active
        elif np.all(pad == 0) and tuple(shape) == padded_shape:
            dense, active = values, None  # read only
        else:
            dense = np.empty(padded_shape + vt.shape, vt.dtype)
            dense[...] = self.background
            dense[inside] = values
            active = None
        del values
        if active is None:
            active = ~_approx(dense, self.background, tol, vt)
        bx, by, bz = (int(b) for b in blocks)
        view = dense.reshape((bx, 8, by, 8, bz, 8) + vt.shape)
        active = np.ascontiguousarray(active)
        act = active.reshape(bx, 8, by, 8, bz, 8)
        all_on, any_on = _blocks_all(active, blocks), ~_blocks_all(~active, blocks)
        first = view[:, 0, :, 0, :, 0]
        same = np.zeros(all_on.shape, bool)
        if all_on.any():  # a fully active block holds its own values (no NaN): constant if all are near the first
            near = ~_differs(view, first[:, None, :, None, :, None], tol, vt)
            same = _blocks_all(near.all(axis=-1) if vt.components > 1 else near, blocks)
        tile = all_on & same
        leaf = any_on & ~tile  # fully inactive blocks hold only the background: nothing to store
        count = int(np.count_nonzero(leaf))
        room = count + 16
        origins = np.empty((room, 3), np.int32)
        leaf_values = np.empty((room, _LEAF_SIZE) + vt.shape, vt.dtype)
        leaf_masks = np.empty((room, _LEAF_SIZE), bool)
        row = 0
        for ix in np.flatnonzero(leaf.any(axis=(1, 2))):  # one x slab of blocks at a time: small temporaries
            where = leaf[ix]
            n = int(np.count_nonzero(where))
            slab_values = view[ix].transpose((1, 3, 0, 2, 4) + tuple(range(5, 5 + len(vt.shape))))[where]
            slab_masks = act[ix].transpose(1, 3, 0, 2, 4)[where].reshape(n, _LEAF_SIZE)
            slab_values = slab_values.reshape((n, _LEAF_SIZE) + vt.shape)
            slab_values[~slab_masks] = self.background  # voxels near the background become it
            leaf_values[row : row + n], leaf_masks[row : row + n] = slab_values, slab_masks
            origins[row : row + n, 0] = (lo[0] + ix) << 3
            origins[row : row + n, 1:] = (np.argwhere(where) + lo[1:]) << 3
            row += n
        del dense, active, view, act
        if len(self.origins):  # merging: the leaves outside the array's blocks stay
            self._add_leaves(origins[:count], leaf_values[:count], leaf_masks[:count])
        else:
            self._set_leaves(origins, leaf_values, leaf_masks, count)
        if tile.any():
            tile_origins = ((np.argwhere(tile) + lo) << 3).astype(np.int32)
            self._add_tiles(1, tile_origins, first[tile], np.ones(len(tile_origins), bool))
        self.collapse(1, tol)
        self.collapse(2, tol)
        self.erase_background_root_tiles()

    def _clear_blocks(self, lo, blocks):
        """Remove leaves and level-1 tiles in the block range (higher tiles there are split first)."""
        low, high = lo << 3, (lo + blocks) << 3
        for level in (3, 2):
            while True:
                tiles = self.tiles[level]
                size = 1 << _TILE_LOG2[level]
                hit = np.flatnonzero(((tiles.origins < high) & (tiles.origins + size > low)).all(axis=1))
                if not len(hit):
                    break
                self._split_tile(level, int(hit[0]))
        inside = ((self.origins >= low) & (self.origins < high)).all(axis=1)
        self._keep_leaves(~inside)
        tiles = self.tiles[1]
        inside = ((tiles.origins >= low) & (tiles.origins < high)).all(axis=1)
        self.tiles[1] = tiles.select(~inside, self.vt)

    def dense_region(self, low, shape):
        """(values, active) of the voxels low … low + shape − 1, from leaves and tiles."""
        vt = self.vt
        low = np.array(low, np.int64)
        shape = tuple(int(s) for s in shape)
        high = low + shape
        block_lo = low >> 3
        block_hi = (high - 1) >> 3
        blocks = block_hi - block_lo + 1
        nb = int(np.prod(blocks))
        block_values = np.empty((nb, _LEAF_SIZE) + vt.shape, vt.dtype)
        block_values[...] = self.background
        block_active = np.zeros((nb, _LEAF_SIZE), bool)

        def block_rows(origins):
            b = (origins.astype(np.int64) >> 3) - block_lo
            inside = ((b >= 0) & (b < blocks)).all(axis=1)
            return inside, (b[inside, 0] * blocks[1] + b[inside, 1]) * blocks[2] + b[inside, 2]

        inside, rows = block_rows(self.origins)
        block_values[rows] = self.values[inside]
        block_active[rows] = self.masks[inside]
        tiles = self.tiles[1]
        inside, rows = block_rows(tiles.origins)
        block_values[rows] = tiles.values[inside][:, None]
        block_active[rows] = tiles.active[inside][:, None]
        values = _from_blocks(block_values, blocks, vt)
        del block_values
        active = _from_blocks(block_active, blocks, None)
        base = block_lo << 3
        for level in (2, 3):
            tiles = self.tiles[level]
            size = 1 << _TILE_LOG2[level]
            for origin, value, on in zip(tiles.origins.astype(np.int64), tiles.values, tiles.active):
                a = np.maximum(origin, base) - base
                b = np.minimum(origin + size, base + blocks * 8) - base
                if np.all(b > a):
                    region = tuple(slice(int(x), int(y)) for x, y in zip(a, b))
                    values[region] = value
                    active[region] = on
        crop = tuple(slice(int(a), int(a) + s) for a, s in zip(low - base, shape))
        return values[crop], active[crop]

    def fill(self, array, low):
        """copyToDense: array (nx, ny, nz[, c]) gets the values of voxels low … low + shape − 1, an x slab of
        blocks at a time (temporaries of one slab only)."""
        vt = self.vt
        low = np.array([int(v) for v in low], np.int64)
        shape = np.array(array.shape[:3], np.int64)
        if np.any(shape == 0):
            return
        high = low + shape
        block_lo = low >> 3
        blocks = ((high - 1) >> 3) - block_lo + 1
        by, bz = int(blocks[1]), int(blocks[2])
        array[...] = self.background

        def locate(origins):
            b = (origins.astype(np.int64) >> 3) - block_lo
            rows = np.flatnonzero(((b >= 0) & (b < blocks)).all(axis=1))
            return rows, b[rows]

        leaf_rows, leaf_blocks = locate(self.origins)
        tiles = self.tiles[1]
        tile_rows, tile_blocks = locate(tiles.origins)
        crop_y = slice(int(low[1] - (block_lo[1] << 3)), int(low[1] - (block_lo[1] << 3) + shape[1]))
        crop_z = slice(int(low[2] - (block_lo[2] << 3)), int(low[2] - (block_lo[2] << 3) + shape[2]))
        leaf_order, tile_order = np.argsort(leaf_blocks[:, 0], kind="stable"), np.argsort(tile_blocks[:, 0])
        leaf_x, tile_x = leaf_blocks[leaf_order, 0], tile_blocks[tile_order, 0]
        for ix in np.union1d(leaf_x, tile_x):
            slab = np.empty((by * bz, _LEAF_SIZE) + vt.shape, vt.dtype)
            slab[...] = self.background
            a, b = np.searchsorted(leaf_x, ix), np.searchsorted(leaf_x, ix, side="right")
            picked = leaf_order[a:b]
            slab[leaf_blocks[picked, 1] * bz + leaf_blocks[picked, 2]] = self.values[leaf_rows[picked]]
            a, b = np.searchsorted(tile_x, ix), np.searchsorted(tile_x, ix, side="right")
            picked = tile_order[a:b]
            slab[tile_blocks[picked, 1] * bz + tile_blocks[picked, 2]] = tiles.values[tile_rows[picked]][:, None]
            dense = _from_blocks(slab, (1, by, bz), vt)
            x0 = int(block_lo[0] + ix) << 3
            a, b = max(x0, int(low[0])), min(x0 + 8, int(high[0]))
            array[a - int(low[0]) : b - int(low[0])] = dense[a - x0 : b - x0, crop_y, crop_z]
        for level in (2, 3):
            tiles = self.tiles[level]
            size = 1 << _TILE_LOG2[level]
            for origin, value in zip(tiles.origins.astype(np.int64), tiles.values):
                a, b = np.maximum(origin, low) - low, np.minimum(origin + size, high) - low
                if np.all(b > a):
                    array[tuple(slice(int(x), int(y)) for x, y in zip(a, b))] = value

    # pruning ---------------------------------------------------------------------------------------------------
    def prune(self, tolerance):
        vt = self.vt
        tol = vt.array(tolerance)
        if len(self.origins):
            all_on, any_on = self.masks.all(axis=1), self.masks.any(axis=1)
            values = self.values
            if vt.is_bool:
                low = high = None
                constant = (values == values[:, :1]).all(axis=1)
            else:
                low, high = np.fmin.reduce(values, axis=1), np.fmax.reduce(values, axis=1)
                with np.errstate(invalid="ignore", over="ignore"):
                    spread = np.subtract(high, low, dtype=vt.dtype if vt.is_float else np.int64)
                constant = ~((spread > tol).any(axis=-1) if vt.components > 1 else spread > tol)
            constant &= all_on | ~any_on
            rows = np.flatnonzero(constant)
            if len(rows):
                if vt.is_bool or not np.any(tol):
                    median = values[rows, 0] if vt.is_bool else low[rows]
                    if vt.is_float:  # a leaf of NaN only keeps NaN
                        median = np.where(np.isnan(median), values[rows, 0], median)
                else:
                    median = np.partition(values[rows], (_LEAF_SIZE - 1) >> 1, axis=1)[:, (_LEAF_SIZE - 1) >> 1]
                origins = self.origins[rows]
                self._keep_leaves(~constant)
                self._add_tiles(1, origins, median, all_on[rows])
        self.collapse(1, tol)
        self.collapse(2, tol)
        self.erase_background_root_tiles()

    def collapse(self, level, tol):
        """Internal nodes of ``level`` with no children and constant entries (within tol) become tiles above."""
        vt = self.vt
        tiles = self.tiles[level]
        if not len(tiles):
            return
        shift = _NODE_LOG2[level]
        keys = _pack_key(_rows_key(tiles.origins, shift))
        busy = [_pack_key(_rows_key(self.origins, shift))]
        if level == 2:
            busy.append(_pack_key(_rows_key(self.tiles[1].origins, shift)))
        busy = np.unique(np.concatenate(busy))
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        unique, starts, counts = np.unique(sorted_keys, return_index=True, return_counts=True)
        free = ~np.isin(unique, busy)
        size = _NODE_SIZE[level]
        replaced = np.zeros(len(tiles), bool)
        new_origins, new_values, new_active = [], [], []
        for group in np.flatnonzero(free):
            rows = order[starts[group] : starts[group] + counts[group]]
            active = tiles.active[rows]
            full = counts[group] == size
            if not ((full and active.all()) or not active.any()):
                continue
            values = tiles.values[rows]
            if not full:
                values = np.concatenate([values, np.broadcast_to(self.background, (1,) + vt.shape)])
            if vt.is_bool:
                if not np.all(values == values[0]):
                    continue
                median = values[0]
            else:
                with np.errstate(invalid="ignore", over="ignore"):
                    spread = np.subtract(
                        np.fmax.reduce(values, axis=0),
                        np.fmin.reduce(values, axis=0),
                        dtype=vt.dtype if vt.is_float else np.int64,
                    )
                if np.any(spread > tol):
                    continue
                if np.any(tol):
                    table = tiles.values[rows]
                    if not full:
                        table = np.concatenate(
                            [table, np.broadcast_to(self.background, (size - len(rows),) + vt.shape)]
                        )
                    median = np.partition(table, (size - 1) >> 1, axis=0)[(size - 1) >> 1]
                else:
                    median = np.fmin.reduce(values, axis=0)
            replaced[rows] = True
            new_origins.append((tiles.origins[rows[0]].astype(np.int64) >> shift) << shift)
            new_values.append(median)
            new_active.append(bool(full and active.all()))
        if new_origins:
            self.tiles[level] = tiles.select(~replaced, vt)
            self._add_tiles(level + 1, np.array(new_origins), np.array(new_values), np.array(new_active))

    def erase_background_root_tiles(self):
        tiles = self.tiles[3]
        if len(tiles):
            background = ~tiles.active & _approx(
                tiles.values, self.background, 1e-8 if self.vt.is_float else 0, self.vt
            )
            self.tiles[3] = tiles.select(~background, self.vt)


_EIGHT_TRUE = np.frombuffer(bytes([1] * 8), np.uint64)[0]


def _blocks_all(flags, blocks):
    """(Bx, By, Bz): is ``flags`` (bool, shaped (8·Bx, 8·By, 8·Bz) or its 6-D block view) true over each 8³
    block? Eight booleans along z read as one uint64."""
    bx, by, bz = (int(b) for b in blocks)
    words = np.ascontiguousarray(flags).reshape(bx * 8, by * 8, bz * 8).view(np.uint64)
    return (words.reshape(bx, 8, by, 8, bz) == _EIGHT_TRUE).all(axis=(1, 3))


def _leaf_offset(ijk):
    return ((int(ijk[0]) & 7) << 6) | ((int(ijk[1]) & 7) << 3) | (int(ijk[2]) & 7)


def _from_blocks(block_values, blocks, vt):
    """(Bx·By·Bz, 512[, c]) blocks in leaf voxel order (x-major, z fastest) → the dense (8·Bx, 8·By, 8·Bz[, c])."""
    bx, by, bz = (int(b) for b in blocks)
    extra = () if vt is None else vt.shape
    view = block_values.reshape((bx, by, bz, 8, 8, 8) + extra)
    axes = (0, 3, 1, 4, 2, 5) + tuple(range(6, 6 + len(extra)))
    return np.ascontiguousarray(view.transpose(axes)).reshape((bx * 8, by * 8, bz * 8) + extra)


# ---------------------------------------------------------------------------------------------------------------
# Grids


class GridBase:
    """A grid: a tree, a transform and metadata (the grid's name is its 'name' metadata, as in OpenVDB)."""

    valueTypeName = None

    def __init__(self):
        self._meta = {}
        self._transform = Transform()

    # metadata --------------------------------------------------------------------------------------------------
    def __setitem__(self, key, value):
        if not isinstance(key, str):
            raise TypeError("Expected string as metadata name")
        if not key:
            raise ValueError("Metadata name cannot be an empty string")
        self._meta[key] = _meta_from_python(value, item=True)

    def __getitem__(self, key):
        return self._meta[key][1]

    def __delitem__(self, key):
        del self._meta[key]

    def __contains__(self, key):
        return key in self._meta

    def __iter__(self):
        return iter(sorted(self._meta))

    def iterkeys(self):
        return iter(self)

    @property
    def metadata(self):
        return {key: self._meta[key][1] for key in sorted(self._meta)}

    @metadata.setter
    def metadata(self, values):
        self._meta = {}
        self.updateMetadata(values)

    def updateMetadata(self, values):
        for key, value in dict(values).items():
            if not isinstance(key, str) or not key:
                raise TypeError("metadata names must be non-empty strings")
            self._meta[key] = _meta_from_python(value)

    @property
    def name(self):
        return self._meta.get("name", ("string", ""))[1]

    @name.setter
    def name(self, value):
        self._meta["name"] = ("string", str(value))

    @property
    def creator(self):
        return self._meta.get("creator", ("string", ""))[1]

    @creator.setter
    def creator(self, value):
        self._meta["creator"] = ("string", str(value))

    @property
    def gridClass(self):
        return self._meta.get("class", ("string", "unknown"))[1]

    @gridClass.setter
    def gridClass(self, value):
        self._meta["class"] = ("string", str(value))

    @property
    def saveFloatAsHalf(self):
        return bool(self._meta.get("is_saved_as_half_float", ("bool", False))[1])

    @property
    def transform(self):
        return self._transform

    @transform.setter
    def transform(self, value):
        if not isinstance(value, Transform):
            raise TypeError(f"transform must be a {__name__}.Transform, got {type(value).__name__}")
        self._transform = value

    def activeVoxelCount(self):
        return 0

    def __repr__(self):
        return f"<{__name__}.{type(self).__name__} {self.name!r}>"


class _UnsupportedGrid(GridBase):
    """A grid of a type this module does not hold voxels of (points, masks, …): metadata and transform only."""

    def __init__(self, value_type):
        super().__init__()
        self.valueTypeName = value_type

    def copyToArray(self, array, ijk=(0, 0, 0)):
        raise TypeError(f"the built-in OpenVDB module cannot read the voxels of a {self.valueTypeName} grid")


class Grid(GridBase):
    _value_type = "float"

    def __init__(self, background=None):
        super().__init__()
        self._tree = _Tree(_VALUE_TYPES[self._value_type], background)

    @property
    def valueTypeName(self):
        return self._value_type

    @property
    def treeType(self):
        return f"Tree_{self._value_type}_5_4_3"

    @property
    def background(self):
        return self._tree.vt.python(self._tree.background)

    @background.setter
    def background(self, value):
        self._tree.background = self._tree.vt.array(value)

    def zeroValue(self):
        return self._tree.vt.python(self._tree.vt.array(None))

    def copyFromArray(self, array, ijk=(0, 0, 0), tolerance=None):
        """Copy a dense (nx, ny, nz[, 3]) array into the grid with voxel (0, 0, 0) at ijk; values within
        tolerance of the background become inactive background, the others active."""
        self._tree.copy_from_dense(array, ijk, 0 if tolerance is None else tolerance)

    def copyToArray(self, array, ijk=(0, 0, 0)):
        """Fill a numpy array (nx, ny, nz[, 3]) with the grid's values, array[0, 0, 0] being voxel ijk."""
        if not isinstance(array, np.ndarray):
            raise TypeError("copyToArray needs a numpy array")
        ndim = 3 + (self._tree.vt.components > 1)
        if array.ndim != ndim:
            raise ValueError(f"Expected array with ndim = {ndim}, found array with ndim = {array.ndim}")
        self._tree.fill(array, ijk)

    def prune(self, tolerance=0):
        self._tree.prune(tolerance)

    def getAccessor(self):
        return Accessor(self)

    getConstAccessor = getAccessor

    def activeVoxelCount(self):
        return self._tree.active_voxel_count()

    def activeLeafVoxelCount(self):
        return int(np.count_nonzero(self._tree.masks))

    def evalActiveVoxelBoundingBox(self):
        return self._tree.active_bbox()

    def evalActiveVoxelDim(self):
        low, high = self._tree.active_bbox()
        return tuple(max(0, hi - lo + 1) for lo, hi in zip(low, high))

    def leafCount(self):
        return self._tree.leaf_count()

    def nonLeafCount(self):
        return self._tree.non_leaf_count()

    def memUsage(self):
        return self._tree.mem_usage()

    def empty(self):
        return self._tree.empty()

    def clear(self):
        self._tree = _Tree(self._tree.vt, self._tree.background)

    def copy(self):
        """A grid sharing nothing mutable with this one (OpenVDB's shallow copy shares the tree; this copies)."""
        return self.deepCopy()

    def deepCopy(self):
        other = type(self)(self.background)
        other._meta = dict(self._meta)
        other._transform = self._transform.deepCopy()
        tree = self._tree
        other._tree.origins, other._tree.values, other._tree.masks = (
            tree.origins.copy(),
            tree.values.copy(),
            tree.masks.copy(),
        )
        other._tree.tiles = {
            level: _Tiles(tree.vt, t.origins.copy(), t.values.copy(), t.active.copy())
            for level, t in tree.tiles.items()
        }
        return other

    def evalMinMax(self):
        tree = self._tree
        parts = [tree.values[tree.masks]] + [t.values[t.active] for t in tree.tiles.values()]
        values = np.concatenate([p.reshape((-1,) + tree.vt.shape) for p in parts])
        if not len(values):
            return self.background, self.background
        return tree.vt.python(values.min(axis=0)), tree.vt.python(values.max(axis=0))


def _grid_class(name, value_type):
    return type(
        name,
        (Grid,),
        {
            "_value_type": value_type,
            "__module__": __name__,
            "__doc__": f"A grid of {value_type} values (openvdb.{name}).",
        },
    )


FloatGrid = _grid_class("FloatGrid", "float")
DoubleGrid = _grid_class("DoubleGrid", "double")
Int32Grid = _grid_class("Int32Grid", "int32")
Int64Grid = _grid_class("Int64Grid", "int64")
BoolGrid = _grid_class("BoolGrid", "bool")
Vec3SGrid = _grid_class("Vec3SGrid", "vec3s")
Vec3DGrid = _grid_class("Vec3DGrid", "vec3d")
Vec3IGrid = _grid_class("Vec3IGrid", "vec3i")
HalfGrid = _grid_class("HalfGrid", "half")
GRID_CLASSES = {
    cls._value_type: cls
    for cls in (FloatGrid, DoubleGrid, Int32Grid, Int64Grid, BoolGrid, Vec3SGrid, Vec3DGrid, Vec3IGrid, HalfGrid)
}
GridTypes = list(GRID_CLASSES.values())


class Accessor:
    """Voxel access by (i, j, k), like the real module's grid accessors."""

    def __init__(self, grid):
        self._grid = grid

    def _tree(self):
        return self._grid._tree

    def getValue(self, ijk):
        tree = self._tree()
        return tree.vt.python(tree.probe(_coord(ijk))[0])

    def probeValue(self, ijk):
        tree = self._tree()
        value, active = tree.probe(_coord(ijk))
        return tree.vt.python(value), active

    def isValueOn(self, ijk):
        return self._tree().probe(_coord(ijk))[1]

    def setValueOn(self, ijk, value=None):
        self._tree().set_voxel(_coord(ijk), value, True)

    def setValueOff(self, ijk, value=None):
        self._tree().set_voxel(_coord(ijk), value, False)

    def setActiveState(self, ijk, on):
        self._tree().set_voxel(_coord(ijk), None, bool(on))

    def setValueOnly(self, ijk, value):
        coord = _coord(ijk)
        self._tree().set_voxel(coord, value, self._tree().probe(coord)[1])


def _coord(ijk):
    coord = tuple(int(v) for v in ijk)
    if len(coord) != 3:
        raise TypeError(f"expected (i, j, k), got {ijk!r}")
    return coord


# ---------------------------------------------------------------------------------------------------------------
# Writing


def _mask_bytes(mask):
    return np.packbits(np.asarray(mask, bool), axis=-1, bitorder="little")


def _chunk(data, compression):
    """A value buffer as OpenVDB's writeData stores it (zipToStream: int64 size, negative = stored raw)."""
    if not compression & COMPRESS_ZIP:
        return data
    raw = bytes(data)
    packed = zlib.compress(raw, ZIP_LEVEL) if raw else b""
    if raw and len(packed) < len(raw):
        return struct.pack("<q", len(packed)) + packed
    return struct.pack("<q", -len(raw)) + raw


def _node_values_bytes(values, value_mask, child_mask, background, compression, vt):
    """writeCompressedValues for one internal node (OpenVDB's MaskCompress, all its cases)."""
    code, extra, selection = 6, b"", None
    if compression & COMPRESS_ACTIVE_MASK:
        inactive = ~value_mask & ~child_mask
        candidates = values[inactive]
        unique = []
        while len(candidates) and len(unique) < 3:
            unique.append(candidates[0])
            candidates = candidates[~_equal(candidates, candidates[0], vt)]
        negative = np.negative(background) if not vt.is_bool else background
        bg = background
        code = 0
        if len(unique) == 1:
            if not _equal(unique[0], bg, vt):
                code = 1 if _equal(unique[0], negative, vt) else 2
        elif len(unique) == 2:
            a, b = unique
            if not _equal(a, bg, vt) and not _equal(b, bg, vt):
                code = 5
            elif _equal(b, bg, vt):
                code = 3 if _equal(a, negative, vt) else 4
            elif _equal(a, bg, vt):
                code = 3 if _equal(b, negative, vt) else 4
                unique = [b, a]
        elif len(unique) > 2:
            code = 6
        if code in (2, 4, 5):
            extra = np.asarray(unique[0], vt.dtype).tobytes()
        if code == 5:
            extra += np.asarray(unique[1], vt.dtype).tobytes()
        if code in (3, 4, 5):
            selection = _mask_bytes(~value_mask & _equal(values, unique[1], vt)).tobytes()
    data = values[value_mask] if code != 6 else values
    parts = [bytes([code]), extra]
    if selection is not None:
        parts.append(selection)
    parts.append(_chunk(np.ascontiguousarray(data, vt.dtype).tobytes(), compression))
    return b"".join(parts)


_BATCH = 4096
"""Leaves encoded or decoded together (bounds the temporaries of writing and reading to a few MB)."""


def _leaf_buffers(tree, order, compression):
    """LeafNode::writeBuffers of the leaves in ``order``, as byte chunks (a batch of leaves at a time)."""
    for start in range(0, len(order), _BATCH):
        yield from _leaf_batch(tree, order[start : start + _BATCH], compression)


def _leaf_batch(tree, rows, compression):
    """Each leaf's value mask, then its values mask-compressed (vectorised: inactive values other than one
    constant are stored in full)."""
    vt = tree.vt
    masks, values = tree.masks[rows], tree.values[rows]
    count = len(rows)
    mask_bytes = _mask_bytes(masks)
    if vt.is_bool:  # value mask, origin, value bits: never compressed
        origins = tree.origins[rows].astype("<i4").view(np.uint8).reshape(-1, 12)
        yield np.concatenate([mask_bytes, origins, _mask_bytes(values)], axis=1)
        return
    codes = np.full(count, 6, np.uint8)
    extra = {}
    if compression & COMPRESS_ACTIVE_MASK:
        inactive = ~masks
        off_background = inactive & ~_equal(values, tree.background, vt)
        codes[:] = np.where(off_background.any(axis=1), 6, 0)
        odd = np.flatnonzero(codes == 6)
        if len(odd):
            first = values[odd, inactive[odd].argmax(axis=1)]
            same = (~inactive[odd] | _equal(values[odd], first[:, None], vt)).all(axis=1)
            negative = np.negative(tree.background) if not vt.is_bool else tree.background
            minus = _equal(first, negative, vt)
            codes[odd[same & minus]] = 1
            codes[odd[same & ~minus]] = 2
            extra = {int(n): first[i] for i, n in enumerate(odd) if same[i] and not minus[i]}
    stored = masks
    if np.any(codes == 6):
        stored = masks.copy()
        stored[codes == 6] = True
    data = np.ascontiguousarray(values[stored], vt.dtype).view(np.uint8).reshape(-1)
    sizes = np.count_nonzero(stored, axis=1) * vt.itemsize
    if not compression & COMPRESS_ZIP and not extra:
        # vectorised: each leaf's 65-byte header (value mask + code) goes before its values
        headers = np.concatenate([mask_bytes, codes[:, None]], axis=1)
        record_starts = np.concatenate([[0], np.cumsum(sizes + 65)[:-1]])
        where = (record_starts[:, None] + np.arange(65)).reshape(-1)
        out = np.empty(len(data) + 65 * count, np.uint8)
        is_header = np.zeros(len(out), bool)
        is_header[where] = True
        out[where] = headers.reshape(-1)
        out[~is_header] = data
        yield out
        return
    ends = np.cumsum(sizes)
    view, masks_view = memoryview(data), memoryview(mask_bytes.reshape(-1))
    parts = []
    for n in range(count):
        code = int(codes[n])
        parts += [masks_view[n * 64 : (n + 1) * 64], _CODE_BYTES[code]]
        if code == 2:
            parts.append(np.asarray(extra[n], vt.dtype).tobytes())
        parts.append(_chunk(view[ends[n] - sizes[n] : ends[n]], compression))
    yield b"".join(parts)


_CODE_BYTES = [bytes([code]) for code in range(7)]


def _hierarchical_order(origins, level):
    """Order of leaves (level 0), or tiles or nodes of a level (their origins), as a depth-first traversal meets
    them: by root child, then by 16³ node, then by their own offset, each lexicographic (x, then y, then z)."""
    o = np.asarray(origins, np.int64).reshape(-1, 3)
    shifts = {0: (3, 7, 12), 1: (3, 7, 12), 2: (7, 12), 3: (12,)}[level]
    return np.lexsort([o[:, axis] >> shift for shift in shifts for axis in (2, 1, 0)])


def _grouped(origins, shift):
    """{packed key of origin >> shift: (start, stop)} of rows ordered so that equal keys are contiguous."""
    if not len(origins):
        return {}
    keys = _pack_key(np.asarray(origins, np.int64) >> shift)
    change = np.flatnonzero(np.diff(keys)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(keys)]])
    return {int(keys[a]): (int(a), int(b)) for a, b in zip(starts, stops)}


class _TreeWriter:
    """Tree::writeTopology and writeBuffers of one tree."""

    def __init__(self, tree, compression):
        self.tree, self.vt, self.compression = tree, tree.vt, compression
        self.order = _hierarchical_order(tree.origins, 0) if len(tree.origins) else np.zeros(0, np.int64)
        self.leaf_origins = tree.origins[self.order].astype(np.int64)
        self.leaf_masks = _mask_bytes(tree.masks)[self.order]
        self.leaves_by_node = _grouped(self.leaf_origins, 7)
        self.tiles = {}
        for level in (1, 2):
            tiles = tree.tiles[level]
            tile_order = _hierarchical_order(tiles.origins, level)
            tiles = _Tiles(self.vt, tiles.origins[tile_order], tiles.values[tile_order], tiles.active[tile_order])
            self.tiles[level] = (tiles, _grouped(tiles.origins, _NODE_LOG2[level]))
        nodes = tree.node_keys(1) << 7
        self.nodes1 = nodes[_hierarchical_order(nodes, 1)] if len(nodes) else nodes
        self.nodes1_by_root = _grouped(self.nodes1, 12)

    def topology(self):
        tree, vt = self.tree, self.vt
        parts = [struct.pack("<i", 1), np.asarray(tree.background, vt.dtype).tobytes()]
        roots = tree.node_keys(2) << 12
        roots = roots[_hierarchical_order(roots, 3)] if len(roots) else roots
        root_tiles = tree.tiles[3]
        parts.append(struct.pack("<II", len(root_tiles), len(roots)))
        for row in _hierarchical_order(root_tiles.origins, 3) if len(root_tiles) else []:
            parts += [
                root_tiles.origins[row].astype("<i4").tobytes(),
                np.asarray(root_tiles.values[row], vt.dtype).tobytes(),
                bytes([int(root_tiles.active[row])]),
            ]
        for origin in roots:
            parts.append(origin.astype("<i4").tobytes())
            parts += self.internal(2, origin)
        return parts

    def internal(self, level, origin):
        """InternalNode::writeTopology of the node of ``level`` at ``origin``, then of its children."""
        tree, vt = self.tree, self.vt
        dim_log2, child_log2, size = _NODE_DIM_LOG2[level], _TILE_LOG2[level], _NODE_SIZE[level]
        values = np.empty((size,) + vt.shape, vt.dtype)
        values[...] = tree.background
        value_mask = np.zeros(size, bool)
        child_mask = np.zeros(size, bool)

        def offsets(origins):
            local = (np.asarray(origins, np.int64) - origin) >> child_log2
            return (local[:, 0] << (2 * dim_log2)) | (local[:, 1] << dim_log2) | local[:, 2]

        key = int(_pack_key((origin >> _NODE_LOG2[level])[None])[0])
        tiles, by_node = self.tiles[level]
        if key in by_node:
            a, b = by_node[key]
            where = offsets(tiles.origins[a:b])
            values[where] = tiles.values[a:b]
            value_mask[where] = tiles.active[a:b]
        a, b = (self.nodes1_by_root if level == 2 else self.leaves_by_node).get(key, (0, 0))
        children = (self.nodes1 if level == 2 else self.leaf_origins)[a:b]
        child_mask[offsets(children)] = True
        values[child_mask] = 0
        parts = [
            _mask_bytes(child_mask).tobytes(),
            _mask_bytes(value_mask).tobytes(),
            _node_values_bytes(values, value_mask, child_mask, tree.background, self.compression, vt),
        ]
        if level == 2:
            for child in children:  # in offset order: hierarchical order within one node is lexicographic
                parts += self.internal(1, child)
        elif b > a:
            parts.append(self.leaf_masks[a:b].tobytes())
        return parts

    def buffers(self):
        return _leaf_buffers(self.tree, self.order, self.compression)


def _stats(grid, compression):
    low, high = grid.evalActiveVoxelBoundingBox()
    names = [
        name
        for name, flag in (("zip", COMPRESS_ZIP), ("blosc", COMPRESS_BLOSC), ("active values", COMPRESS_ACTIVE_MASK))
        if compression & flag
    ]
    return {
        "file_bbox_min": ("vec3i", tuple(low)),
        "file_bbox_max": ("vec3i", tuple(high)),
        "file_mem_bytes": ("int64", int(grid.memUsage())),
        "file_voxel_count": ("int64", int(grid.activeVoxelCount())),
        "file_compression": ("string", " + ".join(names) if names else "none"),
    }


def write(filename, grids, metadata=None, compression=None):
    """Write grids (a grid or a sequence of grids) and file-level metadata to a .vdb file.

    compression: "active" (active-mask compression: inactive voxels that hold the background are not stored;
    the default, :data:`DEFAULT_COMPRESSION`), "zip" (that plus zlib, as OpenVDB's COMPRESS_ZIP) or "none"
    (every value stored).
    """
    if isinstance(grids, GridBase):
        grids = [grids]
    grids = [g for g in grids if g is not None]
    for grid in grids:
        if not isinstance(grid, Grid):
            raise TypeError(f"{__name__}.write writes grids of this module, got {type(grid).__name__}")
    name = compression or DEFAULT_COMPRESSION
    if name not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {name!r}")
    flags = COMPRESSIONS[name]
    file_meta = {str(k): _meta_from_python(v) for k, v in (metadata or {}).items()}
    counts = {}
    for grid in grids:
        counts[grid.name] = counts.get(grid.name, 0) + 1
    with open(os.fspath(filename), "wb") as handle:
        handle.write(struct.pack("<qIII", _MAGIC, FILE_FORMAT_VERSION, LIBRARY_VERSION[0], LIBRARY_VERSION[1]))
        handle.write(b"\x01" + str(uuid.uuid4()).upper().encode("ascii"))
        handle.write(_metamap_bytes(file_meta) + struct.pack("<i", len(grids)))
        used = set()
        for grid in grids:
            unique = grid.name
            if not unique or counts[unique] > 1:
                unique = f"{grid.name}{_SEP}0"
            n = 1
            while unique in used:
                unique = f"{grid.name}{_SEP}{n}"
                n += 1
            used.add(unique)
            handle.write(_string(unique) + _string(grid.treeType) + _string(""))
            offsets_at = handle.tell()
            handle.write(bytes(24))  # grid, block and end positions, written once known
            grid_pos = handle.tell()
            meta = dict(grid._meta)
            meta.pop("file_delayed_load", None)
            meta.pop("is_saved_as_half_float", None)  # values are written in full precision
            meta.update(_stats(grid, flags))
            transform = grid.transform
            handle.write(
                struct.pack("<I", flags) + _metamap_bytes(meta) + _string(transform.typeName) + transform._payload()
            )
            writer = _TreeWriter(grid._tree, flags)
            handle.write(b"".join(writer.topology()))
            block_pos = handle.tell()
            for part in writer.buffers():
                handle.write(part)
            end_pos = handle.tell()
            handle.seek(offsets_at)
            handle.write(struct.pack("<qqq", grid_pos, block_pos, end_pos))
            handle.seek(end_pos)


# ---------------------------------------------------------------------------------------------------------------
# Reading


class _Reader:
    """Parses a .vdb file held in memory. ``blosc`` decodes a Blosc chunk (bytes, uncompressed size) → bytes;
    without it Blosc-compressed grids raise ValueError(BLOSC_MESSAGE)."""

    def __init__(self, data, path="", blosc=None):
        self.data = data
        self.view = memoryview(data)
        self.pos = 0
        self.path = path
        self.blosc = blosc
        self.version = 0

    def fail(self, what):
        raise CorruptFile(f"{what} ({self.path or 'a .vdb stream'}, byte {self.pos})")

    def take(self, count):
        start = self.pos
        if count < 0 or start < 0 or start + count > len(self.data):
            self.fail("truncated or corrupt .vdb file")
        self.pos = start + count
        return self.view[start : start + count]

    def unpack(self, fmt):
        size = struct.calcsize(fmt)
        values = struct.unpack_from(fmt, self.data, self.pos) if 0 <= self.pos <= len(self.data) - size else None
        if values is None:
            self.fail("truncated .vdb file")
        self.pos += size
        return values

    def string(self):
        (size,) = self.unpack("<I")
        return bytes(self.take(size)).decode("utf-8", errors="replace")

    # file structure ----------------------------------------------------------------------------------------------
    def header(self):
        (magic,) = self.unpack("<q")
        if magic != _MAGIC:
            self.fail("not a VDB file")
        (self.version,) = self.unpack("<I")
        if self.version < MIN_READ_VERSION:
            self.fail(
                f"VDB file format version {self.version} is older than the built-in reader reads "
                f"({MIN_READ_VERSION}, OpenVDB 3+)"
            )
        self.library = self.unpack("<II")
        (has_offsets,) = self.unpack("<B")
        self.has_offsets = bool(has_offsets)
        self.uuid = bytes(self.take(36)).decode("ascii", errors="replace")
        return self.metamap()

    def metamap(self):
        (count,) = self.unpack("<I")
        result = {}
        for _ in range(count):
            name = self.string()
            type_name = self.string()
            (size,) = self.unpack("<I")
            raw = bytes(self.take(size))
            if type_name == "string" or (
                type_name in _META_FORMATS and struct.calcsize(_META_FORMATS[type_name]) == size
            ):
                result[name] = (type_name, _meta_value(type_name, raw))
            # other types (e.g. "__delayedload", which OpenVDB drops on reading too) are skipped
        return result

    def transform(self):
        map_type = self.string()
        sizes = {
            "AffineMap": 16,
            "UnitaryMap": 16,
            "ScaleMap": 15,
            "UniformScaleMap": 15,
            "ScaleTranslateMap": 18,
            "UniformScaleTranslateMap": 18,
            "TranslationMap": 3,
        }
        if map_type == "NonlinearFrustumMap":
            start = self.pos
            self.take(8 * 8)
            self.transform()
            return Transform(map_type, np.eye(4), frustum=bytes(self.view[start : self.pos]))
        if map_type not in sizes:
            self.fail(f"unknown OpenVDB map type {map_type!r}")
        values = np.frombuffer(self.take(8 * sizes[map_type]), "<f8").astype(np.float64)
        matrix = np.eye(4)
        if sizes[map_type] == 16:
            matrix = values.reshape(4, 4).copy()
        elif map_type == "TranslationMap":
            matrix[3, :3] = values
        else:
            shift = 3 if sizes[map_type] == 18 else 0
            matrix[[0, 1, 2], [0, 1, 2]] = values[shift : shift + 3]
            if shift:
                matrix[3, :3] = values[:3]
        return Transform(map_type, matrix)

    def grids(self, metadata_only=False, only=None):
        """The grids, as io::File lists them; with ``only`` (a grid name) the other grids' voxels are skipped."""
        (count,) = self.unpack("<i")
        grids, by_unique = [], {}
        for _ in range(count):
            unique = self.string()
            tree_type = self.string()
            parent = self.string()
            grid_pos, block_pos, end_pos = self.unpack("<qqq")
            if self.has_offsets:
                if not self.pos <= grid_pos <= end_pos <= len(self.data):
                    self.fail(f"a grid said to lie at bytes {grid_pos}…{end_pos} of a {len(self.data)}-byte file")
                self.pos = grid_pos
            skip = metadata_only or (only is not None and unique.split(_SEP)[0] != only)
            grid = self.grid(tree_type, parent, by_unique, skip, unique)
            if self.has_offsets:
                self.pos = end_pos
            grids.append((unique.split(_SEP)[0].encode("utf-8"), grid))
            by_unique[unique] = grid
        if metadata_only:
            for _, grid in grids:
                if isinstance(grid, Grid):
                    grid._tree = _Tree(grid._tree.vt, grid._tree.background)
        if not self.has_offsets:  # a stream: io::File lists its grids in file order
            return [grid for _, grid in grids]
        # io::File keeps the descriptors of a file in a multimap by grid name and lists grids in that order
        return [grid for _, grid in sorted(grids, key=lambda pair: pair[0])]

    def grid(self, tree_type, parent, by_unique, metadata_only, unique):
        half = tree_type.endswith(_HALF_SUFFIX)
        token = tree_type[: -len(_HALF_SUFFIX)] if half else tree_type
        value_type = token[5:-6] if token.startswith("Tree_") and token.endswith("_5_4_3") else None
        (compression,) = self.unpack("<I")
        meta = self.metamap()
        transform = self.transform()
        if value_type not in GRID_CLASSES:
            grid = _UnsupportedGrid(value_type or token)
            grid._meta, grid._transform = meta, transform
            if not self.has_offsets and not parent:
                self.fail(f"cannot skip the {token} grid {unique!r} of a stream without grid offsets")
            return grid
        grid = GRID_CLASSES[value_type]()
        grid._meta, grid._transform = meta, transform
        if metadata_only and self.has_offsets:
            return grid
        if parent:
            if parent not in by_unique or not hasattr(by_unique[parent], "_tree"):
                self.fail(f"missing instance parent {parent!r} of grid {unique!r}")
            grid._tree = by_unique[parent]._tree
            return grid
        if compression & COMPRESS_BLOSC and self.blosc is None:
            raise BloscCompressed(f"{BLOSC_MESSAGE} (grid {grid.name or unique!r} of {self.path or 'a .vdb stream'})")
        self.compression = compression
        self.half = half
        grid._tree = self.tree(grid._tree.vt)
        return grid

    # values ----------------------------------------------------------------------------------------------------
    def chunk(self, nbytes):
        """The bytes of one value buffer (readData)."""
        if self.compression & COMPRESS_BLOSC:
            (size,) = self.unpack("<q")
            if size <= 0:
                return self.raw(-size, nbytes)
            return self.check(self.blosc(bytes(self.take(size)), nbytes), nbytes)
        if self.compression & COMPRESS_ZIP:
            (size,) = self.unpack("<q")
            if size <= 0:
                return self.raw(-size, nbytes)
            try:
                return self.check(zlib.decompress(self.take(size)), nbytes)
            except zlib.error as exc:
                self.fail(f"corrupt zip chunk: {exc}")
        return self.take(nbytes)

    def raw(self, size, nbytes):
        if size != nbytes:
            self.fail(f"expected a {nbytes}-byte chunk, got a {size}-byte chunk")
        return self.take(size)

    def check(self, data, nbytes):
        if len(data) != nbytes:
            self.fail(f"expected to decompress {nbytes} bytes, got {len(data)}")
        return data

    def values(self, vt, count):
        if self.half and vt.half is not None:
            dtype = vt.half
            if count == 0:  # HalfWriter writes nothing at all for no values (not even a zip/Blosc header)
                return np.zeros((0,) + vt.shape, vt.dtype)
            data = self.chunk(count * dtype.itemsize * vt.components)
            return np.frombuffer(data, dtype).astype(vt.dtype).reshape((count,) + vt.shape)
        data = self.chunk(count * vt.itemsize)
        return np.frombuffer(data, vt.dtype).reshape((count,) + vt.shape)

    def compressed_values(self, vt, value_mask, background):
        """readCompressedValues of one node: (values (size,)+shape, code)."""
        size = len(value_mask)
        (code,) = self.unpack("<b")
        if not 0 <= code <= 6:
            self.pos -= 1
            self.fail(f"corrupt .vdb file: node value code {code}")
        inactive0 = background if code == 0 else (np.negative(background) if not vt.is_bool else background)
        inactive1 = background
        if code in (2, 4, 5):
            inactive0 = np.frombuffer(self.take(vt.itemsize), vt.dtype).reshape(vt.shape)
        if code == 5:
            inactive1 = np.frombuffer(self.take(vt.itemsize), vt.dtype).reshape(vt.shape)
        selection = None
        if code in (3, 4, 5):
            selection = _unpack_mask(self.take(size // 8), size)
        if self.compression & COMPRESS_ACTIVE_MASK and code != 6:
            count = int(np.count_nonzero(value_mask))
        else:
            count = size
        data = self.values(vt, count)
        if count == size:
            return data, code
        result = np.empty((size,) + vt.shape, vt.dtype)
        result[...] = inactive0
        if selection is not None:
            result[selection & ~value_mask] = inactive1
        result[value_mask] = data
        return result, code

    # tree ------------------------------------------------------------------------------------------------------
    def tree(self, vt):
        tree = _Tree(vt)
        (buffer_count,) = self.unpack("<i")
        if buffer_count != 1:
            self.fail("multi-buffer trees are not supported")
        tree.background = np.frombuffer(self.take(vt.itemsize), vt.dtype).reshape(vt.shape).copy()
        num_tiles, num_children = self.unpack("<II")
        if num_tiles == 0 and num_children == 0:
            return tree
        tile_origins, tile_values, tile_active = [], [], []
        for _ in range(num_tiles):
            tile_origins.append(self.unpack("<3i"))
            tile_values.append(np.frombuffer(self.take(vt.itemsize), vt.dtype).reshape(vt.shape))
            tile_active.append(self.unpack("<?")[0])
        if tile_origins:
            tree._add_tiles(3, np.array(tile_origins), np.array(tile_values), np.array(tile_active))
            tree.erase_background_root_tiles()
        leaf_origins, leaf_masks = [], []
        for _ in range(num_children):
            origin = np.array(self.unpack("<3i"), np.int64)
            self.internal(tree, 2, origin, leaf_origins, leaf_masks)
        if leaf_origins:
            origins = np.concatenate(leaf_origins)
            masks = np.concatenate(leaf_masks)
            values = self.leaf_buffers(vt, masks, tree.background)
            tree._add_leaves(origins, values, masks)
        return tree

    def internal(self, tree, level, origin, leaf_origins, leaf_masks):
        vt = tree.vt
        size = _NODE_SIZE[level]
        dim_log2, child_log2 = _NODE_DIM_LOG2[level], _TILE_LOG2[level]
        child_mask = _unpack_mask(self.take(size // 8), size)
        value_mask = _unpack_mask(self.take(size // 8), size)
        values, _ = self.compressed_values(vt, value_mask, tree.background)

        def coords(indices):
            local = np.stack(
                [
                    indices >> (2 * dim_log2),
                    (indices >> dim_log2) & ((1 << dim_log2) - 1),
                    indices & ((1 << dim_log2) - 1),
                ],
                axis=1,
            )
            return origin + (local << child_log2)

        tiles = np.flatnonzero(~child_mask & (value_mask | ~_equal(values, tree.background, vt)))
        if len(tiles):
            tree._add_tiles(level, coords(tiles), values[tiles], value_mask[tiles])
        children = np.flatnonzero(child_mask)
        if level == 2:
            for child in coords(children):
                self.internal(tree, 1, child, leaf_origins, leaf_masks)
        elif len(children):
            leaf_origins.append(coords(children).astype(np.int32))
            leaf_masks.append(_unpack_mask(self.take(64 * len(children)), _LEAF_SIZE).reshape(-1, _LEAF_SIZE))

    def leaf_buffers(self, vt, masks, background):
        """LeafNode::readBuffers of all leaves, in file order: (N, 512)+shape values."""
        count = len(masks)
        if vt.is_bool:  # value mask, origin, value bits: never compressed
            records = np.frombuffer(self.take(140 * count), np.uint8).reshape(count, 140)
            return _unpack_mask(records[:, 76:].reshape(-1), count * _LEAF_SIZE).reshape(count, _LEAF_SIZE)
        active_counts = np.count_nonzero(masks, axis=1).tolist()
        mask_compressed = bool(self.compression & COMPRESS_ACTIVE_MASK)
        half = bool(self.half and vt.half is not None)
        itemsize = vt.half.itemsize * vt.components if half else vt.itemsize
        data, size = self.data, len(self.data)
        result = np.empty((count, _LEAF_SIZE) + vt.shape, vt.dtype)
        result[...] = background
        for start in range(0, count, _BATCH):  # a batch of leaves at a time: small temporaries
            stop = min(count, start + _BATCH)
            pieces, full, special = [], np.zeros(stop - start, bool), []
            for n in range(start, stop):
                self.pos += 64  # the value mask, as in the topology
                if self.pos >= size:
                    self.fail("truncated .vdb file")
                code = data[self.pos]
                if code == 0 or code == 6:  # inactive values are the background, or every value is stored
                    self.pos += 1
                    stored = active_counts[n] if mask_compressed and code == 0 else _LEAF_SIZE
                    full[n - start] = stored == _LEAF_SIZE
                    if stored or not half:  # HalfWriter writes nothing for no values
                        pieces.append(self.chunk(stored * itemsize))
                else:
                    special.append((n, self.compressed_values(vt, masks[n], background)[0]))
            flat = np.frombuffer(b"".join(pieces), vt.half if half else vt.dtype).reshape((-1,) + vt.shape)
            where = masks[start:stop].copy()
            where[full] = True
            for n, values in special:
                where[n - start] = False
                result[n] = values
            result[start:stop][where] = flat
        return result


def _unpack_mask(raw, size=None):
    """NodeMask::load: 64-bit words, bit n of the node's table = bit n % 8 of byte n // 8."""
    return np.unpackbits(np.frombuffer(raw, np.uint8), bitorder="little").astype(bool)


def _read(filename, metadata_only=False, only=None):
    path = os.fspath(filename)
    with open(path, "rb") as handle:
        data = handle.read()
    reader = _Reader(data, path)
    file_meta = reader.header()
    grids = reader.grids(metadata_only, only)
    return grids, {key: value for key, (_, value) in sorted(file_meta.items())}


def readAll(filename):
    """(grids, file metadata) of a .vdb file; the grids sorted by name (stably), as io::File lists them."""
    return _read(filename)


def read(filename, gridname):
    """The first grid named ``gridname`` (only its voxels are read); KeyError if there is none."""
    for grid in _read(filename, only=gridname)[0]:
        if grid.name == gridname:
            return grid
    raise KeyError(f"{filename}: no grid named {gridname!r}")


def readAllGridMetadata(filename):
    """The grids of a .vdb file with their metadata and transforms but no voxels (Blosc files too)."""
    return _read(filename, metadata_only=True)[0]


def readGridMetadata(filename, gridname):
    for grid in readAllGridMetadata(filename):
        if grid.name == gridname:
            return grid
    raise KeyError(f"{filename}: no grid named {gridname!r}")


def _blosc_stand_in(chunk, nbytes):
    """Zeros for one Blosc chunk whose header agrees with where it sits: the uncompressed size its leaf needs, its
    compressed size the bytes stored. (What :func:`check_blosc_structure` reads in place of the values.)"""
    if len(chunk) < 16:
        raise CorruptFile(f"a Blosc chunk of {len(chunk)} bytes (its header alone takes 16)")
    version, _, _, typesize, claimed, blocksize, stored = struct.unpack_from("<BBBBIII", chunk)
    if claimed != nbytes or stored != len(chunk) or not 0 < typesize <= 255 or version == 0 or blocksize == 0:
        raise CorruptFile(
            f"a Blosc chunk claiming {claimed} bytes ({stored} stored) where its leaf holds {nbytes} "
            f"({len(chunk)} stored)"
        )
    return bytes(nbytes)


def check_blosc_structure(filename):
    """Raise CorruptFile unless a Blosc-compressed file's every size agrees with the file: its topology (as the
    built-in reader checks any file's) and each Blosc chunk's header (sizes, not contents). OpenVDB's own reader
    allocates whatever a corrupt size says (20 GB for a 2 kB file: fuzzing found it); a file that passes this
    makes it allocate no more than the grids' voxels."""
    path = os.fspath(filename)
    with open(path, "rb") as handle:
        data = handle.read()
    reader = _Reader(data, path, blosc=_blosc_stand_in)
    reader.header()
    reader.grids()


def check_complete(filename):
    """Raise CorruptFile unless the file holds every byte its grid descriptors point to: the check that a write
    finished. OpenVDB's own writer does not report a failed write (a full disk, a file-size limit: its C++ stream
    fails silently and ``write`` returns), and leaves a file cut short at the failure. Reads the descriptors only
    (through a memory map), not the voxels; a stream without grid offsets is checked as far as its header."""
    path = os.fspath(filename)
    size = os.path.getsize(path)
    if size == 0:
        raise CorruptFile(f"an empty .vdb file ({path})")
    with open(path, "rb") as handle:
        data = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
    reader = _Reader(data, path)
    try:
        reader.header()
        if not reader.has_offsets:
            return
        (count,) = reader.unpack("<i")
        if count < 0:
            reader.fail(f"a grid count of {count}")
        for _ in range(count):
            for _name in range(3):  # unique name, tree type, instance parent
                reader.string()
            grid_pos, block_pos, end_pos = reader.unpack("<qqq")
            if not reader.pos <= grid_pos <= block_pos <= end_pos <= size:
                reader.fail(f"a grid said to end at byte {end_pos} of a file of {size} bytes (cut short)")
            reader.pos = end_pos
        if reader.pos != size:
            reader.fail(f"{size - reader.pos} bytes after the last grid")
    finally:
        reader.view.release()
        try:
            data.close()
        except BufferError:  # a slice still alive: the map closes when it goes
            pass


def readMetadata(filename):
    path = os.fspath(filename)
    with open(path, "rb") as handle:
        data = handle.read()
    reader = _Reader(data, path)
    return {key: value for key, (_, value) in sorted(reader.header().items())}
