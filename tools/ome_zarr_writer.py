"""Writes OME-Zarr images with zarr-python (a development and bench dependency, not the extension's): NGFF 0.4 on
Zarr format 2, NGFF 0.5 on Zarr format 3 (optionally sharded), a pyramid of levels that halve each spatial axis.

The tests write their stores with it, so that the extension's own reader (core/io/ome_zarr.py) is checked against
the reference implementation's files; the large bench writes a store larger than memory with :func:`write_by_chunks`.

    python tools/ome_zarr_writer.py INPUT OUTPUT.ome.zarr [--version 0.5] [--levels 4]   # an axis-aligned volume
"""

import argparse
import os
import sys

import numpy as np


def _compressor(name, zarr_format):
    import numcodecs
    from zarr.codecs import BloscCodec, GzipCodec, ZstdCodec

    if name is None:
        return None
    if zarr_format == 2:
        return {
            "blosc": numcodecs.Blosc(cname="zstd", clevel=3, shuffle=numcodecs.Blosc.SHUFFLE),
            "zstd": numcodecs.Zstd(level=3),
            "gzip": numcodecs.GZip(level=4),
            "zlib": numcodecs.Zlib(level=4),
            "lz4": numcodecs.LZ4(),
        }[name]
    return {"blosc": BloscCodec(cname="zstd", clevel=3), "zstd": ZstdCodec(level=3), "gzip": GzipCodec(level=4)}[name]


def multiscales(axes, units, scales, translation=None, name="image", version="0.5"):
    """NGFF multiscales metadata for levels whose spatial scale doubles per level (``scales``: level 0's, per
    axis of ``axes``; non-spatial axes keep 1)."""
    axis_items = []
    for axis in axes:
        kind = {"t": "time", "c": "channel"}.get(axis, "space")
        item = {"name": axis, "type": kind}
        if kind == "space":
            item["unit"] = units
        axis_items.append(item)
    datasets = []
    for level, scale in enumerate(scales):
        transformations = [{"type": "scale", "scale": [float(s) for s in scale]}]
        if translation is not None:
            shift = [
                float(t) + (0.5 * float(s) - 0.5 * float(s0) if a not in "tc" else 0.0)
                for a, t, s, s0 in zip(axes, translation, scale, scales[0])
            ]
            transformations.append({"type": "translation", "translation": shift})
        datasets.append({"path": str(level), "coordinateTransformations": transformations})
    result = {"axes": axis_items, "datasets": datasets, "name": name}
    if version == "0.4":
        result["version"] = "0.4"
    return [result]


def level_scales(axes, scale0, count):
    """Each level's scale: level 0's times 2^level on the spatial axes (every level halves them)."""
    return [[s * (2.0**level if axes[a] not in "tc" else 1.0) for a, s in enumerate(scale0)] for level in range(count)]


def halve(array, axes):
    """One pyramid step: the spatial axes (store order) block-averaged by 2 (odd ends padded by repetition)."""
    out = np.asarray(array, dtype=np.float32)
    for a, name in enumerate(axes):
        if name in "tc" or out.shape[a] < 2:
            continue
        if out.shape[a] % 2:
            out = np.concatenate([out, np.take(out, [-1], axis=a)], axis=a)
        out = 0.5 * (
            np.take(out, np.arange(0, out.shape[a], 2), axis=a) + np.take(out, np.arange(1, out.shape[a], 2), axis=a)
        )
    return out.astype(array.dtype) if np.issubdtype(array.dtype, np.floating) else np.rint(out).astype(array.dtype)


def write(
    path,
    data,
    axes="zyx",
    scale=(1.0, 1.0, 1.0),
    units="micrometer",
    levels=3,
    version="0.5",
    chunks=None,
    shards=None,
    compressor="blosc",
    translation=None,
    channel_names=None,
    name="image",
    dimension_separator="/",
):
    """An OME-Zarr image of ``data`` (in ``axes`` order) and ``levels`` levels made by :func:`halve`; returns the
    level arrays written (store order)."""
    import zarr

    zarr_format = 2 if version == "0.4" else 3
    pyramid = [np.asarray(data)]
    for _ in range(levels - 1):
        pyramid.append(halve(pyramid[-1], axes))
    group = zarr.open_group(path, mode="w", zarr_format=zarr_format)
    for level, values in enumerate(pyramid):
        level_chunks = tuple(min(c, n) for c, n in zip(chunks or values.shape, values.shape))
        options = {"chunks": level_chunks, "compressors": _compressor(compressor, zarr_format)}
        if zarr_format == 2:
            options["chunk_key_encoding"] = {"name": "v2", "separator": dimension_separator}
        if shards is not None and zarr_format == 3:
            options["shards"] = tuple(min(-(-n // c) * c, s) for s, c, n in zip(shards, level_chunks, values.shape))
        array = group.create_array(str(level), shape=values.shape, dtype=values.dtype, **options)
        array[...] = values
    attributes = {
        "multiscales": multiscales(axes, units, level_scales(axes, scale, len(pyramid)), translation, name, version)
    }
    if channel_names:
        attributes["omero"] = {"channels": [{"label": n, "color": "FFFFFF"} for n in channel_names]}
    group.attrs.update(attributes if version == "0.4" else {"ome": dict(attributes, version="0.5")})
    return pyramid


def write_volume(path, volume, version="0.5", levels=3, chunks=(64, 64, 64), shards=None, name=None):
    """A core.volume.Volume with an axis-aligned affine as an OME-Zarr in millimetres, true to its place: its
    x, y, z as the store's z, y, x, its spacing as the scale and its first voxel's centre as the translation."""
    if not np.allclose(volume.affine[:3, :3], np.diag(np.diag(volume.affine)[:3])) or np.any(
        np.diag(volume.affine)[:3] <= 0
    ):
        raise ValueError(f"an axis-aligned affine of positive spacings, found {volume.affine[:3, :3].tolist()}")
    return write(
        path,
        np.transpose(volume.data, (2, 1, 0)),
        "zyx",
        scale=tuple(np.diag(volume.affine)[:3][::-1]),
        units="millimeter",
        levels=levels,
        version=version,
        chunks=chunks,
        shards=shards,
        translation=tuple(volume.affine[:3, 3][::-1]),
        name=name or volume.name,
    )


def write_by_chunks(
    path,
    shapes,
    dtype,
    block,
    axes="zyx",
    scale=(1.0, 1.0, 1.0),
    units="micrometer",
    chunks=(128, 128, 128),
    workers=2,
    progress=None,
):
    """A Zarr 3 / NGFF 0.5 image too large to hold: level l of ``shapes[l]`` filled chunk by chunk with
    ``block(level, slices)`` (a picklable function) in ``workers`` processes; chunks ``block`` returns None for
    (all background) are not written (Zarr reads them as the fill value 0)."""
    import concurrent.futures
    import itertools

    import zarr

    group = zarr.open_group(path, mode="w", zarr_format=3)
    for level, shape in enumerate(shapes):
        group.create_array(
            str(level), shape=shape, dtype=dtype, chunks=chunks, compressors=_compressor("blosc", 3), fill_value=0
        )
    group.attrs.update(
        {
            "ome": {
                "version": "0.5",
                "multiscales": multiscales(axes, units, level_scales(axes, scale, len(shapes)), None, "large", "0.5"),
            }
        }
    )
    tasks = []
    for level, shape in enumerate(shapes):
        for index in itertools.product(*[range(-(-n // c)) for n, c in zip(shape, chunks)]):
            tasks.append(
                (path, level, tuple((i * c, min((i + 1) * c, n)) for i, c, n in zip(index, chunks, shape)), block)
            )
    with concurrent.futures.ProcessPoolExecutor(workers) as pool:
        for done, _ in enumerate(pool.map(_write_chunk, tasks, chunksize=8)):
            if progress is not None and done % 256 == 0:
                progress(done, len(tasks))
    return len(tasks)


def _write_chunk(task):
    import zarr

    path, level, bounds, block = task
    values = block(level, tuple(slice(lo, hi) for lo, hi in bounds))
    if values is not None:
        zarr.open_array(os.path.join(path, str(level)), mode="r+")[tuple(slice(lo, hi) for lo, hi in bounds)] = values


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("input")
    parser.add_argument("output")
    parser.add_argument("--version", choices=("0.4", "0.5"), default="0.5")
    parser.add_argument("--levels", type=int, default=3)
    parser.add_argument("--chunks", type=int, default=64)
    args = parser.parse_args(argv)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import source_package

    source_package.install()
    from voxel_optics.core import io as core_io

    volume = core_io.read(args.input)
    write_volume(args.output, volume, args.version, args.levels, (args.chunks,) * 3)
    print(f"{args.output}: {volume.shape} (x, y, z) in {args.levels} levels (NGFF {args.version})")


if __name__ == "__main__":
    main()
