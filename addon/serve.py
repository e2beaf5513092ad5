"""`blender -b -c voxel_optics serve`: one Blender process rendering task after task (tools/farm.py's workers).

Each line on stdin is a task, a JSON object:

    {"spec": "/abs/spec.json", "frames": [1, 2, 3], "output_dir": null, "resolution": null, "samples": null,
     "threads": 1}

and each task ends in one line on stdout, ``RESULT_PREFIX`` + a JSON object: ``status`` ("done" or "failed"),
``message``, ``rendered`` and ``skipped`` (scene frames; frames whose image and report exist are skipped, so a
task run again after a lost worker renders only what is missing), ``images``, ``scene`` ("built", "reused" or
"none"), ``input_bytes_read``, ``seconds``, ``peak_memory_mib`` (this process's, so far), ``pid``. Everything
else Blender prints (Cycles' progress, the frame lines) is the worker's log.

A task of the same spec (same file, same contents, same overrides) as the one before reuses the scene it built:
the volume is read, converted and prepared once per process and spec, not once per task. Another spec starts
from an empty scene, the last one's data removed (one scene per process). A process whose parent has gone
(a killed farm worker) stops before its next frame instead of rendering frames nobody waits for.
"""

import json
import os
import threading
import time
import traceback

import bpy

from ..adapter import render_job
from ..core.spec import SERVE_RESULT_PREFIX as RESULT_PREFIX


def serve(lines):
    """Render each task read from ``lines`` (stdin); returns the exit status (0 when the input ends)."""
    parent = os.getppid()
    _watch_parent(parent)
    state = {}
    for line in lines:
        if not line.strip():
            continue
        started = time.perf_counter()
        try:
            result = run_task(json.loads(line), state, lambda: _stop_if_orphaned(parent))
        except Exception as error:  # every failure is this task's result; the process serves the next one
            if not isinstance(error, render_job.SPEC_ERRORS):
                traceback.print_exc()
            state.clear()  # a half-built scene is not reused
            result = {"status": "failed", "message": _message(error)}
        result.update(
            seconds=time.perf_counter() - started, peak_memory_mib=render_job.peak_memory_mib(), pid=os.getpid()
        )
        print(RESULT_PREFIX + json.dumps(result), flush=True)
    return 0


def run_task(task, state, before_frame=None):
    """Render one task (see the module's docstring); ``state`` carries the last spec's scene between tasks."""
    spec = render_job.load_spec(task["spec"], None, task.get("output_dir"), task.get("resolution"), task.get("samples"))
    frames = [int(frame) for frame in task["frames"]]
    scene = bpy.context.scene
    result = {"status": "done", "message": "", "rendered": [], "images": [], "scene": "none", "input_bytes_read": 0}
    result["skipped"] = frames  # until some are rendered: those render_frames finds done as it starts are not
    if not render_job.frames_to_render(spec, only=frames, skip_done=True):
        return result
    key = json.dumps([os.path.abspath(task["spec"]), spec.to_dict()], sort_keys=True)
    obj = state.get("obj")
    if state.get("key") == key and obj is not None and obj.name in scene.objects:
        result["scene"], result["input_bytes_read"] = "reused", 0
    else:
        state.clear()
        render_job.empty_scene(scene)
        bpy.data.orphans_purge(do_recursive=True)  # the last spec's volume, materials, images
        obj = render_job.build_scene(bpy.context, spec)
        state.update(key=key, obj=obj, settings=render_job.prepare_render(bpy.context, obj, spec))
        result["scene"], result["input_bytes_read"] = "built", input_bytes(spec)
    render_job.set_threads(scene, task.get("threads"))
    reports = render_job.render_frames(
        bpy.context, spec, obj, state["settings"], only=frames, skip_done=True, before_frame=before_frame
    )
    result["rendered"] = [report["frame"] for report in reports]
    result["images"] = [report["image"] for report in reports]
    result["skipped"] = [frame for frame in frames if frame not in result["rendered"]]
    return result


def input_bytes(spec):
    """Bytes of the spec's input on disk (a file, or a DICOM folder's files); 0 for a generated sample."""
    if spec.input.sample is not None:
        return 0
    path = spec.input_path()
    if os.path.isdir(path):
        return sum(entry.stat().st_size for entry in os.scandir(path) if entry.is_file())
    return os.path.getsize(path)


def _message(error):
    text = str(error)
    return text if text else type(error).__name__


def _stop_if_orphaned(parent):
    if os.getppid() != parent:
        print("Voxel Optics: serve: the farm worker that started this process is gone; stopping", flush=True)
        os._exit(3)


def _watch_parent(parent):
    """Stop when the parent has gone, checked twice a second (between frames too: see run_task's before_frame)."""

    def watch():
        while True:
            time.sleep(0.5)
            _stop_if_orphaned(parent)

    threading.Thread(target=watch, name="voxel_optics.serve.watch", daemon=True).start()
