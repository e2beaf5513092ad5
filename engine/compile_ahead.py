"""Compiling the render kernel ahead, in worker processes, so that Blender never freezes on numba's compiler.

The kernel (engine/jit) takes about a minute of one core to compile per grid storage type (engine.kernel.STORAGE)
and is then cached on disk. :func:`start` — called when the extension is enabled and again by a render that finds
the cache cold — launches one worker process per storage type not yet compiled (in parallel: one core each);
each compiles into the same cache folder the Blender process reads, then writes a marker,
``ready-<storage>-<python>-<numba>``. A render calls :func:`wait`, which returns once the marker exists (the
kernel then loads from the cache in well under a second), and tells its ``status`` callable how long it has
waited; the viewport asks :func:`pending` instead and draws a note while it is busy.

Workers are separate processes so that Blender's UI thread is never blocked (a thread in Blender's process
would hold the GIL while numba compiles) and can use a second core. They run this file as a script with the
interpreter Blender runs (``sys.executable``: Blender's bundled Python, the bpy module's Python, or a distro's
python3; a Blender binary itself is run with ``-b --python``), the parent's ``sys.path`` (numba lives in the
extension's site-packages; passed as VOXEL_OPTICS_SYS_PATH, which Blender's own Python does not ignore as it
does PYTHONPATH) and the extension's own package name, so that numba's cache keys are the ones the
Blender process looks up. A worker refreshes its ``compiling-<storage>-<python>-<numba>`` file every second;
one older than STALE_SECONDS belongs to a worker that died, and :func:`start` replaces it. Disabling the extension
ends this process's workers (:func:`stop`).

Where the zip carries the kernel compiled when it was built (engine/prebuilt.py: linux-x64 zips, both Pythons),
one worker installs it for every storage type instead, in about a second, and the markers say ``"prebuilt"``;
on a CPU without the features it was compiled for, that worker compiles as above (and starts the others).

Only inside a worker, numba's IR inliner gets a fix for a known compile-time problem (numba issue #8989 and
PR #9245: ``InlineWorker.inline_ir`` deep-copies the callee's whole scope once per basic block): one copy memo
per inlining instead of one per block — the same IR, in half the time (107 → 56 s for one storage type on
these 2 cores). It is applied only to the numba versions pinned in deps/engine.txt, whose code it was read
against; the Blender process's numba is never changed.
"""

import functools
import hashlib
import json
import os
import subprocess
import sys
import threading
import time

STORAGE = ("int16", "float32")  # engine.kernel.STORAGE (not imported: that module imports numpy)
STALE_SECONDS = 15.0
"""A compiling-* file not refreshed for this long belongs to a worker that is gone."""
PATCHED_NUMBA = ("0.61.2", "0.68.1")
"""The numba versions whose inliner the worker's fix was read against (deps/engine.txt)."""
JIT_FOLDER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "jit")
_workers = []  # this process's workers, reaped as they finish (no zombie processes left behind)


def _reap():
    _workers[:] = [worker for worker in _workers if worker.poll() is None]


@functools.lru_cache(maxsize=None)
def source_digest(folder=JIT_FOLDER):
    """The digest of the kernel's sources (every .py in engine/jit): one cache folder per version of them."""
    digest = hashlib.blake2b(digest_size=8)
    for name in sorted(os.listdir(folder)):
        if name.endswith(".py"):
            with open(os.path.join(folder, name), "rb") as handle:
                digest.update(name.encode() + b"\0" + handle.read())
    return digest.hexdigest()


def kernel_folder(cache_dir):
    """Where the kernel of these sources is cached under numba's cache folder ``cache_dir``."""
    return os.path.join(cache_dir, f"voxel-optics-kernel-{source_digest()}")


@functools.lru_cache(maxsize=None)
def _numba_version():
    import importlib.metadata

    try:
        return importlib.metadata.version("numba")
    except importlib.metadata.PackageNotFoundError:
        return "none"


def _tag(storage):
    """``storage`` for this Python and numba: numba's cache entries are per interpreter and numba version, so a
    kernel compiled for one is not ready for another sharing the folder."""
    return f"{storage}-py{sys.version_info[0]}{sys.version_info[1]}-numba{_numba_version()}"


def _marker(cache_dir, storage):
    return os.path.join(kernel_folder(cache_dir), f"ready-{_tag(storage)}")


def _lock(cache_dir, storage):
    return os.path.join(kernel_folder(cache_dir), f"compiling-{_tag(storage)}")


def _log(cache_dir, storage):
    return os.path.join(kernel_folder(cache_dir), f"worker-{_tag(storage)}.log")


def ready(cache_dir, storage):
    """True when a worker (or an earlier session) finished compiling ``storage`` into ``cache_dir``."""
    return cache_dir is not None and os.path.exists(_marker(cache_dir, storage))


def compiling(cache_dir, storage):
    """True while a live worker compiles ``storage`` into ``cache_dir``."""
    try:
        return time.time() - os.path.getmtime(_lock(cache_dir, storage)) < STALE_SECONDS
    except (OSError, TypeError):
        return False


def pending(cache_dir, storage):
    """True while ``storage`` is being compiled and not ready: a render would wait."""
    _reap()
    return not ready(cache_dir, storage) and compiling(cache_dir, storage)


def wanted():
    """Compile ahead when numba can be imported and VOXEL_OPTICS_COMPILE_AHEAD is not "0" (then the first render
    compiles in its own process, as it would without workers)."""
    import importlib.util

    return os.environ.get("VOXEL_OPTICS_COMPILE_AHEAD", "1") != "0" and importlib.util.find_spec("numba") is not None


def _command(script_args):
    executable = sys.executable or ""
    if os.path.basename(executable).lower().startswith("blender"):  # a Blender binary runs scripts with -b
        return [executable, "-b", "--factory-startup", "--python", __file__, "--", *script_args]
    return [executable, __file__, *script_args]


def _shipped(storages):
    """The zip's prebuilt kernel (engine/prebuilt.py) for ``storages`` on this Python and numba, or None;
    VOXEL_OPTICS_PREBUILT=0 ignores it (then the workers compile, as on a platform the zip carries none for)."""
    if os.environ.get("VOXEL_OPTICS_PREBUILT", "1") == "0":
        return None
    from . import prebuilt

    return prebuilt.find(source_digest(), _numba_version(), storages)


def start(cache_dir, package, storages=STORAGE, use_prebuilt=True):
    """Launch workers for those of ``storages`` that are neither ready nor being compiled; returns their Popen
    objects ([] when there is nothing to do, no cache folder, or no way to run one). Where the zip carries the
    kernel for them (engine/prebuilt.py) one worker installs it for all of them (about a second); else one worker
    per storage type compiles it (a minute each, in parallel). ``package``: the extension's package name (this
    module's package's parent, e.g. ``bl_ext.user_default.voxel_optics``)."""
    if cache_dir is None or not sys.executable:
        return []
    os.makedirs(kernel_folder(cache_dir), exist_ok=True)
    todo = [s for s in storages if not ready(cache_dir, s) and not compiling(cache_dir, s)]
    shipped = _shipped(todo) if todo and use_prebuilt else None
    groups = [todo] if shipped else [[storage] for storage in todo]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, VOXEL_OPTICS_SYS_PATH=json.dumps([p for p in sys.path if p and os.path.isdir(p)]))
    workers = []
    for group in groups:
        for storage in group:  # claimed now, refreshed by the worker
            with open(_lock(cache_dir, storage), "w") as handle:
                handle.write(json.dumps({"started": time.time()}))
        args = ["--root", root, "--package", package, "--cache", cache_dir]
        args += [arg for storage in group for arg in ("--storage", storage)]
        args += ["--prebuilt", shipped] if shipped else []
        log = open(_log(cache_dir, group[0]), "w")
        try:
            workers.append(
                subprocess.Popen(
                    _command(args),
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,  # outlives a short-lived parent (an install command, a batch job)
                )
            )
        except OSError:
            for storage in group:
                os.remove(_lock(cache_dir, storage))
        finally:
            log.close()
    _workers.extend(workers)
    return workers


def stop():
    """End this process's workers (the extension is being disabled): nothing keeps running or half-written; the
    next enable starts afresh."""
    for worker in _workers:
        if worker.poll() is None:
            worker.terminate()
    for worker in _workers:
        try:
            worker.wait(timeout=5)
        except subprocess.TimeoutExpired:
            worker.kill()
    _workers.clear()


def wait(cache_dir, storage, status=None, cancelled=None, interval=0.25):
    """Block until ``storage`` is ready or no worker compiles it; True when ready. ``status`` (a callable taking
    a line of text) hears every second how long the wait has been; ``cancelled`` (a callable) ends it early."""
    started = time.perf_counter()
    said = -1
    while pending(cache_dir, storage):
        elapsed = int(time.perf_counter() - started)
        if status is not None and elapsed != said:
            said = elapsed
            status(f"Voxel Optics: compiling the render kernel for {storage} grids (once per install): {elapsed} s")
        if cancelled is not None and cancelled():
            return False
        time.sleep(interval)
    return ready(cache_dir, storage)


# -- the worker -----------------------------------------------------------------------------------------------


def _fix_numba_inliner():
    """One deepcopy memo per inlined call instead of one per basic block (numba #8989); True when applied."""
    import copy
    import types

    import numba
    from numba.core import inline_closurecall

    worker = inline_closurecall.InlineWorker
    if numba.__version__ not in PATCHED_NUMBA or inline_closurecall.copy is not copy:
        return False
    original = worker.inline_ir

    def inline_ir(self, *args, **kwargs):
        memo = {}  # blocks share one scope: copy it once, as a deepcopy of the whole IR would
        inline_closurecall.copy = types.SimpleNamespace(deepcopy=lambda x, _=None: copy.deepcopy(x, memo))
        try:
            return original(self, *args, **kwargs)
        finally:
            inline_closurecall.copy = copy

    worker.inline_ir = inline_ir
    return True


def _heartbeat(paths, stop):
    while not stop.wait(1.0):
        for path in list(paths):
            try:
                os.utime(path)
            except OSError:
                pass


def _say(cache_dir, storage, line, first):
    """``line`` on the console, which is the log of the worker's ``first`` storage type, and in ``storage``'s."""
    print(line, flush=True)
    if storage != first:
        try:
            with open(_log(cache_dir, storage), "a") as handle:
                handle.write(line + "\n")
        except OSError:
            pass


def _mark_ready(cache_dir, storage, record):
    with open(_marker(cache_dir, storage) + ".part", "w") as handle:
        json.dump(record, handle)
    os.replace(_marker(cache_dir, storage) + ".part", _marker(cache_dir, storage))


def _install_shipped(prebuilt, kernel, storages, path):
    """Install the zip's kernel for ``storages`` (``prebuilt``: the engine.prebuilt module); returns the seconds it
    took, or raises PrebuiltError saying why it cannot be used here."""
    started = time.perf_counter()
    missing = prebuilt.missing_features()
    if missing:
        raise prebuilt.PrebuiltError(f"this CPU lacks {', '.join(missing)} of {prebuilt.TARGET}")
    jit = kernel._jit()
    for storage in storages:
        prebuilt.install(jit, path, storage)
    kernel.warm_up(tuple(storages))  # loads what was installed: a cache miss would compile here
    return time.perf_counter() - started


def _package(root, package):
    """Make ``package`` (dotted) the extension folder ``root`` without running its __init__.py (bpy is absent)."""
    import types

    parts = package.split(".")
    for i in range(1, len(parts) + 1):
        name = ".".join(parts[:i])
        if name not in sys.modules:
            module = types.ModuleType(name)
            module.__path__ = [root] if i == len(parts) else []
            sys.modules[name] = module


def main(argv):
    import argparse

    parser = argparse.ArgumentParser(description="compile the Voxel Optics render kernel into its cache")
    parser.add_argument("--root", required=True)
    parser.add_argument("--package", required=True)
    parser.add_argument("--cache", required=True)
    parser.add_argument("--storage", required=True, choices=STORAGE, action="append")
    parser.add_argument("--prebuilt", help="install the shipped kernel in this folder (engine/prebuilt.py)")
    args = parser.parse_args(argv)
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != here]  # engine/ is no top-level folder
    sys.path += [p for p in json.loads(os.environ.get("VOXEL_OPTICS_SYS_PATH", "[]")) if p not in sys.path]
    locks = [_lock(args.cache, storage) for storage in args.storage]
    stop = threading.Event()
    threading.Thread(target=_heartbeat, args=(locks, stop), daemon=True).start()
    try:
        started = time.perf_counter()
        fixed = _fix_numba_inliner()
        _package(args.root, args.package)
        import importlib

        kernel = importlib.import_module(f"{args.package}.engine.kernel")
        kernel.configure_cache_dir(args.cache)
        storages, first = list(args.storage), args.storage[0]
        if args.prebuilt:  # this file runs as a script: the package's modules are reached through args.package
            prebuilt = importlib.import_module(f"{args.package}.engine.prebuilt")
            try:
                seconds = _install_shipped(prebuilt, kernel, storages, args.prebuilt)
            except Exception as error:  # numba's cache internals read for two versions only: compile on any surprise
                import traceback

                reason = str(error) if isinstance(error, prebuilt.PrebuiltError) else traceback.format_exc()
                _say(args.cache, first, f"the shipped kernel is not used: {reason}; compiling", first)
                for storage in storages[1:]:  # the others compile in parallel, in workers of their own
                    os.remove(_lock(args.cache, storage))
                    locks.remove(_lock(args.cache, storage))
                start(args.cache, args.package, storages[1:], use_prebuilt=False)
                storages = storages[:1]
            else:
                for storage in storages:
                    _mark_ready(args.cache, storage, {"seconds": round(seconds, 1), "prebuilt": prebuilt.TARGET})
                    _say(
                        args.cache,
                        storage,
                        f"installed the shipped {storage} kernel ({prebuilt.TARGET}) in {seconds:.1f} s",
                        first,
                    )
                return 0
        for storage in storages:
            kernel.warm_up((storage,))
            seconds = time.perf_counter() - started
            _mark_ready(args.cache, storage, {"seconds": round(seconds, 1), "inliner_fix": fixed, "prebuilt": None})
            _say(args.cache, storage, f"compiled {storage} in {seconds:.1f} s (inliner fix: {fixed})", first)
    finally:
        stop.set()
        for lock in locks:
            try:
                os.remove(lock)
            except OSError:
                pass
    return 0


if __name__ == "__main__":
    if "--" in sys.argv:  # run by a Blender binary: blender -b --python this -- ARGS
        sys.exit(main(sys.argv[sys.argv.index("--") + 1 :]))
    sys.exit(main(sys.argv[1:]))
