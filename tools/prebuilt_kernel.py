"""Compiles the engine's kernel into the zip of this machine's platform (engine/prebuilt.py): the first engine image
after an install then waits for no compiler.

python tools/prebuilt_kernel.py ZIP   → adds engine/prebuilt/<tag>/ to ZIP for each Python of build.PYTHONS found

Each Python's kernel is compiled by the extension's own compile-ahead worker (engine/compile_ahead.py, with its
inliner fix) with NUMBA_CPU_NAME=x86-64-v3 (engine.prebuilt.TARGET), one process per grid storage type in
parallel, into ~/.cache/voxel-optics/prebuilt/<digest of engine/jit>/<tag>/, which later builds reuse while
engine/jit is unchanged. Python 3.13 is this interpreter (.venv: numba 0.68.1 from deps/engine.txt); Python 3.11
runs in a venv of its own beside that cache, holding the manifest's cp311 numba and llvmlite wheels and the numpy
of the newest Blender on 3.11 (deps/matrix.txt). A Python not found here, or a machine that is not x86-64 with the
target's features, is skipped with a warning: that zip's users get the kernel compiled on their machine, as the
zips for the other platforms do (they would need a build on their own platform).
"""

import glob
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.join(os.path.expanduser("~"), ".cache", "voxel-optics", "prebuilt")
PACKAGE = "voxel_optics"
"""The package name the build imports the extension under (engine.prebuilt rewrites it to the installed one)."""


def _module(name):
    """engine/<name>.py as a module of its own (neither needs the extension's package to be imported)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_vo_{name}", os.path.join(ROOT, "engine", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


compile_ahead, prebuilt = _module("compile_ahead"), _module("prebuilt")


def _warn(message):
    print(f"prebuilt kernel: {message}", file=sys.stderr)


def _numpy_for(python):
    """The numpy of the newest Blender on ``python`` (deps/matrix.txt)."""
    found = None
    for line in open(os.path.join(ROOT, "deps", "matrix.txt")):
        fields = line.split("#", 1)[0].split()
        if len(fields) == 4 and fields[2] == python:
            found = fields[3]
    return found


def _interpreter(python):
    """A Python ``python`` (e.g. "3.11") with numpy and the pinned numba, or None (said why)."""
    if sys.version_info[:2] == tuple(map(int, python.split("."))):
        return sys.executable
    env = os.path.join(CACHE, f"build-env-py{python.replace('.', '')}")
    executable = os.path.join(env, "bin", "python")
    stamp = os.path.join(env, ".installed")
    if os.path.exists(stamp):
        return executable
    found = subprocess.run([os.path.join(ROOT, "tools", "find_python.sh"), python], capture_output=True, text=True)
    if found.returncode != 0:
        _warn(f"no Python {python} here ({found.stderr.strip()}): the zip carries no kernel for it")
        return None
    wheels = [
        w
        for w in glob.glob(os.path.join(ROOT, "wheels", f"*-cp{python.replace('.', '')}-*manylinux*x86_64*.whl"))
        if os.path.basename(w).split("-")[0] in ("numba", "llvmlite")
    ]
    subprocess.run([found.stdout.strip(), "-m", "venv", "--clear", env], check=True)
    subprocess.run(
        [executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", _numpy_for(python), *wheels],
        check=True,
    )
    open(stamp, "w").close()
    return executable


def _version_of(executable, package):
    result = subprocess.run(
        [executable, "-c", f"import importlib.metadata as m; print(m.version({package!r}))"],
        capture_output=True,
        text=True,
    )
    return result.stdout.strip() if result.returncode == 0 else None


def compile_for(python):
    """The folder of the kernel compiled for ``python`` (compiled now unless cached), or None (said why)."""
    executable = _interpreter(python)
    if executable is None:
        return None
    numba_version = _version_of(executable, "numba")
    if not numba_version:
        _warn(f"{executable} has no numba: the zip carries no kernel for Python {python}")
        return None
    out = os.path.join(CACHE, compile_ahead.source_digest(), prebuilt.tag(numba_version, python.split(".")))
    if os.path.exists(os.path.join(out, prebuilt.MANIFEST)):
        return out
    work = out + ".work"
    shutil.rmtree(work, ignore_errors=True)
    env = dict(os.environ, NUMBA_CPU_NAME=prebuilt.TARGET, NUMBA_CPU_FEATURES="", VOXEL_OPTICS_SYS_PATH="[]")
    started = time.perf_counter()
    print(
        f"prebuilt kernel: compiling for Python {python}, numba {numba_version}, {prebuilt.TARGET} (once per "
        f"version of engine/jit, about a minute)",
        flush=True,
    )
    workers = {
        storage: subprocess.Popen(
            [
                executable,
                os.path.join(ROOT, "engine", "compile_ahead.py"),
                "--root",
                ROOT,
                "--package",
                PACKAGE,
                "--cache",
                os.path.join(work, storage),
                "--storage",
                storage,
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for storage in compile_ahead.STORAGE
    }
    for storage, worker in workers.items():
        output = worker.communicate(timeout=1200)[0]
        if worker.returncode != 0:
            sys.exit(f"compiling the {storage} kernel for Python {python} failed:\n{output[-3000:]}")
        (compiled,) = glob.glob(os.path.join(compile_ahead.kernel_folder(os.path.join(work, storage)), "jit_*"))
        shutil.copytree(compiled, os.path.join(work, "files", storage))
    record = {
        "digest": compile_ahead.source_digest(),
        "python": python,
        "numba": numba_version,
        "platform": prebuilt.this_platform(),
        "target": prebuilt.TARGET,
        "package": PACKAGE,
        "storages": list(compile_ahead.STORAGE),
        "compile_seconds": round(time.perf_counter() - started, 1),
    }
    with open(os.path.join(work, "files", prebuilt.MANIFEST), "w") as handle:
        json.dump(record, handle, indent=1)
    os.replace(os.path.join(work, "files"), out)
    shutil.rmtree(work, ignore_errors=True)
    return out


def add_to_zip(zip_path, pythons):
    """Add the kernel of each of ``pythons`` that can be built here to ``zip_path``; returns the tags added."""
    if prebuilt.this_platform() != "linux-x64":
        _warn(f"built on {prebuilt.this_platform()}: only linux-x64 zips carry a compiled kernel so far")
        return []
    missing = prebuilt.missing_features()
    if missing:
        _warn(f"this CPU lacks {missing} of {prebuilt.TARGET}: it cannot check what it would compile")
        return []
    added = []
    with zipfile.ZipFile(zip_path, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        for python in pythons:
            folder = compile_for(python)
            if folder is None:
                continue
            tag = os.path.basename(folder)
            for dirpath, _dirs, names in os.walk(folder):
                for name in sorted(names):
                    path = os.path.join(dirpath, name)
                    archive.write(path, "/".join(["engine", "prebuilt", tag, os.path.relpath(path, folder)]))
            added.append(tag)
    return added


if __name__ == "__main__":
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import build

    print(add_to_zip(sys.argv[1], build.PYTHONS))
