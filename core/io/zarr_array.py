"""Reads regions of a Zarr array (format 2 or 3, a directory store) chunk by chunk, without the zarr package.

Why our own: zarr-python 3 needs numpy ≥ 1.25 (Blender 4.2 ships 1.24) and pulls donfig and a compiled crc32c;
zarr 2.x reads no format-3 store. What a volume needs of Zarr is small — the array's metadata, the key of each
chunk, the codecs, sharding — and is written here to the specifications (zarr-specs: v2, v3 core, the sharding
codec). The tests check it against stores that zarr-python itself writes.

Codecs: ``gzip``, ``zlib``, ``bz2``, ``lzma`` decode with the standard library; ``blosc``, ``zstd`` and ``lz4``
with numcodecs (bundled with the extension as compiled wheels); format 2's filters through numcodecs' registry.
Format 3: ``bytes`` (endianness), ``transpose``, ``sharding_indexed`` (the index read first, then only the inner
chunks a region needs), ``crc32c`` (its 4 bytes dropped, not verified). A missing chunk is the fill value, as the
specifications say. :meth:`ZarrArray.read` counts the chunks it read and those it found missing.
"""

import bz2
import gzip
import itertools
import json
import lzma
import math
import os
import zlib

import numpy as np

from .. import cancel

V3_DATA_TYPES = {
    "bool": "|b1",
    "int8": "|i1",
    "uint8": "|u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float16": "<f2",
    "float32": "<f4",
    "float64": "<f8",
}
NUMCODECS_IDS = ("blosc", "zstd", "lz4", "lz4hc")
_EMPTY = np.uint64(2**64 - 1)


class ZarrError(ValueError):
    """A Zarr store or chunk this reader cannot read; the message says what was expected and what was found."""


def _json(path):
    with open(path, "rb") as handle:
        text = handle.read(1 << 24)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise ZarrError(f"{path}: expected JSON metadata, found text that does not parse ({exc})") from None


def node_metadata(folder):
    """(zarr format, metadata of the array or group, attributes) of a store folder; ZarrError when it is none."""
    v3 = os.path.join(folder, "zarr.json")
    if os.path.isfile(v3):
        meta = _json(v3)
        if not isinstance(meta, dict) or meta.get("zarr_format") != 3:
            raise ZarrError(
                f"{v3}: expected zarr_format 3, found {meta.get('zarr_format') if isinstance(meta, dict) else meta!r}"
            )
        return 3, meta, _attributes(meta.get("attributes") or {}, v3)
    attributes_path = os.path.join(folder, ".zattrs")
    attributes = _attributes(_json(attributes_path), attributes_path) if os.path.isfile(attributes_path) else {}
    for name in (".zarray", ".zgroup"):
        path = os.path.join(folder, name)
        if os.path.isfile(path):
            meta = _json(path)
            if not isinstance(meta, dict) or meta.get("zarr_format") != 2:
                raise ZarrError(f"{path}: expected zarr_format 2, found {meta!r}"[:300])
            meta = dict(meta, node_type="array" if name == ".zarray" else "group")
            return 2, meta, attributes
    raise ZarrError(f"{folder}: expected a Zarr node (zarr.json, or .zarray / .zgroup), found none")


def _attributes(value, path):
    if not isinstance(value, dict):
        raise ZarrError(f"{path}: expected attributes as a JSON object, found {type(value).__name__}")
    return value


def _numcodecs(codec_id):
    try:
        import numcodecs
    except ImportError as exc:
        raise ZarrError(
            f"chunks compressed with {codec_id} need numcodecs, which does not import here ({exc})"
        ) from None
    return numcodecs


def _bytes_decoder(config):
    """A function bytes → bytes for a compressor or bytes→bytes codec ({"id" or "name": …, "configuration": …})."""
    name = str(config.get("id") or config.get("name") or "").lower()
    if name == "gzip":
        return gzip.decompress
    if name == "zlib":
        return zlib.decompress
    if name == "bz2":
        return bz2.decompress
    if name == "lzma":
        return lzma.decompress
    if name == "crc32c":
        return lambda data: bytes(data)[:-4]
    numcodecs = _numcodecs(name)
    if name in NUMCODECS_IDS:
        codec = {"blosc": numcodecs.Blosc, "zstd": numcodecs.Zstd, "lz4": numcodecs.LZ4}.get(name)
        if codec is not None:  # (their frames say how they were made: the default instance decodes any)
            instance = codec()
            return lambda data: bytes(instance.decode(data))
    try:
        codec = numcodecs.get_codec(dict(config.get("configuration") or {}, id=name) if "name" in config else config)
    except (ValueError, TypeError, KeyError) as exc:
        raise ZarrError(
            f"a codec this reader knows (gzip, zlib, bz2, lzma, blosc, zstd, lz4), found {name!r}: {exc}"
        ) from None
    return lambda data: bytes(codec.decode(data))


class ZarrArray:
    """One array of a directory store: shape, dtype, chunks and fill value (C order, the store's axes)."""

    def __init__(self, folder):
        self.folder = os.fspath(folder)
        self.zarr_format, meta, self.attributes = node_metadata(self.folder)
        if meta.get("node_type") != "array":
            raise ZarrError(f"{self.folder}: expected a Zarr array, found a {meta.get('node_type')}")
        self.chunks_read = self.chunks_missing = self.bytes_read = 0
        try:
            (self._init_v2 if self.zarr_format == 2 else self._init_v3)(meta)
        except (KeyError, TypeError, IndexError) as exc:
            raise ZarrError(
                f"{self.folder}: expected complete Zarr {self.zarr_format} array metadata, "
                f"found {exc!r} missing or wrong"
            ) from None
        if len(self.chunks) != len(self.shape) or any(c < 1 for c in self.chunks) or any(n < 0 for n in self.shape):
            raise ZarrError(
                f"{self.folder}: expected a positive chunk size per axis of {self.shape}, found {self.chunks}"
            )

    # -- metadata ---------------------------------------------------------------------------------------------

    def _init_v2(self, meta):
        self.shape = tuple(int(n) for n in meta["shape"])
        self.chunks = tuple(int(n) for n in meta["chunks"])
        self.dtype = self._dtype(meta["dtype"])
        self.fill_value = self._fill(meta.get("fill_value"))
        self.order = meta.get("order", "C")
        self.separator = meta.get("dimension_separator", ".")
        self._key = lambda index: self.separator.join(str(i) for i in index) if index else "0"
        decoders = [_bytes_decoder(meta["compressor"])] if meta.get("compressor") else []
        filters = [_numcodecs("filters").get_codec(f) for f in reversed(meta.get("filters") or [])]
        self._inner = None

        def decode(data, shape):
            for decoder in decoders:
                data = decoder(data)
            if filters:
                data = np.frombuffer(data, dtype=np.uint8)
                for codec in filters:
                    data = codec.decode(data)
                return np.asarray(data).view(self.dtype).reshape(shape, order=self.order)
            return np.frombuffer(data, dtype=self.dtype).reshape(shape, order=self.order)

        self._decode = decode

    def _init_v3(self, meta):
        self.shape = tuple(int(n) for n in meta["shape"])
        grid = meta["chunk_grid"]
        if grid.get("name") != "regular":
            raise ZarrError(f"{self.folder}: expected a regular chunk grid, found {grid.get('name')!r}")
        self.chunks = tuple(int(n) for n in grid["configuration"]["chunk_shape"])
        name = meta["data_type"]
        if name not in V3_DATA_TYPES:
            raise ZarrError(f"{self.folder}: expected a data type of {sorted(V3_DATA_TYPES)}, found {name!r}")
        self.dtype = np.dtype(V3_DATA_TYPES[name])
        self.fill_value = self._fill(meta.get("fill_value"))
        self.order = "C"
        encoding = meta.get("chunk_key_encoding") or {"name": "default"}
        separator = (encoding.get("configuration") or {}).get("separator")
        if encoding.get("name") == "v2":
            separator = separator or "."
            self._key = lambda index: separator.join(str(i) for i in index) if index else "0"
        elif encoding.get("name") == "default":
            separator = separator or "/"
            self._key = lambda index: "c" + "".join(separator + str(i) for i in index)
        else:
            raise ZarrError(f"{self.folder}: expected chunk key encoding default or v2, found {encoding.get('name')!r}")
        codecs = list(meta["codecs"])
        self._inner = None
        sharding = [c for c in codecs if c.get("name") == "sharding_indexed"]
        if sharding:
            config = sharding[0]["configuration"]
            self._inner = tuple(int(n) for n in config["chunk_shape"])
            if len(self._inner) != len(self.chunks) or any(s % i for s, i in zip(self.chunks, self._inner)):
                raise ZarrError(
                    f"{self.folder}: expected inner chunks that divide the shard {self.chunks}, found {self._inner}"
                )
            self._index_at_end = config.get("index_location", "end") == "end"
            index_codecs = config.get("index_codecs") or [{"name": "bytes", "configuration": {"endian": "little"}}]
            self._index_extra = 4 * sum(1 for c in index_codecs if c.get("name") == "crc32c")
            self._index_big = any(
                c.get("name") == "bytes" and (c.get("configuration") or {}).get("endian") == "big" for c in index_codecs
            )
            codecs = config["codecs"]
        self._decode = self._v3_decoder(codecs)

    def _v3_decoder(self, codecs):
        transposes, endian, after = [], "little", []
        for codec in codecs:
            name = codec.get("name")
            config = codec.get("configuration") or {}
            if name == "transpose":
                transposes.append(tuple(int(a) for a in config["order"]))
            elif name == "bytes":
                endian = config.get("endian") or "little"
            elif name == "sharding_indexed":
                raise ZarrError(f"{self.folder}: expected one level of sharding, found a shard inside a shard")
            else:
                after.append(_bytes_decoder(codec))
        dtype = self.dtype.newbyteorder(">" if endian == "big" else "<") if self.dtype.itemsize > 1 else self.dtype

        def decode(data, shape):
            for decoder in reversed(after):
                data = decoder(data)
            stored = list(shape)
            for order in transposes:
                stored = [stored[a] for a in order]
            array = np.frombuffer(data, dtype=dtype).reshape(stored)
            for order in reversed(transposes):
                array = np.transpose(array, np.argsort(order))
            return array

        return decode

    @staticmethod
    def _dtype(text):
        try:
            dtype = np.dtype(text)
        except TypeError:
            raise ZarrError(f"expected a numpy type string such as '<u2', found {text!r}") from None
        if dtype.kind not in "biuf":
            raise ZarrError(f"expected a boolean, integer or float data type, found {text!r}")
        return dtype

    def _fill(self, value):
        if value is None:
            return self.dtype.type(0)
        if isinstance(value, str):
            named = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}
            if value in named:
                return self.dtype.type(named[value])
            if value.startswith("0x"):
                return np.frombuffer(
                    int(value, 16).to_bytes(self.dtype.itemsize, "little"), dtype=self.dtype.newbyteorder("<")
                )[0]
        return self.dtype.type(value)

    @property
    def nbytes(self):
        return int(np.prod(self.shape, dtype=np.float64)) * self.dtype.itemsize

    # -- reading ----------------------------------------------------------------------------------------------

    def chunk_count(self):
        """How many chunks (a sharded array's inner chunks: what :meth:`read` counts) the array is made of."""
        unit = self._inner or self.chunks
        return math.prod(-(-n // c) for n, c in zip(self.shape, unit))

    def chunk_boxes(self, region=None):
        """Every chunk index (tuple) a region ((start, stop) per axis; None: all) touches."""
        region = self._region(region)
        ranges = [range(lo // c, -(-hi // c)) for (lo, hi), c in zip(region, self.chunks)]
        return list(itertools.product(*ranges))

    def _region(self, region):
        if region is None:
            return tuple((0, n) for n in self.shape)
        region = tuple((int(lo), int(hi)) for lo, hi in region)
        if len(region) != len(self.shape) or any(not 0 <= lo < hi <= n for (lo, hi), n in zip(region, self.shape)):
            raise ZarrError(f"{self.folder}: expected a region inside {self.shape}, found {region}")
        return region

    def read(self, region=None, skip=None):
        """The values in ``region`` ((start, stop) per axis, the store's axis order; None: all) as a C-ordered
        array; ``skip(lo, hi)`` (chunk index box, end exclusive, in array indices) True leaves that chunk unread
        (the fill value). Reads only the chunks (and shards' inner chunks) the region touches."""
        region = self._region(region)
        out = np.full([hi - lo for lo, hi in region], self.fill_value, dtype=self.dtype.newbyteorder("="))
        boxes = self.chunk_boxes(region)
        for number, index in enumerate(boxes):
            cancel.checkpoint(number / max(len(boxes), 1), f"reading chunk {number + 1} of {len(boxes)}")
            lo = [i * c for i, c in zip(index, self.chunks)]
            hi = [min(a + c, n) for a, c, n in zip(lo, self.chunks, self.shape)]
            if skip is not None and skip(lo, hi):
                continue
            path = os.path.join(self.folder, *self._key(index).split("/"))
            if not os.path.isfile(path):  # (a missing shard: each of its inner chunks the region touches)
                unit = self._inner or self.chunks
                self.chunks_missing += math.prod(
                    -(-min(b, r1) // u) - max(a, r0) // u for a, b, (r0, r1), u in zip(lo, hi, region, unit)
                )
                continue
            if self._inner is None:
                self._place(out, region, lo, hi, self._read_chunk(path, self.chunks))
            else:
                self._read_shard(out, region, path, lo, hi, skip)
        return out

    def _read_chunk(self, path, shape, offset=0, length=None):
        with open(path, "rb") as handle:
            handle.seek(offset)
            data = handle.read() if length is None else handle.read(length)
        self.chunks_read += 1
        self.bytes_read += len(data)
        try:
            array = self._decode(data, shape)
        except ZarrError:
            raise
        except Exception as exc:  # a damaged chunk: zlib.error, numcodecs' RuntimeError, a wrong size (ValueError)
            raise ZarrError(
                f"{path}: expected a chunk of {shape} {self.dtype} values, "
                f"found one that does not decode ({type(exc).__name__}: {exc})"
            ) from None
        return array

    @staticmethod
    def _place(out, region, lo, hi, chunk):
        """Copy the part of a chunk (covering lo…hi) that lies in region into out."""
        src, dst = [], []
        for (r0, r1), a, b in zip(region, lo, hi):
            s0, s1 = max(a, r0), min(b, r1)
            if s0 >= s1:
                return
            src.append(slice(s0 - a, s1 - a))
            dst.append(slice(s0 - r0, s1 - r0))
        out[tuple(dst)] = chunk[tuple(src)]

    def _read_shard(self, out, region, path, lo, hi, skip):
        counts = [c // i for c, i in zip(self.chunks, self._inner)]
        n = int(np.prod(counts))
        size = os.path.getsize(path)
        index_bytes = 16 * n + self._index_extra
        with open(path, "rb") as handle:
            handle.seek(size - index_bytes if self._index_at_end else 0)
            raw = handle.read(16 * n)
        if len(raw) != 16 * n:
            raise ZarrError(f"{path}: expected a shard index of {16 * n} bytes, found a file of {size}")
        index = np.frombuffer(raw, dtype=">u8" if self._index_big else "<u8").reshape(counts + [2])
        for inner in itertools.product(*[range(c) for c in counts]):
            a = [s + i * c for s, i, c in zip(lo, inner, self._inner)]
            b = [min(x + c, n_) for x, c, n_ in zip(a, self._inner, self.shape)]
            if any(x >= y for x, y in zip(a, b)) or any(y <= r0 or x >= r1 for x, y, (r0, r1) in zip(a, b, region)):
                continue
            if skip is not None and skip(a, b):
                continue
            offset, length = (int(v) for v in index[inner])
            if offset == _EMPTY and length == _EMPTY:
                self.chunks_missing += 1
                continue
            if offset + length > size:
                raise ZarrError(
                    f"{path}: expected inner chunk {inner} inside the shard's {size} bytes, "
                    f"found it at {offset}+{length}"
                )
            self._place(out, region, a, b, self._read_chunk(path, self._inner, offset, length))
