"""Walks the Voxel Optics workflow in a real Blender window and screenshots each step (tests/binary/test_ui_window.py).

    xvfb-run -a -s "-screen 0 1600x1000x24" blender --window-geometry 0 0 1600 1000 \
        --python tools/ui_walk.py -- --volume ../shared/data/volumes/mri_head_colin27.nii.gz --out DIR

run inside the Debian root (tools/debian_blender.sh), with the extension installed in BLENDER_USER_RESOURCES.
The steps are those of the sidebar, top to bottom, each through the operator its panel's button calls, with the
panel's own properties set first as a user would set them:

    import    voxel_optics.import_volume (the MRI head), the view turned to the face, then the Import panel
    classify  the Classify panel's preset set, voxel_optics.apply_preset, voxel_optics.compute_histogram (a label
              map: voxel_optics.show_all_labels, its rows; a multichannel volume: voxel_optics.auto_channel_windows)
    mode      the Mode panel's mode and engine (the Voxel Optics engine), voxel_optics.set_mode ("Apply Mode"),
              then the 3D View's shading set to RENDERED: the engine's viewport preview (view_draw)
    cut       voxel_optics.add_cutting_plane (a plane through the middle, turned to keep -X; the preview redraws cut)
    render    the Render panel's size and orbit (Orbit Camera), voxel_optics.render (its Render button), the image
              shown in an Image Editor where the Properties editor was

A generator drives the walk from a `bpy.app.timers` timer: every `yield seconds` hands the window back to Blender,
which draws before the next step. What Python cannot reach is done with xdotool, checked by what Blender then draws:
the sidebar's "Voxel Optics" tab is clicked (`Region.active_panel_category` is read-only) until the tab's panel
draws, and each step's panel is opened by a Ctrl+click on the "Voxel Optics" header (which folds the sub-panels)
and a click on the step's header, found by trying heights until that sub-panel alone draws. Screenshots are taken
with ImageMagick (`import -window root`; Blender's own screenshot is black under Xvfb) into
DIR/ui_<step>.png, and DIR/ui_walk.json logs each step: the operator, its result, the scene state, the panels
that drew, the screenshot, and the engine's viewport draws (counted by wrapping the engine's view_draw and
render_volume). Blender exits 0 when every step worked, 1 otherwise (the log names the failure).
"""

import argparse
import json
import math
import os
import sys
import time
import traceback

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # (Blender's --python does not add the script's folder)
import window_driver  # noqa: E402
from window_driver import area_of, geometry, redraw, region_of, screen_point, window, xdotool  # noqa: E402

EXTENSION = "bl_ext.user_default.voxel_optics"
CATEGORY = "Voxel Optics"
SUBPANELS = ("import", "classify", "mode", "cut", "render")
# Where the folded sub-panel headers sit below the sidebar's top at the default UI scale: first guesses (then scanned).
FIRST_HEADER, HEADER_PITCH = 78, 26
TAB_GUESS = 184  # the Voxel Optics tab, fourth down the sidebar's tab strip
SETTLE = 0.6  # seconds for a redraw after a change (panel animations take 0.3 s)


def arguments():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="blender --python tools/ui_walk.py --")
    parser.add_argument("--volume", required=True, help="the volume file to import")
    parser.add_argument("--out", required=True, help="folder for ui_<step>.png, the render and ui_walk.json")
    parser.add_argument("--preset", default="mri_t1_head")
    parser.add_argument("--mode", default="EMISSION_ABSORPTION")
    parser.add_argument("--engine", default="VOXEL_OPTICS")
    parser.add_argument("--resolution", type=int, default=256, help="the render step's image size")
    parser.add_argument(
        "--azimuth",
        type=float,
        default=135.0,
        help="where the 3D View and the render camera look from (0: -Y, Blender's front; 90: +X)",
    )
    parser.add_argument("--elevation", type=float, default=15.0)
    parser.add_argument(
        "--preview-timeout",
        type=float,
        default=400.0,
        help="seconds to wait for the engine's first viewport image (its kernel compiles first)",
    )
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds before the walk gives up")
    parser.add_argument(
        "--label-map",
        default="",
        help="a segmentation of the volume: the classify step imports it too and colours the volume by it (the "
        "Classify panel's Label Colours box, screenshot ui_classify_labels.png)",
    )
    return parser.parse_args(argv)


ARGS = arguments()
os.makedirs(ARGS.out, exist_ok=True)
LOG = {
    "blender": bpy.app.version_string,
    "python": sys.version.split()[0],
    "args": vars(ARGS),
    "steps": [],
    "sidebar": {},
    "viewport": {"view_draw_calls": 0, "renders": []},
    "ok": False,
    "error": None,
}
DRAWS = {key: 0 for key in ("parent",) + SUBPANELS}
SIDEBAR_DRAWS = [0]  # redraws of the 3D View's sidebar (a draw handler counts them)
STARTED = time.monotonic()

# No splash over the window (read when the window opens, after this script ran).
bpy.context.preferences.view.show_splash = False


def write_log():
    LOG["seconds"] = round(time.monotonic() - STARTED, 2)
    with open(os.path.join(ARGS.out, "ui_walk.json"), "w") as f:
        json.dump(LOG, f, indent=1, default=str)


def say(text):
    print(f"ui_walk: {text}", flush=True)


# -- the window, its areas and regions -----------------------------------------------------------------


def call(idname, **props):
    """Run an operator as the 3D View's button would, with the 3D View as context; its result set as a list."""
    win, area = window(), area_of("VIEW_3D")
    family, name = idname.split(".")
    with bpy.context.temp_override(window=win, screen=win.screen, area=area, region=region_of(area, "WINDOW")):
        return sorted(getattr(getattr(bpy.ops, family), name)(**props))


def park_mouse():
    """The pointer over an empty corner of the 3D View: no tooltips, no hover highlights in the shots."""
    area = area_of("VIEW_3D")
    x, y = screen_point(region_of(area, "WINDOW"), 90, region_of(area, "WINDOW").height - 40)
    xdotool("mousemove", x, y)


def click(region, x, y_from_top, ctrl=False):
    """Move, let Blender see the pointer arrive, then click (with Ctrl held, pressed in an event of its own)."""
    sx, sy = screen_point(region, x, y_from_top)
    xdotool("mousemove", sx, sy)  # not --sync: it waits forever when the pointer is already there
    yield 0.25
    if ctrl:
        xdotool("keydown", "Control_L")
        yield 0.25
    xdotool("click", "1")
    if ctrl:
        yield 0.25
        xdotool("keyup", "Control_L")


def screenshot(step):
    return window_driver.screenshot(os.path.join(ARGS.out, f"ui_{step}.png"))


# -- what the extension draws --------------------------------------------------------------------------


def instrument():
    """Count the draws of the sidebar's panels and the engine's viewport draws (wrapping, not changing, them)."""

    def counting(key, original):
        def draw(self, context):  # exactly (self, context): Blender passes as many arguments as the function names
            DRAWS[key] += 1
            return original(self, context)

        return draw

    for key in DRAWS:
        cls = getattr(bpy.types, "VIEW3D_PT_voxel_optics" if key == "parent" else f"VIEW3D_PT_voxel_optics_{key}")
        cls.draw = counting(key, cls.draw)

    def sidebar_drawn():
        SIDEBAR_DRAWS[0] += 1

    bpy.types.SpaceView3D.draw_handler_add(sidebar_drawn, (), "UI", "POST_PIXEL")
    engine = sys.modules[f"{EXTENSION}.engine.blender"]
    engine_class = engine.VoxelOpticsRenderEngine
    original_view_draw, original_render_volume = engine_class.view_draw, engine.render_volume
    state = {"in_view_draw": False}

    def view_draw(self, context, depsgraph):
        LOG["viewport"]["view_draw_calls"] += 1
        state["in_view_draw"] = True
        try:
            return original_view_draw(self, context, depsgraph)
        finally:
            state["in_view_draw"] = False

    def render_volume(*args, **kwargs):
        entry = {"viewport": state["in_view_draw"], "at": round(time.monotonic() - STARTED, 2)}
        LOG["viewport"]["renders"].append(entry)
        started = time.perf_counter()
        try:
            image, alpha, report = original_render_volume(*args, **kwargs)
        except engine.KernelCompiling:  # the viewport's note while the workers compile: not a failure
            entry["compiling"] = True
            LOG["viewport"]["compiling_notes"] = LOG["viewport"].get("compiling_notes", 0) + 1
            raise
        except Exception as error:
            entry["error"] = f"{type(error).__name__}: {error}"
            entry["traceback"] = traceback.format_exc()
            raise
        entry.update(
            ok=True,
            seconds=round(time.perf_counter() - started, 3),
            shape=list(image.shape),
            mean=float(image.mean()),
            std=float(image.std()),
            max=float(image.max()),
            coverage=float((alpha > 0.01).mean()) if alpha is not None else None,
            mode=report.get("mode"),
        )
        return image, alpha, report

    engine_class.view_draw = view_draw
    engine.render_volume = render_volume


def sidebar_region():
    return region_of(area_of("VIEW_3D"), "UI")


def drawn_panels(note=None):
    """Which of the tab's panels drew in the sidebar's next redraw (closed panels and other tabs' do not draw)."""
    yield 0.5  # Blender reads the click, and a panel's fold animation (0.3 s) ends
    before, frames = dict(DRAWS), SIDEBAR_DRAWS[0]
    sidebar_region().tag_redraw()
    deadline = time.monotonic() + 30
    while SIDEBAR_DRAWS[0] == frames and time.monotonic() < deadline:
        yield 0.1
    drawn = sorted(key for key in DRAWS if DRAWS[key] > before[key])
    if note is not None:
        LOG["sidebar"].setdefault("probes", []).append([note, drawn])
    return drawn


def open_sidebar():
    """Show the 3D View's sidebar (N) and spend the window's first click, which only activates the window."""
    area = area_of("VIEW_3D")
    area.spaces.active.show_region_ui = True
    for _ in range(40):
        redraw()
        yield 0.25
        if sidebar_region().width > 50:
            break
    else:
        raise RuntimeError(f"the sidebar did not open: {geometry(sidebar_region())}")
    sidebar = sidebar_region()
    yield from click(sidebar, sidebar.width // 2, sidebar.height - 40)  # the empty lower part
    LOG["sidebar"]["geometry"] = geometry(sidebar)


def ensure_tab():
    """Click down the sidebar's tab strip until the Voxel Optics tab shows; returns the panels that drew."""
    sidebar = sidebar_region()
    drawn = yield from drawn_panels("look")
    if "parent" in drawn or sidebar.active_panel_category == CATEGORY:
        return drawn
    known = LOG["sidebar"].get("tab_at")
    candidates = ([known] if known else []) + [TAB_GUESS] + list(range(12, sidebar.height - 10, 16))
    for y in candidates:  # the tabs run down the sidebar's right edge (a click on its left edge hides the sidebar)
        yield from click(sidebar, sidebar.width - 10, y)
        LOG["sidebar"]["tab_clicks"] = LOG["sidebar"].get("tab_clicks", 0) + 1
        drawn = yield from drawn_panels(f"tab click {y}")
        if "parent" in drawn or sidebar.active_panel_category == CATEGORY:
            LOG["sidebar"]["tab_at"] = y
            LOG["sidebar"]["active_panel_category"] = sidebar.active_panel_category
            return drawn
    raise RuntimeError(f"no click on the sidebar's tab strip showed the {CATEGORY} tab")


def show_only(key):
    """Open the sub-panel `key` of the Voxel Optics tab, the other four folded; returns the panels that drew."""
    sidebar = sidebar_region()
    with bpy.context.temp_override(window=window(), area=area_of("VIEW_3D"), region=sidebar):
        bpy.ops.view2d.scroll_up(deltay=100000)  # back to the top of the tab
    for _ in range(8):
        drawn = yield from ensure_tab()
        if "parent" not in drawn:  # the tab shows with its panel folded: a click on its header unfolds it
            yield from click(sidebar, 60, 12)
        elif set(drawn) & set(SUBPANELS):  # Ctrl+click on it folds its sub-panels (or unfolds them all: again)
            yield from click(sidebar, 60, 12, ctrl=True)
        else:
            break
    else:
        raise RuntimeError(f"the {CATEGORY} panel's sub-panels did not fold: {drawn} drew")
    headers = LOG["sidebar"].setdefault("headers", {})
    candidates = [headers[key]] if key in headers else []
    for known, y in headers.items():  # folded headers follow each other at a fixed pitch
        guess = y + (SUBPANELS.index(key) - SUBPANELS.index(known)) * HEADER_PITCH
        candidates += [guess, guess - 5, guess + 5]
    candidates += [FIRST_HEADER + SUBPANELS.index(key) * HEADER_PITCH] + list(range(40, min(sidebar.height, 400), 8))
    tried = set()
    for y in candidates:
        if y in tried or not 20 < y < sidebar.height:
            continue
        tried.add(y)
        yield from click(sidebar, 60, y)
        drawn = yield from drawn_panels(f"click {y} for {key}")
        opened = [k for k in drawn if k in SUBPANELS]
        if len(opened) == 1:
            headers[opened[0]] = y
        if opened == [key]:
            park_mouse()
            return drawn
        if opened:  # another panel's header: fold it again
            yield from click(sidebar, 60, y)
            yield from drawn_panels(f"fold {opened} again")
        if "parent" not in drawn:
            raise RuntimeError(f"a click at {y} folded the {CATEGORY} panel")
    raise RuntimeError(f"no header in the {CATEGORY} tab opened the {key} panel")


# -- the walk ------------------------------------------------------------------------------------------


WALKED = []  # the name of the volume the walk imported first (a label map may join it)


def volume_object():
    if WALKED and WALKED[0] in bpy.context.scene.objects:
        return bpy.context.scene.objects[WALKED[0]]
    return next(
        (ob for ob in bpy.context.scene.objects if ob.type == "VOLUME" and ob.data.voxel_optics.is_voxel_optics), None
    )


def volume_state(obj):
    settings, classify = obj.data.voxel_optics, obj.data.voxel_optics_classify
    tf = json.loads(settings.transfer_function_json) if settings.transfer_function_json else {}
    return {
        "name": obj.name,
        "dimensions": list(obj.dimensions),
        "value_range": [settings.value_min, settings.value_max],
        "units": settings.units,
        "mode": settings.mode,
        "engine": settings.engine,
        "quality": settings.quality,
        "preset": classify.preset,
        "transfer_function": tf.get("name"),
        "histogram": bool(classify.histogram_json),
        "material": obj.active_material.name if obj.active_material else None,
        "pyramid": json.loads(settings.pyramid_json) if settings.pyramid_json else None,  # an OME-Zarr's level
    }


def scene_state():
    scene = bpy.context.scene
    obj = volume_object()
    return {
        "objects": sorted(ob.name for ob in scene.objects),
        "render_engine": scene.render.engine,
        "shading": area_of("VIEW_3D").spaces.active.shading.type,
        "cutting_planes": sorted(
            ob.name for ob in scene.objects if ob.type == "EMPTY" and ob.voxel_optics_plane.is_cutting_plane
        ),
        "volume": volume_state(obj) if obj else None,
    }


def step(name, panel, action, probe=None):
    """Do `action` (a generator returning a dict for the log), open `panel`, screenshot, then `probe` (a generator
    returning a dict: what the open panel does under the pointer); log it all."""
    say(f"step {name}")
    started = time.monotonic()
    entry = {"step": name}
    LOG["steps"].append(entry)
    entry.update((yield from action()) or {})
    entry["panels_drawn"] = yield from show_only(panel)
    # A header click over the sidebar's see-through part may select what lies under it (the camera's frame, over a
    # volume that fills the view); the walk itself makes only volumes and planes active: the volume again, as a user
    # would click it in the outliner.
    obj, active = volume_object(), bpy.context.view_layer.objects.active
    if obj is not None and (active is None or active.type not in ("VOLUME", "EMPTY")):
        entry["reselected"] = active.name if active else ""
        for other in bpy.context.selected_objects:
            other.select_set(False)
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
    redraw()
    yield 1.0
    entry["state"] = scene_state()
    entry["screenshot"] = screenshot(name)
    if probe is not None:
        entry.update((yield from probe()) or {})
    entry["seconds"] = round(time.monotonic() - started, 2)
    write_log()


def wheel_probe():
    """The mouse wheel at heights from the sidebar's top to its bottom over the open panel (its stop lists
    included): whether the sidebar scrolled there. A list that scrolls itself takes the wheel from the panel."""
    sidebar = sidebar_region()

    def top():
        return sidebar.view2d.region_to_view(0, sidebar.height)[1]

    found = []
    for y in range(80, sidebar.height - 40, 45):
        x, screen_y = screen_point(sidebar, sidebar.width // 2, y)
        xdotool("mousemove", x, screen_y)
        yield 0.3
        before = top()
        xdotool("click", "5")  # wheel down
        yield 0.4
        after = top()
        xdotool("click", "4")  # and back up
        yield 0.4
        found.append({"y": y, "scrolled": after != before})
    park_mouse()
    return {"wheel": found}


def stop_edit_probe():
    """A stop edited as a drag in the Classify panel sets it (the engine's viewport on): how soon the viewport drew
    with the new function, and the frame rate the panel reports; then the stop set back."""
    obj = volume_object()
    classify = obj.data.voxel_optics_classify
    engine = sys.modules[EXTENSION + ".engine.blender"]
    if obj.data.voxel_optics.label_table_json:  # a label map: one label's row edited instead
        return (yield from label_edit_probe(obj, engine))
    if obj.data.voxel_optics.channels_json:  # a multichannel volume: one channel's row edited instead
        return (yield from channel_edit_probe(obj, engine))
    stop = classify.opacity_stops[len(classify.opacity_stops) // 2]
    old, function_before = stop.alpha, obj.data.voxel_optics.transfer_function_json
    since = len(LOG["viewport"]["renders"])
    edited = time.monotonic()
    stop.alpha = max(0.0, old * 0.25)
    drawn = yield from wait_for_viewport(since, 60)
    seconds = time.monotonic() - edited
    changed = obj.data.voxel_optics.transfer_function_json != function_before
    rate = engine.viewport_frame_rate()
    stop.alpha = old
    since = len(LOG["viewport"]["renders"])
    yield from wait_for_viewport(since, 60)
    return {
        "stop_edit": {
            "function_changed": changed,
            "seconds_to_redraw": round(seconds, 3),
            "viewport_render": drawn,
            "frame_rate": rate,
            "restored": max(  # (the stops are single precision)
                abs(a - b)
                for p, q in zip(
                    json.loads(obj.data.voxel_optics.transfer_function_json)["opacity_points"],
                    json.loads(function_before)["opacity_points"],
                )
                for a, b in zip(p, q)
            )
            < 1e-6,
        }
    }


def label_edit_probe(obj, engine):
    """A label map's row edited (label 1 hidden, as its eye icon does): how soon the viewport drew without it."""
    row = obj.data.voxel_optics_classify.labels[1]
    table_before = obj.data.voxel_optics.label_table_json
    since = len(LOG["viewport"]["renders"])
    edited = time.monotonic()
    row.visible = False
    drawn = yield from wait_for_viewport(since, 60)
    seconds = time.monotonic() - edited
    changed = obj.data.voxel_optics.label_table_json != table_before
    row.visible = True
    since = len(LOG["viewport"]["renders"])
    yield from wait_for_viewport(since, 60)
    before, after = (json.loads(t)["labels"] for t in (table_before, obj.data.voxel_optics.label_table_json))
    restored = [v[4] for v in before] == [v[4] for v in after]  # every label's visibility as it was
    return {
        "label_edit": {
            "table_changed": changed,
            "seconds_to_redraw": round(seconds, 3),
            "viewport_render": drawn,
            "frame_rate": engine.viewport_frame_rate(),
            "restored": restored,
        }
    }


def channel_edit_probe(obj, engine):
    """A multichannel volume's row edited (its second channel hidden, as the eye icon does): how soon the viewport
    drew without it; then shown again."""
    row = obj.data.voxel_optics_classify.channels[1]
    before = obj.data.voxel_optics.channels_json
    since = len(LOG["viewport"]["renders"])
    edited = time.monotonic()
    row.visible = False
    drawn = yield from wait_for_viewport(since, 60)
    seconds = time.monotonic() - edited
    changed = obj.data.voxel_optics.channels_json != before
    row.visible = True
    since = len(LOG["viewport"]["renders"])
    yield from wait_for_viewport(since, 60)
    return {
        "channel_edit": {
            "channels_changed": changed,
            "seconds_to_redraw": round(seconds, 3),
            "viewport_render": drawn,
            "frame_rate": engine.viewport_frame_rate(),
            "restored": obj.data.voxel_optics.channels_json == before,
        }
    }


def wait_for_viewport(since, timeout):
    """Until the engine drew the viewport (an image) after `since` renders, or timeout seconds passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        done = [r for r in LOG["viewport"]["renders"][since:] if r["viewport"] and r.get("ok")]
        failed = [r for r in LOG["viewport"]["renders"][since:] if r["viewport"] and "error" in r]
        if failed:
            raise RuntimeError(f"the engine's viewport render failed: {failed[-1]['error']}")
        if len(done) >= 2 or (done and done[-1]["shape"][0] >= region_of(area_of("VIEW_3D"), "WINDOW").height):
            return done[-1]
        redraw()
        yield 0.5
    raise RuntimeError(
        f"the engine drew no viewport image in {timeout:.0f} s ({LOG['viewport']['view_draw_calls']} view_draw calls)"
    )


def do_import():
    for ob in list(bpy.context.scene.objects):  # the startup file's cube, light and camera: a user deletes them
        if ob.type == "MESH":
            bpy.data.objects.remove(ob)
    result = call("voxel_optics.import_volume", filepath=os.path.abspath(ARGS.volume))
    obj = volume_object()
    if obj is None:
        raise RuntimeError(f"voxel_optics.import_volume returned {result} but made no volume")
    WALKED.append(obj.name)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    look_from(ARGS.azimuth, ARGS.elevation)  # a user turns the view to the face
    yield SETTLE
    return {"operator": "voxel_optics.import_volume", "result": result}


def look_from(azimuth, elevation):
    """Turn the 3D View to look at the selection from (azimuth, elevation), as the orbit camera does, and frame it."""
    from mathutils import Vector

    a, e = math.radians(azimuth), math.radians(elevation)
    eye = Vector((math.sin(a) * math.cos(e), -math.cos(a) * math.cos(e), math.sin(e)))
    view = area_of("VIEW_3D").spaces.active.region_3d
    view.view_perspective = "PERSP"
    view.view_rotation = eye.to_track_quat("Z", "Y")
    call("view3d.view_selected")
    view.view_distance *= 1.1


def do_classify():
    if volume_object().data.voxel_optics.label_table_json:  # a label map: its rows, every label shown
        result = call("voxel_optics.show_all_labels")
        yield SETTLE
        return {"operator": "voxel_optics.show_all_labels", "result": result}
    if volume_object().data.voxel_optics.channels_json:  # a multichannel volume: its rows, each channel's window
        result = call("voxel_optics.auto_channel_windows")
        yield SETTLE
        return {"operator": "voxel_optics.auto_channel_windows", "result": result}
    classify = volume_object().data.voxel_optics_classify
    classify.preset = ARGS.preset  # the panel's preset menu, then its Apply button
    result = call("voxel_optics.apply_preset")  # (as the button: the panel's settings)
    histogram = call("voxel_optics.compute_histogram")
    yield SETTLE
    entry = {"operator": "voxel_optics.apply_preset", "result": result, "histogram_result": histogram}
    if ARGS.label_map:
        entry["label_colours"] = yield from colour_by_label_map()
    return entry


def colour_by_label_map():
    """Import --label-map beside the volume (hidden), pick it in the Label Colours box, then its button."""
    obj = volume_object()
    before = set(bpy.context.scene.objects)
    imported = call("voxel_optics.import_volume", filepath=os.path.abspath(ARGS.label_map))
    label_obj = next(ob for ob in bpy.context.scene.objects if ob not in before)
    label_obj.hide_viewport = label_obj.hide_render = True
    label_obj.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    obj.data.voxel_optics_classify.label_source = label_obj  # the box's object field
    result = call("voxel_optics.colour_by_labels")  # (as the button: the panel's settings)
    yield SETTLE
    return {"import_result": imported, "result": result, "in_use": obj.data.voxel_optics.label_colouring_json}


def label_colours_probe():
    """The wheel probe, then the sidebar scrolled down to the Label Colours box: screenshot classify_labels."""
    entry = yield from wheel_probe()
    if not ARGS.label_map:
        return entry
    sidebar = sidebar_region()
    x, screen_y = screen_point(sidebar, sidebar.width // 2, sidebar.height // 2)
    xdotool("mousemove", x, screen_y)
    for _ in range(30):
        xdotool("click", "5")
        yield 0.05
    yield 1.0
    entry["label_colours_screenshot"] = screenshot("classify_labels")
    for _ in range(30):
        xdotool("click", "4")
        yield 0.05
    park_mouse()
    yield SETTLE
    return entry


def do_mode():
    obj = volume_object()
    settings = obj.data.voxel_optics
    settings.mode, settings.engine = ARGS.mode, ARGS.engine  # the Mode panel's menus, then "Apply Mode"
    result = call("voxel_optics.set_mode")  # (as the button: the panel's settings)
    since = len(LOG["viewport"]["renders"])
    area = area_of("VIEW_3D")
    area.spaces.active.shading.type = "RENDERED"  # the engine's viewport preview
    yield SETTLE
    preview = yield from wait_for_viewport(since, ARGS.preview_timeout)
    return {"operator": "voxel_optics.set_mode", "result": result, "viewport_render": preview}


def do_cut():
    since = len(LOG["viewport"]["renders"])
    result = call("voxel_optics.add_cutting_plane", kind="PLANE")
    plane = next(
        ob for ob in bpy.context.scene.objects if ob.type == "EMPTY" and ob.voxel_optics_plane.is_cutting_plane
    )
    plane.rotation_euler = (0.0, math.radians(-90.0), 0.0)  # a user turns it: keeps -X, the half facing away
    yield SETTLE
    preview = None
    if bpy.context.scene.render.engine == "VOXEL_OPTICS":
        preview = yield from wait_for_viewport(since, 120)
    return {
        "operator": "voxel_optics.add_cutting_plane",
        "result": result,
        "viewport_render": preview,
        "plane_rotation_deg": [round(math.degrees(v), 3) for v in plane.rotation_euler],
    }


def do_render():
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = ARGS.resolution  # the Render panel's X, Y
    scene.render.resolution_percentage = 100
    scene.voxel_optics.output_path = os.path.join(os.path.abspath(ARGS.out), "render.png")
    scene.voxel_optics.camera_azimuth, scene.voxel_optics.camera_elevation = ARGS.azimuth, ARGS.elevation
    call(
        "voxel_optics.orbit_camera",
        azimuth=scene.voxel_optics.camera_azimuth,
        elevation=scene.voxel_optics.camera_elevation,
        distance_factor=scene.voxel_optics.camera_distance_factor,
        camera_type=scene.voxel_optics.camera_type,
        lens=scene.voxel_optics.camera_lens,
    )
    started = time.perf_counter()
    result = call("voxel_optics.render")
    seconds = round(time.perf_counter() - started, 2)
    image_path = scene.voxel_optics.output_path
    report_path = os.path.splitext(image_path)[0] + ".report.json"
    report = json.load(open(report_path)) if os.path.exists(report_path) else None
    yield 1.0  # the Render button opens Blender's render view on the image itself
    return {
        "operator": "voxel_optics.render",
        "result": result,
        "render_seconds": seconds,
        "image": image_path if os.path.exists(image_path) else None,
        "report": {k: report[k] for k in ("image", "render_seconds", "settings", "volume") if k in report}
        if report
        else None,
    }


def walk():
    yield 1.0
    if EXTENSION not in bpy.context.preferences.addons:
        raise RuntimeError(f"the extension {EXTENSION} is not enabled: {list(bpy.context.preferences.addons.keys())}")
    instrument()
    win = window()
    LOG["window"] = {
        "x": win.x,
        "y": win.y,
        "width": win.width,
        "height": win.height,
        "view3d": geometry(region_of(area_of("VIEW_3D"), "WINDOW")),
    }
    park_mouse()
    yield from open_sidebar()
    yield from step("import", "import", do_import)
    yield from step("classify", "classify", do_classify, probe=label_colours_probe)
    yield from step("mode", "mode", do_mode, probe=stop_edit_probe)
    yield from step("cut", "cut", do_cut)
    yield from step("render", "render", do_render)
    LOG["ok"] = True


WALK = walk()


def tick():
    try:
        if time.monotonic() - STARTED > ARGS.timeout:
            raise TimeoutError(f"the walk took over {ARGS.timeout:.0f} s")
        return next(WALK)
    except StopIteration:
        finish(0)
    except Exception as error:
        LOG["error"] = f"{type(error).__name__}: {error}"
        try:
            LOG["failure_screenshot"] = screenshot("failure")
        except Exception as shot_error:  # noqa: BLE001 (the first error is the one to report)
            LOG["failure_screenshot"] = f"{type(shot_error).__name__}: {shot_error}"
        LOG["traceback"] = traceback.format_exc()
        print(LOG["traceback"], file=sys.stderr, flush=True)
        finish(1)
    return None


def finish(status):
    write_log()
    say(
        f"{'done' if status == 0 else 'FAILED: ' + str(LOG['error'])} in {LOG['seconds']} s; "
        f"log {ARGS.out}/ui_walk.json"
    )
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)  # quit_blender would exit 0 whatever happened


bpy.app.timers.register(tick, first_interval=1.0)
