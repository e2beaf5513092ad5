"""Reads MRC/CCP4 maps (.mrc, .map, .ccp4, .mrcs, .rec; gzip too) with mrcfile: cryo-EM and X-ray density.

Indices follow the file: i along columns, j along rows, k along sections (the shape a map's header
lists as NC×NR×NS). MAPC/MAPR/MAPS say which crystal axis (X, Y, Z) each of them runs along, so
the affine permutes its columns accordingly. The step along X, Y, Z is the unit-cell edge over its
sampling (CELLA/MX …), sheared for non-orthogonal cells (CELLB). The first voxel sits at the
header's ORIGIN (MRC2000 and later) when that is non-zero, else at NCSTART/NRSTART/NSSTART steps.
Lengths are Å and become mm at 1 Å = 1e-7 mm: a 0.55 Å voxel is 5.5e-8 mm wide.
"""

import os
import struct
import warnings

import numpy as np

from ..volume import Volume
from ._common import (
    GZIP_MAGIC,
    MM_PER_ANGSTROM,
    VolumeReadError,
    check_array,
    check_claimed_size,
    check_file,
    max_volume_bytes,
    read_head,
    stem,
    to_native,
    value_range,
)

MAP_MAGIC = b"MAP "
MAP_MAGIC_OFFSET = 208
HEADER_BYTES = 1024
MODES = (0, 1, 2, 3, 4, 6, 12, 101)  # int8, int16, float32, complex int16, complex64, uint16, float16, 4-bit


def is_mrc(head):
    """True when the first bytes (≥ 212) carry the MRC2000/CCP4 'MAP ' label."""
    return head[MAP_MAGIC_OFFSET : MAP_MAGIC_OFFSET + 4] == MAP_MAGIC


def read(path):
    """The MRC/CCP4 map as a Volume (world in mm, metadata keeps the Å facts)."""
    import mrcfile

    path = check_file(path, "an MRC/CCP4 map")
    head = read_head(path, HEADER_BYTES)
    if not (is_mrc(head) or _plausible_header(head)):
        raise VolumeReadError(
            path,
            "an MRC/CCP4 header ('MAP ' at byte 208, or positive NC/NR/NS and a known MODE)",
            f"bytes {head[:16]!r} and {head[208:212]!r} at 208",
        )
    _check_size(path, head)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with mrcfile.open(path, mode="r", permissive=True) as mrc:
                header, data = mrc.header, mrc.data
                voxel_size = mrc.voxel_size
        except (ValueError, OSError, EOFError) as exc:
            raise VolumeReadError(path, "a valid MRC/CCP4 map", f"{type(exc).__name__}: {exc}") from exc
    problems = [str(w.message) for w in caught]
    if header is None or data is None:
        raise VolumeReadError(
            path, "a 1024-byte MRC header followed by the map's voxels", "; ".join(problems) or "no data"
        )
    shape = (int(header.nx), int(header.ny), int(header.nz))
    if data.ndim == 3 and data.shape[::-1] != shape:
        raise VolumeReadError(
            path, f"a 3D map of NC×NR×NS = {shape[0]}×{shape[1]}×{shape[2]} voxels", f"data of shape {data.shape[::-1]}"
        )
    data = check_array(to_native(data.T), path)
    axes = [int(header.mapc) - 1, int(header.mapr) - 1, int(header.maps) - 1]
    if sorted(axes) != [0, 1, 2]:
        raise VolumeReadError(path, "MAPC/MAPR/MAPS a permutation of 1, 2, 3", f"{[a + 1 for a in axes]}")
    step_xyz_angstrom = _cell_steps(header, voxel_size)  # columns: one voxel step along crystal X, Y, Z
    affine = np.eye(4)
    affine[:3, :3] = step_xyz_angstrom[:, axes]
    origin = np.array([float(header.origin.x), float(header.origin.y), float(header.origin.z)])
    starts = np.array([int(header.nxstart), int(header.nystart), int(header.nzstart)], dtype=np.float64)
    origin_source = "ORIGIN"
    if not np.any(origin):
        origin, origin_source = affine[:3, :3] @ starts, "NCSTART/NRSTART/NSSTART"
    affine[:3, 3] = origin
    affine[:3, :] *= MM_PER_ANGSTROM
    low_high = value_range(data)
    labels = [bytes(label).decode("latin-1").strip("\0 ") for label in header.label[: int(header.nlabl)]]
    metadata = {
        "reader": f"mrcfile {mrcfile.version.__version__}",
        "length_unit_in_file": "Å",
        "voxel_size_angstrom": [float(v) for v in np.linalg.norm(affine[:3, :3], axis=0) / MM_PER_ANGSTROM],
        "origin_angstrom": [float(v) for v in origin],
        "origin_source": origin_source,
        "mode": int(header.mode),
        "map_axes_crs": [a + 1 for a in axes],
        "start_crs": [int(v) for v in starts],
        "cell_angstrom": [float(header.cella.x), float(header.cella.y), float(header.cella.z)],
        "cell_angles_deg": [float(header.cellb.alpha), float(header.cellb.beta), float(header.cellb.gamma)],
        "sampling_xyz": [int(header.mx), int(header.my), int(header.mz)],
        "space_group": int(header.ispg),
        "header_stats": {
            "dmin": float(header.dmin),
            "dmax": float(header.dmax),
            "dmean": float(header.dmean),
            "rms": float(header.rms),
        },
        "labels": labels,
        "value_range": list(low_high),
    }
    if problems:
        metadata["warnings"] = problems
    return Volume(data=data, affine=affine, name=stem(path), units="a.u.", modality="DENSITY", metadata=metadata)


BYTES_PER_VOXEL = {0: 1, 1: 2, 2: 4, 3: 4, 4: 8, 6: 2, 12: 2}


def _check_size(path, head):
    """The voxels (and extended header) the header claims, checked against the file before mrcfile reads them: in
    each byte order that reads as a map (mrcfile may take the one the machine stamp does not say: fuzzing found a
    1 kB file it then read as 1.3 GB)."""
    if len(head) < HEADER_BYTES:
        return  # mrcfile says what is missing
    compressed = read_head(path, 2, decompress=False) == GZIP_MAGIC
    size = None if compressed else os.path.getsize(path)
    stamp = head[212:214]
    stated = ">" if stamp == b"\x11\x11" else "<" if stamp in (b"\x44\x41", b"\x44\x44") else None
    readings = {
        order: struct.unpack_from(order + "4i", head, 0) + struct.unpack_from(order + "i", head, 92) for order in "<>"
    }
    plausible = [order for order, (nc, nr, ns, mode, _) in readings.items() if min(nc, nr, ns) > 0 and mode in MODES]
    for order in plausible or [stated or "<"]:
        nc, nr, ns, mode, extended = readings[order]
        if extended < 0 or (size is not None and HEADER_BYTES + extended > size):
            raise VolumeReadError(
                path, "an extended header (NSYMBT) within the file", f"NSYMBT = {extended} in a file of {size} bytes"
            )
        if compressed and extended > max_volume_bytes():
            raise VolumeReadError(path, "an extended header (NSYMBT) of a sensible size", f"NSYMBT = {extended}")
        if not plausible:
            if stated is not None and min(nc, nr, ns) <= 0:
                raise VolumeReadError(
                    path, "positive NC, NR, NS (the map's columns, rows, sections)", f"{nc}, {nr}, {ns}"
                )
            return  # no byte order reads as a map: mrcfile says what is wrong
        available = None if size is None else size - HEADER_BYTES - extended
        if mode == 101:  # 4-bit voxels, two to a byte along each row
            check_claimed_size(path, ((nc + 1) // 2, nr, ns), 1, available, "the MRC header (mode 101)")
        else:
            check_claimed_size(path, (nc, nr, ns), BYTES_PER_VOXEL[mode], available, "the MRC header")


def _plausible_header(head):
    """True when the first 16 bytes read as positive NC, NR, NS and a known MODE in either byte order (pre-2000 MRC)."""
    if len(head) < HEADER_BYTES:
        return False
    for order in "<>":
        nc, nr, ns, mode = struct.unpack_from(order + "4i", head, 0)
        if min(nc, nr, ns) > 0 and mode in MODES:
            return True
    return False


def _cell_steps(header, voxel_size):
    """3×3 matrix whose columns are one voxel step along crystal X, Y, Z in Å (orthogonalised, a along x)."""
    a, b, c = (float(v) for v in (header.cella.x, header.cella.y, header.cella.z))
    samples = [max(int(n), 1) for n in (header.mx, header.my, header.mz)]
    if min(a, b, c) <= 0:
        sizes = [float(v) or 1.0 for v in (voxel_size.x, voxel_size.y, voxel_size.z)]
        return np.diag(sizes)
    alpha, beta, gamma = np.radians(
        [float(header.cellb.alpha or 90), float(header.cellb.beta or 90), float(header.cellb.gamma or 90)]
    )
    cos_a, cos_b, cos_g, sin_g = np.cos(alpha), np.cos(beta), np.cos(gamma), np.sin(gamma)
    c_y = (cos_a - cos_b * cos_g) / sin_g
    cell = np.array(
        [
            [a, b * cos_g, c * cos_b],
            [0.0, b * sin_g, c * c_y],
            [0.0, 0.0, c * np.sqrt(max(1.0 - cos_b**2 - c_y**2, 0.0))],
        ]
    )
    cell[np.abs(cell) < 1e-12 * max(a, b, c)] = 0.0
    return cell / np.array(samples, dtype=np.float64)
