"""The kernel compiled at build time (engine/prebuilt.py, tools/prebuilt_kernel.py): installed by a worker into the
numba cache of an extension at another path under another package name, it loads without compiling and renders
what the kernel compiled here renders; damaged, it is refused and the workers compile."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from voxel_optics.engine import compile_ahead, prebuilt  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PACKAGE = "bl_ext.test_repo.voxel_optics"
sys.path.insert(0, os.path.join(ROOT, "tools"))

RENDER = f"""
import json, sys, time
sys.path.insert(0, {os.path.join(ROOT, "engine")!r})
import compile_ahead
root, cache, out = sys.argv[1:4]
compile_ahead._package(root, {PACKAGE!r})
import importlib
kernel = importlib.import_module({PACKAGE!r} + ".engine.kernel")
kernel.configure_cache_dir(cache)
sys.path.insert(0, {os.path.join(ROOT, "tests", "core")!r})
import prebuilt_scenes
started = time.perf_counter()
images = prebuilt_scenes.render_all(kernel, importlib.import_module({PACKAGE!r} + ".core.transfer"),
                                    importlib.import_module({PACKAGE!r} + ".core.camera"))
seconds = time.perf_counter() - started
import numpy as np
np.savez(out, **images)
trace = kernel._jit().trace
misses = {{name: len(getattr(trace, name).stats.cache_misses) for name in ("run", "macrocells", "camera_rays")}}
print(json.dumps({{"seconds": seconds, "misses": misses, "module": trace.__name__}}))
"""


def _extension(tmp_path, shipped):
    """A copy of the extension's kernel sources at another path, with ``shipped`` as its engine/prebuilt."""
    root = tmp_path / "extensions" / "test_repo" / "voxel_optics"
    for part in ("core", "engine"):
        shutil.copytree(os.path.join(ROOT, part), root / part, ignore=shutil.ignore_patterns("__pycache__", "prebuilt"))
    shutil.copytree(shipped, root / "engine" / "prebuilt" / os.path.basename(shipped))
    return root


def _start(root, cache):
    """compile_ahead.start as the installed extension runs it (its own copy of the module, its package name)."""
    code = (
        f"import sys; sys.path.insert(0, {os.path.join(ROOT, 'engine')!r}); import compile_ahead; "
        f"compile_ahead._package({str(root)!r}, {PACKAGE!r}); import importlib; "
        f"ahead = importlib.import_module({PACKAGE!r} + '.engine.compile_ahead'); "
        f"print(len(ahead.start({cache!r}, {PACKAGE!r})))"
    )
    return int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


@pytest.fixture(scope="module")
def shipped():
    """The kernel tools/build.py puts into the zip for this Python (built by `make build`; compiled if absent)."""
    if prebuilt.this_platform() != "linux-x64" or prebuilt.missing_features():
        pytest.skip("the prebuilt kernel is built on x86-64 machines with the target's features only")
    import prebuilt_kernel

    folder = prebuilt_kernel.compile_for(f"{sys.version_info[0]}.{sys.version_info[1]}")
    assert folder is not None
    return folder


def test_a_cpu_without_a_feature_of_the_target_is_told_which():
    every = dict.fromkeys(prebuilt.TARGET_FEATURES, True)
    assert prebuilt.missing_features(every) == []
    assert prebuilt.missing_features(dict(every, avx2=False, fma=False)) == ["avx2", "fma"]


def test_the_zip_kernel_is_found_only_for_these_sources_python_and_numba(tmp_path):
    numba_version = compile_ahead._numba_version()
    folder = tmp_path / prebuilt.tag(numba_version)
    folder.mkdir()
    record = {"digest": compile_ahead.source_digest(), "storages": ["int16", "float32"]}
    (folder / prebuilt.MANIFEST).write_text(json.dumps(record))
    assert prebuilt.find(compile_ahead.source_digest(), numba_version, ["int16"], str(tmp_path)) == str(folder)
    assert prebuilt.find("0123456789abcdef", numba_version, ["int16"], str(tmp_path)) is None  # other sources
    assert prebuilt.find(compile_ahead.source_digest(), "0.1.0", ["int16"], str(tmp_path)) is None  # other numba
    record["storages"] = ["float32"]
    (folder / prebuilt.MANIFEST).write_text(json.dumps(record))
    assert prebuilt.find(compile_ahead.source_digest(), numba_version, ["int16"], str(tmp_path)) is None


def test_the_shipped_kernel_installs_elsewhere_and_renders_as_the_one_compiled_here(shipped, tmp_path):
    import prebuilt_scenes

    from voxel_optics.core import camera, transfer
    from voxel_optics.engine import kernel

    root = _extension(tmp_path, shipped)
    cache = str(tmp_path / "numba-cache")
    assert _start(root, cache) == 1  # one worker installs every storage type
    for storage in compile_ahead.STORAGE:
        assert compile_ahead.wait(cache, storage)
        with open(compile_ahead._marker(cache, storage)) as handle:
            assert json.load(handle)["prebuilt"] == prebuilt.TARGET
        with open(compile_ahead._log(cache, storage)) as handle:
            assert f"installed the shipped {storage} kernel" in handle.read()
    out = tmp_path / "images.npz"
    loaded = subprocess.run(
        [sys.executable, "-c", RENDER, str(root), cache, str(out)], capture_output=True, text=True, check=True
    )
    report = json.loads(loaded.stdout.splitlines()[-1])
    assert report["module"] == PACKAGE + ".engine.jit.trace"
    assert report["misses"] == {"run": 0, "macrocells": 0, "camera_rays": 0}, report  # nothing compiled
    theirs = np.load(out)
    ours = prebuilt_scenes.render_all(kernel, transfer, camera)  # the kernel compiled in this process for this CPU
    assert sorted(theirs) == sorted(ours)
    for name, image in ours.items():
        assert image.max() > 0.05, name  # not a black image
        assert np.abs(theirs[name] - image).max() <= 1e-6, name


def test_a_damaged_shipped_kernel_is_refused_and_the_workers_compile(shipped, tmp_path):
    root = _extension(tmp_path, shipped)
    index = next((root / "engine" / "prebuilt" / os.path.basename(shipped) / "int16").glob("trace.run-*.nbi"))
    index.write_bytes(index.read_bytes()[:100])  # cut off, as a broken download or disk would leave it
    cache = str(tmp_path / "numba-cache")
    assert _start(root, cache) == 1
    for storage in compile_ahead.STORAGE:
        assert compile_ahead.wait(cache, storage), os.listdir(compile_ahead.kernel_folder(cache))
        with open(compile_ahead._marker(cache, storage)) as handle:
            assert json.load(handle)["prebuilt"] is None
        with open(compile_ahead._log(cache, storage)) as handle:
            assert f"compiled {storage}" in handle.read()
    with open(compile_ahead._log(cache, "int16")) as handle:
        said = handle.read()
    assert "the shipped kernel is not used" in said and "trace.run-" in said  # why, and which file
    assert "compiled float32" not in said  # float32 had a worker of its own: the two compiled side by side
