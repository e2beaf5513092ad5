"""Coverage-guided fuzzing (atheris, libFuzzer) of every reader, the RenderSpec loader and every transfer-function
importer: mutated small files, each read in milliseconds; no exception but the documented one may leave.

    .venv/bin/python tools/fuzz.py [TARGET ...] [--runs N] [--seconds S] [--report PATH] [--list]

Each target runs in its own process: a seed corpus (tiny files its format's own library writes, the sample specs,
the shared preset files and the first bytes of the shared volumes), libFuzzer's mutations of them, each written to a
file and read the way the extension reads it. A run fails on an exception other than the target's documented error
type (core.io.VolumeReadError for readers, core.spec.SpecError for specs, ValueError for transfer-function files),
on a read longer than 5 s (a hang), or on memory over the stated bound (--rss-limit-mb, default 2048; readers may
allocate at most $VOXEL_OPTICS_MAX_VOLUME_BYTES, set here to 64 MiB). A failing input is kept in
out/fuzz/<target>/crash-*; out/fuzz/report.json has the runs, seconds, peak memory and result per target.
`make fuzz` runs 100 000 inputs per target; CI runs a short pass (--seconds 15 each).
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
OUT = os.path.join(ROOT, "out", "fuzz")
MAX_VOLUME_BYTES = 64 * 2**20  # a reader makes a few copies of a volume: the peak stays well inside the bound
GROWTH_KEPT_MB = 200  # an input that raises the process's peak memory by more is kept as crashes/peak-*

# target → (the file name each input is written to, the kind of reader: its documented error follows from it)
TARGETS = {
    "nifti": ("input.nii", "reader"),
    "nifti_gz": ("input.nii.gz", "reader"),
    "nrrd": ("input.nrrd", "reader"),
    "tiff": ("input.tif", "reader"),
    "mrc": ("input.mrc", "reader"),
    "npy": ("input.npy", "reader"),
    "npz": ("input.npz", "reader"),
    "raw": ("input.raw", "reader"),
    "opendx": ("input.dx", "reader"),
    "dicom": ("input.dcm", "reader"),
    "vdb": ("input.vdb", "reader"),
    "vdb_blosc": ("input.vdb", "blosc"),  # the sizes check before OpenVDB's own reader reads a Blosc file
    "spec": ("spec.json", "spec"),
    "slicer_xml": ("presets.xml", "transfer"),
    "slicer_vp": ("preset.vp", "transfer"),
    "paraview_json": ("colormaps.json", "transfer"),
    "lut": ("map.lut", "transfer"),
    "label_table": ("labels.txt", "labels"),  # 3D Slicer colour tables and ITK-SNAP label files (core.labels)
}
FORMAT_OF = {"nifti_gz": "nifti", "npy": "numpy", "npz": "numpy"}
RAW_OPTIONS = {"raw_shape": (4, 4, 4), "raw_dtype": "uint16", "raw_byte_order": "little", "raw_offset": 0}


# -- in the fuzzing process ---------------------------------------------------------------------------------------


def _reader(target, path):
    from voxel_optics.core import io as core_io

    options = RAW_OPTIONS if target == "raw" else {}
    volume = core_io.read(path, format_name=FORMAT_OF.get(target, target), **options)
    # what the import does next with what was read: the value range, the histogram's percentiles
    assert volume.data.size > 0


def _spec(target, path):
    from voxel_optics.core import spec as core_spec

    spec = core_spec.RenderSpec.load(path)
    spec.output_paths()
    core_spec.RenderSpec.from_dict(spec.to_dict(), spec.base_dir)  # what Save Spec writes reads back


def _transfer(target, path):
    from voxel_optics.core import transfer_import

    load = {
        "slicer_xml": transfer_import.load_slicer_presets,
        "slicer_vp": transfer_import.load_slicer_vp,
        "paraview_json": transfer_import.load_paraview_colormaps,
        "lut": transfer_import.load_lut,
    }[target]
    result = load(path)
    for tf in result.values() if isinstance(result, dict) else result if isinstance(result, list) else [result]:
        tf.lut(16)  # what the Classify panel and the renderers sample next


def _labels(target, path):
    import numpy as np

    from voxel_optics.core import labels

    table = labels.read_table(path)
    labels.transfer_function(labels.table_for(table.values() + [0], table))  # what the import does next
    labels.indexed(np.array(table.values()), table)


def _blosc(target, path):
    from voxel_optics.core import vdbfile

    vdbfile.check_blosc_structure(path)


def _documented(kind):
    if kind == "reader":
        from voxel_optics.core.io import VolumeReadError

        return (VolumeReadError,)
    if kind == "spec":
        from voxel_optics.core.spec import SpecError

        return (SpecError,)
    if kind == "labels":
        from voxel_optics.core.labels import LabelError

        return (LabelError,)
    return (ValueError,)


def fuzz_one(target, corpus, runs, seconds, rss_limit_mb, crash_dir, strict=False):
    """Run in the child process: atheris over one target (never returns; libFuzzer exits)."""
    import atheris

    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import source_package

    os.environ["VOXEL_OPTICS_MAX_VOLUME_BYTES"] = str(MAX_VOLUME_BYTES)
    if strict:
        os.environ["VOXEL_OPTICS_STRICT_READERS"] = "1"
    with atheris.instrument_imports():
        source_package.install()
        import voxel_optics.core.io  # noqa: F401  the readers, instrumented for coverage
        import voxel_optics.core.labels  # noqa: F401
        import voxel_optics.core.spec  # noqa: F401
        import voxel_optics.core.transfer_import  # noqa: F401
        import voxel_optics.core.vdbfile  # noqa: F401
    if target == "vdb":  # our own reader only: OpenVDB's C++ one (Blosc files) leaks and is not ours to fix
        from voxel_optics.core import _deps, vdbfile

        _deps.openvdb = lambda: vdbfile
    name, kind = TARGETS[target]
    work = os.path.join("/dev/shm" if os.path.isdir("/dev/shm") else crash_dir, f"voxel-optics-fuzz-{os.getpid()}")
    os.makedirs(work, exist_ok=True)
    path = os.path.join(work, name)
    read = {"reader": _reader, "spec": _spec, "transfer": _transfer, "blosc": _blosc, "labels": _labels}[kind]
    allowed = _documented(kind)

    import hashlib
    import resource

    def one_input(data):
        with open(path, "wb") as handle:
            handle.write(data)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        try:
            read(target, path)
        except allowed:
            pass
        grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) // 1024
        if grown > GROWTH_KEPT_MB:  # kept for a look: the input that raised the peak
            name = f"peak-{grown}MB-{hashlib.sha1(data).hexdigest()[:12]}"
            with open(os.path.join(crash_dir, name), "wb") as handle:
                handle.write(data)

    atheris.Setup(
        [
            sys.argv[0],
            corpus,
            f"-runs={runs}",
            f"-max_total_time={seconds}",
            "-timeout=5",
            f"-rss_limit_mb={rss_limit_mb}",
            "-max_len=65536",
            f"-artifact_prefix={crash_dir}/",
            "-print_final_stats=1",
        ],
        one_input,
    )
    atheris.Fuzz()


# -- seeds --------------------------------------------------------------------------------------------------------


def write_seeds(target, folder):
    """Small valid files of the target's format, and the first bytes of the shared files of it."""
    import numpy as np

    os.makedirs(folder, exist_ok=True)
    volume = (np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6) * 7) - 50
    path = os.path.join(folder, "seed")
    if target in ("nifti", "nifti_gz"):
        import nibabel

        suffix = ".nii.gz" if target == "nifti_gz" else ".nii"
        nibabel.save(nibabel.Nifti1Image(volume, np.diag([0.5, 0.7, 2.0, 1.0])), path + "-1" + suffix)
        nibabel.save(nibabel.Nifti2Image(volume.astype(np.float32), np.eye(4)), path + "-2" + suffix)
        colin = os.path.join(SHARED, "volumes", "mri_head_colin27.nii.gz")
        _head(colin, path + "-colin" + suffix, gz=target == "nifti")
    elif target == "nrrd":
        import nrrd

        nrrd.write(path + "-raw.nrrd", volume, {"space": "left-posterior-superior", "encoding": "raw"})
        nrrd.write(path + "-gz.nrrd", volume.astype(np.float32), {"encoding": "gzip", "spacings": [1.0, 2.0, 3.0]})
        _head(os.path.join(SHARED, "volumes", "ct_chest_lung1.nrrd"), path + "-ct.nrrd")
    elif target == "tiff":
        import tifffile

        tifffile.imwrite(path + "-stack.tif", volume.astype(np.uint8))
        tifffile.imwrite(path + "-ome.ome.tif", volume.astype(np.uint16), metadata={"axes": "ZYX"}, ome=True)
        _head(os.path.join(SHARED, "volumes", "microscopy_nuclei.tif"), path + "-nuclei.tif")
    elif target == "mrc":
        import mrcfile

        with mrcfile.new(path + "-1.mrc", overwrite=True) as mrc:
            mrc.set_data(volume.astype(np.float32))
            mrc.voxel_size = 1.5
        _head(os.path.join(SHARED, "volumes", "xray_density_1jzv.ccp4"), path + "-1jzv.ccp4")
    elif target == "npy":
        np.save(path + "-1.npy", volume)
        np.save(path + "-2.npy", volume.astype(">f4"))
    elif target == "npz":
        np.savez(path + "-1.npz", volume=volume, affine=np.diag([1.0, 2.0, 3.0, 1.0]))
        np.savez_compressed(path + "-2.npz", volume=volume.astype(np.float32), spacing=np.array([1.0, 1.0, 2.0]))
    elif target == "raw":
        with open(path + ".raw", "wb") as handle:
            handle.write(np.arange(64, dtype="<u2").tobytes())
    elif target == "opendx":
        with open(path + ".dx", "w") as handle:
            handle.write(_dx_text(volume.astype(np.float64)))
        _head(os.path.join(SHARED, "volumes", "protein_potential_mache.dx.gz"), path + "-mache.dx", gz=True)
    elif target == "dicom":
        _dicom(path + ".dcm", volume[0])
    elif target == "vdb":
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import source_package

        source_package.install()
        from voxel_optics.core import vdbfile

        grid = vdbfile.FloatGrid(0.0)
        grid.copyFromArray(volume.astype(np.float32))
        grid.name = "density"
        vdbfile.write(path + ".vdb", [grid])
        vdbfile.write(path + "-z.vdb", [grid], compression="zip") if _accepts_compression(vdbfile) else None
    elif target == "vdb_blosc":  # written by the compiled OpenVDB, which compresses with Blosc
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import source_package

        source_package.install()
        from voxel_optics.core import _deps

        openvdb = _deps.compiled_openvdb()
        grid = openvdb.FloatGrid()
        grid.copyFromArray(volume.astype(np.float32))
        grid.name = "density"
        openvdb.write(path + ".vdb", grids=[grid])
    elif target == "label_table":  # a 3D Slicer colour table and an ITK-SNAP label file, as each documents it
        with open(os.path.join(folder, "colors.ctbl"), "w") as handle:
            handle.write("# Color table file\n0 Background 0 0 0 0\n1 liver 221 130 101 255\n7 kidney 185 102 83 128\n")
        with open(os.path.join(folder, "labels.txt"), "w") as handle:
            handle.write(
                '# ITK-SnAP Label Description File\n    0  0  0  0  0  0  0  "Clear Label"\n'
                '    1 255 0  0  1  1  1  "Label 1"\n    2  0 255 0 0.5 0  1  "Left hippocampus"\n'
            )
    elif target == "spec":
        for spec in sorted(os.listdir(os.path.join(ROOT, "sample_data", "specs"))):
            shutil.copy(os.path.join(ROOT, "sample_data", "specs", spec), os.path.join(folder, spec))
    else:
        files = {
            "slicer_xml": ["slicer_presets.xml"],
            "paraview_json": ["paraview_colormaps.json"],
            "lut": [n for n in sorted(os.listdir(os.path.join(SHARED, "presets"))) if n.endswith(".lut")],
            "slicer_vp": [],
        }[target]
        for name in files:
            shutil.copy(os.path.join(SHARED, "presets", name), os.path.join(folder, name))
        if target == "slicer_vp":
            with open(path + ".vp", "w") as handle:
                handle.write("1\n4 0 0 100 1\n2 0 1\n12 0 0 0 0 100 1 1 1 200 1 0 0\n")
    return sorted(os.listdir(folder))


def _accepts_compression(vdbfile):
    import inspect

    return "compression" in inspect.signature(vdbfile.write).parameters


def _head(source, target, n=16384, gz=False):
    """The first ``n`` bytes of a shared file (of its inflated content when ``gz``): a truncated real file."""
    import gzip

    if not os.path.exists(source):
        return
    with (gzip.open if gz else open)(source, "rb") as handle:
        data = handle.read(n)
    with open(target, "wb") as handle:
        handle.write(data)


def _dx_text(values):
    nx, ny, nz = values.shape
    lines = [f"object 1 class gridpositions counts {nx} {ny} {nz}", "origin 0 0 0"]
    lines += ["delta 0.5 0 0", "delta 0 0.5 0", "delta 0 0 0.5"]
    lines += [f"object 2 class gridconnections counts {nx} {ny} {nz}"]
    lines += [f"object 3 class array type double rank 0 items {values.size} data follows"]
    flat = values.ravel()
    lines += [" ".join(f"{v:e}" for v in flat[n : n + 3]) for n in range(0, flat.size, 3)]
    lines += ['attribute "dep" string "positions"', 'object "density" class field']
    return "\n".join(lines) + "\n"


def _dicom(path, image):
    import numpy as np
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID = CTImageStorage, generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
    ds.Modality, ds.SeriesInstanceUID, ds.StudyInstanceUID = "CT", generate_uid(), generate_uid()
    ds.Rows, ds.Columns = image.shape
    ds.PixelSpacing, ds.SliceThickness = [0.5, 0.5], 1.0
    ds.ImagePositionPatient, ds.ImageOrientationPatient = [0, 0, 0], [1, 0, 0, 0, 1, 0]
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.RescaleSlope, ds.RescaleIntercept, ds.InstanceNumber = 1, -1024, 1
    ds.PixelData = np.ascontiguousarray(image, dtype="<i2").tobytes()
    ds.save_as(path, enforce_file_format=True)


# -- the parent: one child per target, their results in one report -------------------------------------------------


def run_target(target, runs, seconds, rss_limit_mb, strict=False, out=OUT):
    folder = os.path.join(out, target)
    shutil.rmtree(folder, ignore_errors=True)
    corpus, crashes = os.path.join(folder, "corpus"), os.path.join(folder, "crashes")
    os.makedirs(crashes)
    seeds = write_seeds(target, corpus)
    started = time.perf_counter()
    command = [sys.executable, os.path.abspath(__file__), "--child", target, corpus, str(runs), str(seconds)]
    command += [str(rss_limit_mb), crashes, "strict" if strict else "lenient"]
    # large arrays always mmapped, so freeing one returns it: the peak is what one input holds, not the heap's high
    # water mark over thousands of them (glibc raises its mmap threshold after frees otherwise)
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="131072", MALLOC_TRIM_THRESHOLD_="131072")
    done = subprocess.run(command, capture_output=True, text=True, timeout=seconds + 120, env=env)
    output = done.stdout + done.stderr
    with open(os.path.join(folder, "log.txt"), "w") as handle:
        handle.write(output)
    stats = dict(re.findall(r"stat::(\w+):\s+(\d+)", output))
    found = sorted(os.listdir(crashes))
    return {
        "target": target,
        "seeds": len(seeds),
        "runs": int(stats.get("number_of_executed_units", 0)),
        "seconds": round(time.perf_counter() - started, 1),
        "peak_rss_mb": int(stats.get("peak_rss_mb", 0)),
        "exit_status": done.returncode,
        "crashes": found,
        "failure": _failure(output) if done.returncode else None,
    }


def _failure(output):
    """The first lines of what went wrong (the uncaught exception, a timeout or the memory limit)."""
    lines = output.splitlines()
    for n, line in enumerate(lines):
        if "Uncaught Python exception" in line or "ERROR: libFuzzer" in line:
            return "\n".join(lines[n : n + 25])
    return "\n".join(lines[-25:])


def main(argv):
    if argv[:1] == ["--child"]:
        target, corpus, runs, seconds, rss, crashes, strict = argv[1:8]
        fuzz_one(target, corpus, int(runs), int(seconds), int(rss), crashes, strict == "strict")
        return 0
    parser = argparse.ArgumentParser(prog="tools/fuzz.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("targets", nargs="*", metavar="TARGET", help=f"default all: {', '.join(TARGETS)}")
    parser.add_argument("--runs", type=int, default=100_000, help="inputs per target (default 100 000)")
    parser.add_argument("--seconds", type=int, default=600, help="at most this long per target (default 600)")
    parser.add_argument("--rss-limit-mb", type=int, default=2048, help="peak memory per target (default 2048)")
    parser.add_argument("--out", default=OUT, help="the work folder: corpora, kept inputs, logs (default out/fuzz)")
    parser.add_argument("--report", help="the report (default OUT/report.json)")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="a TypeError, AttributeError or NameError in a reader fails (VOXEL_OPTICS_STRICT_READERS=1, as in the "
        "tests): our own mistakes, which a user would see as 'cannot parse'",
    )
    parser.add_argument("--list", action="store_true", help="list the targets")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(TARGETS))
        return 0
    unknown = sorted(set(args.targets) - set(TARGETS))
    if unknown:
        parser.error(f"unknown targets {unknown}; known: {', '.join(TARGETS)}")
    results = []
    for target in args.targets or list(TARGETS):
        result = run_target(target, args.runs, args.seconds, args.rss_limit_mb, args.strict, args.out)
        results.append(result)
        verdict = "ok" if result["exit_status"] == 0 else f"FAILED ({len(result['crashes'])} input(s) kept)"
        print(
            f"fuzz: {target}: {result['runs']} inputs in {result['seconds']} s, peak {result['peak_rss_mb']} MB: "
            f"{verdict}",
            flush=True,
        )
        if result["failure"]:
            print(result["failure"], flush=True)
    args.report = args.report or os.path.join(args.out, "report.json")
    os.makedirs(os.path.dirname(os.path.abspath(args.report)), exist_ok=True)
    with open(args.report, "w") as handle:
        json.dump({"format": "voxel_optics.FuzzReport/1", "targets": results}, handle, indent=2)
    failed = [r["target"] for r in results if r["exit_status"] != 0]
    print(f"fuzz: {len(results) - len(failed)}/{len(results)} targets passed; report {args.report}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
