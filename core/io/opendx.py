"""Reads OpenDX scalar fields (.dx, .dx.gz) as APBS, VMD and PMEpot write them, with a parser of our own.

Written by hand because no pure-Python reader fits: GridDataFormats (the usual one) pulls in scipy
and mrcfile and parses number by number, while this needs only numpy and reads the 2.1 million values
of an APBS map in a fraction of a second (np.fromstring over the whole data block).

What is read: `object … class gridpositions counts nx ny nz`, `origin`, three `delta` lines (the
index axes' vectors), and one `class array … rank 0 items N data follows` block in text, z varying
fastest (C order of (nx, ny, nz)). Lengths are Å (APBS, VMD) and become mm at 1 Å = 1e-7 mm. A
comment naming POTENTIAL (APBS) gives units kT/e and modality POTENTIAL.
"""

import re
import warnings

import numpy as np

from ..volume import Volume
from ._common import MM_PER_ANGSTROM, VolumeReadError, check_array, check_file, read_bytes, stem, value_range

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_COUNTS = re.compile(rb"class\s+gridpositions\s+counts\s+(\d+)\s+(\d+)\s+(\d+)")
_ORIGIN = re.compile(rb"^\s*origin\s+(%s)\s+(%s)\s+(%s)" % ((_NUMBER.encode(),) * 3), re.M)
_DELTA = re.compile(rb"^\s*delta\s+(%s)\s+(%s)\s+(%s)" % ((_NUMBER.encode(),) * 3), re.M)
_ARRAY = re.compile(
    rb"class\s+array\s+type\s+(\w+)(?:\s+rank\s+(\d+))?(?:\s+shape\s+\d+)?\s+items\s+(\d+)"
    rb"\s*(?:(\w+)\s+)?(?:(lsb|msb)\s+)?(?:(binary|ascii|text)\s+)?data\s+(follows|file)"
)
_TYPES = {
    b"double": np.float64,
    b"float": np.float32,
    b"int": np.int32,
    b"short": np.int16,
    b"unsigned": np.uint32,
    b"byte": np.uint8,
    b"ubyte": np.uint8,
    b"signed": np.int8,
}


def looks_like_dx(head):
    """True when the first bytes (decompressed) hold an OpenDX gridpositions object."""
    return _COUNTS.search(head) is not None


def read(path):
    """The OpenDX field as a Volume (values as the file's type; world in mm)."""
    path = check_file(path, "an OpenDX file")
    content = read_bytes(path)
    start = content.find(b"data follows")
    header = content[: start + len(b"data follows")] if start >= 0 else content[:4096]
    counts = _COUNTS.search(header)
    array = _ARRAY.search(header)
    origin, deltas = _ORIGIN.search(header), _DELTA.findall(header)
    if counts is None or array is None or origin is None or len(deltas) != 3 or start < 0:
        raise VolumeReadError(
            path,
            "an OpenDX header: gridpositions counts, origin, 3 delta lines and an array 'data follows'",
            f"first bytes {content[:120]!r}",
        )
    if array.group(7) != b"follows" or array.group(6) == b"binary":
        raise VolumeReadError(path, "text data following the header", "binary or external data")
    shape = tuple(int(n) for n in counts.groups())
    items, rank = int(array.group(3)), int(array.group(2) or 0)
    if rank != 0:
        raise VolumeReadError(path, "a scalar field (rank 0)", f"rank {rank}")
    if items != int(np.prod(shape)):
        raise VolumeReadError(
            path,
            f"items = {'×'.join(map(str, shape))} = {int(np.prod(shape))} (gridpositions counts)",
            f"items {items}",
        )
    dtype = _TYPES.get(array.group(1).lower())
    if dtype is None:
        raise VolumeReadError(
            path, f"a data type among {sorted(t.decode() for t in _TYPES)}", repr(array.group(1).decode())
        )
    body_start = content.index(b"\n", start) + 1 if b"\n" in content[start:] else len(content)
    body_end = _end_of_numbers(content, body_start)
    values = _parse_numbers(content[body_start:body_end])
    if values.size != items:
        raise VolumeReadError(
            path, f"{items} values after 'data follows'", f"{values.size} (the file is truncated or holds a non-number)"
        )
    data = check_array(values.astype(dtype, copy=False).reshape(shape), path)
    affine = np.eye(4)
    affine[:3, :3] = np.array(deltas, dtype=np.float64).T * MM_PER_ANGSTROM
    affine[:3, 3] = np.array(origin.groups(), dtype=np.float64) * MM_PER_ANGSTROM
    comments = [
        line.decode("latin-1").lstrip("# ").strip() for line in header.splitlines() if line.lstrip().startswith(b"#")
    ]
    is_potential = any("POTENTIAL" in line.upper() for line in comments)
    low_high = value_range(data)
    metadata = {
        "reader": "voxel_optics.core.io.opendx",
        "length_unit_in_file": "Å",
        "voxel_size_angstrom": [float(v) for v in np.linalg.norm(affine[:3, :3], axis=0) / MM_PER_ANGSTROM],
        "origin_angstrom": [float(v) for v in np.array(origin.groups(), dtype=np.float64)],
        "dx_type": array.group(1).decode(),
        "comments": [c for c in comments if c],
        "value_range": list(low_high),
    }
    units, modality = ("kT/e", "POTENTIAL") if is_potential else ("", "")
    return Volume(data, affine, stem(path), units, modality, metadata)


def _end_of_numbers(content, start):
    """Index where the number block ends: the next line starting with 'attribute', 'object' or a comment."""
    ends = [content.find(keyword, start) for keyword in (b"\nattribute", b"\nobject", b"\n#")]
    return min([end for end in ends if end >= 0], default=len(content))


def _parse_numbers(block):
    """The whitespace-separated numbers of a block as float64; parsing stops at the first non-number."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return np.fromstring(block, dtype=np.float64, sep=" ")
        except ValueError:  # what numpy will raise instead of warning
            return np.zeros(0)
