"""Driving Blender's real window from a script it runs (`blender --python …` under Xvfb): its areas and regions,
screen coordinates for xdotool's pointer and keys, and ImageMagick screenshots (Blender's own are black under
Xvfb). Used by tools/ui_walk.py and tests/binary/cancel_in_window.py; imports bpy, so only Blender runs it."""

import subprocess

import bpy


def window():
    return bpy.context.window_manager.windows[0]


def area_of(kind):
    return next(a for a in window().screen.areas if a.type == kind)


def region_of(area, kind):
    return next(r for r in area.regions if r.type == kind)


def redraw():
    for area in window().screen.areas:
        area.tag_redraw()


def geometry(region):
    return {"x": region.x, "y": region.y, "width": region.width, "height": region.height}


def screen_point(region, x, y_from_top):
    """Region coordinates (x from the left, y from the region's top) → X screen coordinates (origin top-left)."""
    win = window()
    return (win.x + region.x + int(x), win.y + win.height - (region.y + region.height) + int(y_from_top))


def xdotool(*words):
    subprocess.run(["xdotool", *map(str, words)], check=True, timeout=30)


def screenshot(path):
    """The whole X screen into ``path`` (a .png); returns the path."""
    subprocess.run(["import", "-window", "root", path], check=True, timeout=60)
    return path
