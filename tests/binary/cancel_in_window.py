"""Esc in the real window (Debian's Blender under Xvfb, run by tests/binary/test_cancel_window.py):

    blender --python tests/binary/cancel_in_window.py -- --volume BIG.nii.gz --out DIR

1. Import Volume invoked as from the window (the file given, as drag and drop gives it): the import runs in a
   worker thread while the window keeps drawing; a screenshot of the status bar's progress; Esc (a real key
   press, xdotool) cancels it: how long until the operator ended, the scene and the cache folder then and after
   the worker thread ended.
2. The same import again, not cancelled: it finishes and makes the volume (so step 1 could fail).
3. F12 with the Voxel Optics engine on a large image, whole and then with Esc after a second: how long until the
   engine's render returned (it stops between bands of rows), and until Blender's render job ended.

4. Apply Mode to Cycles (level of detail, sparsity, the prepared grids: made in the background), Esc; then the
   same Apply Mode not cancelled.

DIR/cancel.json logs it all; Blender exits 0 when every step ran (the test judges the numbers), 1 otherwise.
"""

import argparse
import json
import os
import sys
import threading
import time
import traceback

import bpy

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "tools"))
from window_driver import area_of, redraw, region_of, screen_point, screenshot, window, xdotool  # noqa: E402

EXTENSION = "bl_ext.user_default.voxel_optics"
argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
parser = argparse.ArgumentParser()
parser.add_argument("--volume", required=True)
parser.add_argument("--out", required=True)
parser.add_argument("--timeout", type=float, default=900.0)
ARGS = parser.parse_args(argv)
os.makedirs(ARGS.out, exist_ok=True)
LOG = {"blender": bpy.app.version_string, "ok": False, "error": None}
STARTED = time.monotonic()
DRAWS = [0]
bpy.context.preferences.view.show_splash = False


def cache_folder():
    return bpy.context.preferences.addons[EXTENSION].preferences.cache_dir


def state():
    cache = cache_folder()
    return {
        "objects": sorted(o.name for o in bpy.data.objects),
        "volumes": len(bpy.data.volumes),
        "cache": sorted(os.listdir(cache)) if os.path.isdir(cache) else [],
    }


def modal_imports():
    return [op.bl_idname for op in window().modal_operators if "import_volume" in op.bl_idname.lower()]


def workers():
    return [t.name for t in threading.enumerate() if t.name.startswith("Voxel Optics:")]


def invoke_import():
    area = area_of("VIEW_3D")
    with bpy.context.temp_override(window=window(), area=area, region=region_of(area, "WINDOW")):
        return sorted(bpy.ops.voxel_optics.import_volume("INVOKE_DEFAULT", filepath=ARGS.volume))


def wait_until(condition, timeout, poll=0.05):
    """Yield (to Blender) until condition() holds; the seconds it took, or None after ``timeout``."""
    since = time.monotonic()
    while not condition():
        if time.monotonic() - since > timeout:
            return None
        yield poll
    return time.monotonic() - since


def count_draws():
    DRAWS[0] += 1


def steps():
    yield 2.0
    bpy.context.preferences.addons[EXTENSION].preferences.cache_dir = os.path.join(ARGS.out, "cache")
    os.makedirs(cache_folder(), exist_ok=True)
    view = region_of(area_of("VIEW_3D"), "WINDOW")
    x, y = screen_point(view, view.width // 2, view.height // 2)
    xdotool("mousemove", x, y)  # keys go to the window under the pointer (no window manager under Xvfb)
    bpy.types.SpaceView3D.draw_handler_add(count_draws, (), "WINDOW", "POST_PIXEL")
    yield 0.5

    # 1. cancelled
    before = state()
    result = invoke_import()
    draws = DRAWS[0]
    started = time.monotonic()
    while time.monotonic() - started < 1.0:  # the window stays live while the worker reads
        redraw()
        yield 0.1
    LOG["cancelled_import"] = {
        "invoke_result": result,
        "modal_running": modal_imports(),
        "draws_while_running": DRAWS[0] - draws,
        "screenshot": screenshot(os.path.join(ARGS.out, "cancel_running.png")),
    }
    xdotool("key", "Escape")
    pressed = time.monotonic()
    ended = yield from wait_until(lambda: not modal_imports(), 10.0)
    LOG["cancelled_import"].update(
        seconds_to_end=None if ended is None else time.monotonic() - pressed,
        before=before,
        right_after=state(),
    )
    finished = yield from wait_until(lambda: not workers(), 60.0)
    LOG["cancelled_import"].update(worker_seconds_to_stop=finished, after_worker=state())

    # 2. not cancelled
    result = invoke_import()
    took = yield from wait_until(lambda: not modal_imports(), 300.0, poll=0.2)
    LOG["finished_import"] = {"invoke_result": result, "seconds": took, "after": state()}

    # 3. F12 with the engine, Esc
    obj = bpy.context.view_layer.objects.active
    area = area_of("VIEW_3D")
    with bpy.context.temp_override(window=window(), area=area, region=region_of(area, "WINDOW")):
        bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS", quality="FINAL")
    scene = bpy.context.scene
    bpy.context.preferences.view.render_display_type = "NONE"  # the render stays behind the pointer's window
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 64, 64, 100
    bpy.ops.render.render()  # (waits for the kernel's compile: the render below is a render)
    scene.render.resolution_x, scene.render.resolution_y = 4000, 4000
    engine = sys.modules[EXTENSION + ".engine.blender"]
    LOG["engine_render"] = {"volume": obj.name}
    for cancelled in (False, True):  # the whole render first: how long one takes that nobody stops
        engine.LAST_RENDER.clear()
        started = time.monotonic()
        with bpy.context.temp_override(window=window(), area=area, region=region_of(area, "WINDOW")):
            bpy.ops.render.render("INVOKE_DEFAULT")
        yield from wait_until(lambda: bpy.app.is_job_running("RENDER"), 10.0)
        if not cancelled:
            yield from wait_until(lambda: not bpy.app.is_job_running("RENDER"), 300.0, poll=0.1)
            LOG["engine_render"]["whole"] = dict(engine.LAST_RENDER, job_seconds=time.monotonic() - started)
            continue
        yield 1.0
        running = bpy.app.is_job_running("RENDER")
        xdotool("key", "Escape")
        pressed = time.monotonic()
        ended = yield from wait_until(lambda: not bpy.app.is_job_running("RENDER"), 60.0)
        engine_stopped = engine.LAST_RENDER.get("ended")
        LOG["engine_render"]["cancelled"] = {
            "running_before_escape": running,
            "engine": dict(engine.LAST_RENDER),
            "engine_seconds_after_escape": None if engine_stopped is None else engine_stopped - pressed,
            "job_seconds_after_escape": ended,
        }

    # 4. Apply Mode (Cycles: level of detail, sparsity and the prepared grids made in the background), Esc
    before = dict(state(), filepath=obj.data.filepath, material=obj.active_material.name if obj.active_material else "")
    with bpy.context.temp_override(window=window(), area=area, region=region_of(area, "WINDOW")):
        result = sorted(bpy.ops.voxel_optics.set_mode("INVOKE_DEFAULT", engine="CYCLES", quality="FINAL"))
    yield 0.5
    running = [op.bl_idname for op in window().modal_operators if "set_mode" in op.bl_idname.lower()]
    xdotool("key", "Escape")
    pressed = time.monotonic()
    ended = yield from wait_until(
        lambda: not [op for op in window().modal_operators if "set_mode" in op.bl_idname.lower()], 10.0
    )
    stopped = yield from wait_until(lambda: not workers(), 60.0)
    after = dict(state(), filepath=obj.data.filepath, material=obj.active_material.name if obj.active_material else "")
    LOG["cancelled_apply_mode"] = {
        "invoke_result": result,
        "modal_running": running,
        "seconds_to_end": None if ended is None else time.monotonic() - pressed,
        "worker_seconds_to_stop": stopped,
        "before": before,
        "after": after,
        "engine_after": obj.data.voxel_optics.engine,
    }

    # 5. the same Apply Mode, not cancelled: the grids made in the background are the ones Cycles then renders
    with bpy.context.temp_override(window=window(), area=area, region=region_of(area, "WINDOW")):
        result = sorted(bpy.ops.voxel_optics.set_mode("INVOKE_DEFAULT", engine="CYCLES", quality="FINAL"))
    took = yield from wait_until(
        lambda: not [op for op in window().modal_operators if "set_mode" in op.bl_idname.lower()], 300.0, poll=0.2
    )
    LOG["finished_apply_mode"] = {
        "invoke_result": result,
        "seconds": took,
        "engine": obj.data.voxel_optics.engine,
        "filepath": obj.data.filepath,
        "render_engine": bpy.context.scene.render.engine,
        "cache": state()["cache"],
    }


WALK = steps()


def tick():
    try:
        if time.monotonic() - STARTED > ARGS.timeout:
            raise TimeoutError(f"over {ARGS.timeout:.0f} s")
        return next(WALK)
    except StopIteration:
        LOG["ok"] = True
        finish(0)
    except Exception as error:
        LOG["error"] = f"{type(error).__name__}: {error}"
        LOG["traceback"] = traceback.format_exc()
        print(LOG["traceback"], file=sys.stderr, flush=True)
        finish(1)
    return None


def finish(status):
    LOG["seconds"] = round(time.monotonic() - STARTED, 2)
    with open(os.path.join(ARGS.out, "cancel.json"), "w") as f:
        json.dump(LOG, f, indent=1, default=str)
    sys.stdout.flush()
    os._exit(status)


bpy.app.timers.register(tick, first_interval=1.0)
