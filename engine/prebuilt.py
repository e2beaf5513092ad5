"""The render kernel compiled when the extension is built, shipped in its platform's zip, installed in a second.

Compiling engine/jit takes a minute of one core per grid storage type (engine/compile_ahead.py), which a new user
would wait for before the first engine image. So ``tools/build.py build`` compiles it on the machine that builds
the zips, for each Python Blender ships, and puts numba's cache files into the zip of that machine's platform:
``engine/prebuilt/<tag>/<storage>/`` (tag: python, numba and platform, e.g. ``py313-numba0.68.1-linux-x64``) with
a ``manifest.json``. A compile-ahead worker then *installs* them into the user's numba cache instead of compiling
(:func:`install`), when the manifest is for these sources (the digest of engine/jit), this Python, numba and
platform, and the CPU has every feature of the baseline they were compiled for (:data:`TARGET`).

The kernel is compiled for a CPU baseline, not the build machine's own CPU: ``x86-64-v3`` (AVX2, FMA, BMI2: Intel
since Haswell, 2013; AMD since Excavator, 2015). Measured on these 2 cores (AMD Zen 3), MRI head at 512²: its
images are bit-identical to the kernel compiled for the host, and MIP, emission–absorption and shaded renders take
the same time within ±3 % (x86-64-v2: +10 % for EA and shaded; generic x86-64: +10–30 %). A CPU without those
features gets the kernel compiled for itself, as before.

numba's cache files are made for the process that wrote them; three things differ on the user's machine and are
rewritten through numba's own cache objects (numba.core.caching, the two numba versions of deps/engine.txt):

- the source stamp (numba 0.61: the file's modification time and size; 0.68: a hash of its content) → that of
  the installed file (``IndexDataCacheFile`` made by the live function carries it);
- the codegen's "magic tuple" in each entry's key (target triple, CPU name, CPU features) → this process's: the
  code is the baseline's, which this CPU runs (checked first);
- the package the types and modules were pickled under (``voxel_optics`` at build time, ``bl_ext.<repo>.
  voxel_optics`` installed): the build's names are aliases of the loaded modules while the files are read, and
  the entries are written again under the loaded names.

Each entry's hash of the function's bytecode is compared, never rewritten: a kernel of other sources is not
installed. Entries are added with numba's own ``IndexDataCacheFile.save`` (one process at a time: compile_ahead
runs one worker for all storage types when it installs).
"""

import json
import os
import pickle
import platform
import sys

TARGET = "x86-64-v3"
"""The CPU the shipped kernel is compiled for (numba's NUMBA_CPU_NAME; features "" = the CPU's own set)."""
TARGET_FEATURES = (
    "sse3",
    "ssse3",
    "sse4.1",
    "sse4.2",
    "popcnt",
    "cx16",
    "sahf",
    "avx",
    "avx2",
    "bmi",
    "bmi2",
    "f16c",
    "fma",
    "lzcnt",
    "movbe",
    "xsave",
)
"""LLVM's names of what x86-64-v3 needs beyond x86-64 (the psABI's levels v2 and v3)."""
FOLDER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "prebuilt")
MANIFEST = "manifest.json"


class PrebuiltError(Exception):
    """The shipped kernel cannot be used here (the message says why); the worker compiles instead."""


def this_platform():
    """Blender's platform name of this machine: linux-x64, macos-arm64, windows-x64 …"""
    machine = platform.machine().lower()
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(machine, machine)
    system = {"darwin": "macos"}.get(platform.system().lower(), platform.system().lower())
    return f"{system}-{machine}"


def tag(numba_version, python=None, platform_name=None):
    """``py313-numba0.68.1-linux-x64``: what a prebuilt kernel was compiled for."""
    major, minor = python or sys.version_info[:2]
    return f"py{major}{minor}-numba{numba_version}-{platform_name or this_platform()}"


def find(digest, numba_version, storages, folder=None):
    """The folder of the shipped kernel for these sources (``digest``), this Python, numba and platform, holding
    every one of ``storages``, in ``folder`` (default FOLDER); None when the zip carries none (another platform,
    another Python, other sources)."""
    path = os.path.join(folder or FOLDER, tag(numba_version))
    try:
        with open(os.path.join(path, MANIFEST)) as handle:
            manifest = json.load(handle)
    except (OSError, ValueError):
        return None
    if manifest.get("digest") != digest or not set(storages) <= set(manifest.get("storages", ())):
        return None
    return path


def missing_features(host=None):
    """The features of TARGET this CPU lacks ([] when it runs the shipped kernel); ``host``: a name → bool
    mapping (default llvmlite's view of this CPU)."""
    if host is None:
        from llvmlite import binding

        host = binding.get_host_cpu_features()
    return [name for name in TARGET_FEATURES if not host.get(name, False)]


def manifest(path):
    with open(os.path.join(path, MANIFEST)) as handle:
        return json.load(handle)


def _cached_functions(jit):
    """{index file name: dispatcher} of every function of ``jit`` (the loaded engine.jit) that numba caches."""
    found = {}
    for name, module in list(sys.modules.items()):
        if module is None or not name.startswith(jit.__name__ + "."):
            continue
        for value in vars(module).values():
            cache = getattr(value, "_cache", None)
            cache_file = getattr(cache, "_cache_file", None)
            if cache_file is not None:
                found[cache_file._index_name] = value
    return found


class _aliases:
    """While open, the modules of package ``built`` are the loaded ones of ``live`` (pickles name the former)."""

    def __init__(self, built, live):
        self.built, self.live, self.saved = built, live, {}

    def __enter__(self):
        if self.built == self.live:
            return self
        names = {}
        for name, module in list(sys.modules.items()):
            if name == self.live or name.startswith(self.live + "."):
                names[self.built + name[len(self.live) :]] = module
        parts = self.built.split(".")
        for i in range(1, len(parts)):  # the build's parent packages (none for "voxel_optics")
            names.setdefault(".".join(parts[:i]), sys.modules.get(".".join(parts[:i])))
        for name, module in names.items():
            self.saved[name] = sys.modules.get(name)
            if module is not None:
                sys.modules[name] = module
        return self

    def __exit__(self, *exc):
        for name, module in self.saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def _read(path, index=False):
    """The pickles of one numba cache file: (version, (stamp, overloads)) of an index, else the entry's data."""
    try:
        with open(path, "rb") as handle:
            if index:
                return pickle.load(handle), pickle.loads(handle.read())
            return pickle.loads(handle.read())
    except Exception as error:  # a cut-off or foreign file: whatever the unpickler raises
        raise PrebuiltError(f"{os.path.basename(path)} cannot be read ({type(error).__name__}: {error})") from error


def install(jit, path, storage):
    """Add the shipped kernel for ``storage`` in ``path`` (a :func:`find` folder) to the numba cache of the loaded
    ``jit`` (engine.jit, imported with its cache folder chosen); returns the entries added. Raises PrebuiltError
    (nothing added) when the files are not for this numba or these sources."""
    import numba

    info = manifest(path)
    if info.get("numba") != numba.__version__:
        raise PrebuiltError(f"compiled with numba {info.get('numba')}, this is numba {numba.__version__}")
    folder = os.path.join(path, storage)
    functions = _cached_functions(jit)
    live = jit.__name__[: -len(".engine.jit")]
    planned = []
    with _aliases(info["package"], live):
        for index_name in sorted(n for n in os.listdir(folder) if n.endswith(".nbi")):
            function = functions.get(index_name)
            if function is None:
                raise PrebuiltError(f"{index_name}: no such cached function in {jit.__name__}")
            cache_file = function._cache._cache_file
            version, (_stamp, overloads) = _read(os.path.join(folder, index_name), index=True)
            if version != cache_file._version:
                raise PrebuiltError(f"{index_name}: written by numba {version}, this is numba {cache_file._version}")
            codegen = function.targetctx.codegen()
            for (signature, _magic, code_hashes), data_name in overloads.items():
                key = function._cache._index_key(signature, codegen)
                if key[2] != code_hashes:
                    raise PrebuiltError(f"{index_name}: compiled from other code than this {function.__name__}")
                planned.append((function, key, _read(os.path.join(folder, data_name))))
        for function, key, data in planned:  # every file read and checked: now add them
            function._cache._impl.locator.ensure_cache_path()
            function._cache._cache_file.save(key, data)
    return len(planned)
