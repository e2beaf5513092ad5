"""The render kernel compiled ahead by worker processes (engine/compile_ahead.py), loaded by another process."""

import json
import os
import subprocess
import sys
import time

import pytest

from voxel_optics.engine import compile_ahead

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
pytest.importorskip("numba")

LOAD = f"""
import sys, time
sys.path.insert(0, {os.path.join(ROOT, "tools")!r})
import source_package; source_package.install()
from voxel_optics.engine import kernel
kernel.configure_cache_dir(sys.argv[1])
print(kernel.warm_up(("int16", "float32")))
"""


def test_workers_compile_the_kernel_that_another_process_then_loads(tmp_path):
    cache = str(tmp_path / "numba-cache")
    workers = compile_ahead.start(cache, "voxel_optics")
    assert len(workers) == len(compile_ahead.STORAGE)
    assert all(compile_ahead.pending(cache, storage) for storage in compile_ahead.STORAGE)
    assert compile_ahead.start(cache, "voxel_optics") == []  # one worker per storage type, not two
    heard = []
    assert compile_ahead.wait(cache, "float32", status=heard.append)
    assert compile_ahead.wait(cache, "int16")
    assert [worker.wait(timeout=60) for worker in workers] == [0, 0]
    assert heard and "compiling the render kernel for float32 grids" in heard[0]
    for storage in compile_ahead.STORAGE:
        assert compile_ahead.ready(cache, storage) and not compile_ahead.compiling(cache, storage)
        with open(compile_ahead._marker(cache, storage)) as handle:
            assert json.load(handle)["inliner_fix"] is True  # the pinned numba versions get the inliner's fix
    assert compile_ahead.start(cache, "voxel_optics") == []
    loaded = subprocess.run([sys.executable, "-c", LOAD, cache], capture_output=True, text=True, check=True)
    assert float(loaded.stdout.split()[-1]) < 5.0, loaded.stdout  # loaded from the cache (a compile takes ~50 s)


def test_a_worker_that_died_is_replaced_and_a_live_one_is_not(tmp_path):
    cache = str(tmp_path / "numba-cache")
    os.makedirs(compile_ahead.kernel_folder(cache))
    lock = compile_ahead._lock(cache, "int16")
    open(lock, "w").close()
    assert compile_ahead.pending(cache, "int16")  # fresh: a live worker's
    assert compile_ahead.wait(cache, "int16", cancelled=lambda: True) is False  # a cancel ends the wait
    stale = time.time() - compile_ahead.STALE_SECONDS - 1
    os.utime(lock, (stale, stale))
    assert not compile_ahead.pending(cache, "int16")
    assert compile_ahead.wait(cache, "int16") is False  # nothing to wait for: the caller compiles itself


def test_a_blender_binary_runs_the_worker_in_background_mode(monkeypatch):
    monkeypatch.setattr(sys, "executable", "/usr/bin/blender")
    command = compile_ahead._command(["--storage", "int16"])
    assert command[:5] == ["/usr/bin/blender", "-b", "--factory-startup", "--python", compile_ahead.__file__]
    assert command[5:] == ["--", "--storage", "int16"]
    monkeypatch.setattr(sys, "executable", "/usr/bin/python3.13")
    assert compile_ahead._command(["--storage", "int16"]) == [
        "/usr/bin/python3.13",
        compile_ahead.__file__,
        "--storage",
        "int16",
    ]


def test_the_switch_turns_compiling_ahead_off(monkeypatch):
    monkeypatch.setenv("VOXEL_OPTICS_COMPILE_AHEAD", "0")
    assert not compile_ahead.wanted()
    monkeypatch.setenv("VOXEL_OPTICS_COMPILE_AHEAD", "1")
    assert compile_ahead.wanted()


def test_a_kernel_is_ready_only_for_the_python_and_numba_it_was_compiled_with(tmp_path, monkeypatch):
    """numba caches per interpreter and numba version: a folder shared by Blender 4.2 (3.11) and 5.3 (3.13) must not
    take one's kernel for the other's."""
    cache = str(tmp_path / "numba-cache")
    os.makedirs(compile_ahead.kernel_folder(cache))
    open(compile_ahead._marker(cache, "int16"), "w").close()
    assert compile_ahead.ready(cache, "int16")
    monkeypatch.setattr(sys, "version_info", (3, 11, 9))
    assert not compile_ahead.ready(cache, "int16")


def test_stop_ends_the_workers_of_this_process(tmp_path):
    cache = str(tmp_path / "numba-cache")
    workers = compile_ahead.start(cache, "voxel_optics", ("int16",))
    assert workers and workers[0].poll() is None
    compile_ahead.stop()
    assert workers[0].poll() is not None and not compile_ahead.ready(cache, "int16")
