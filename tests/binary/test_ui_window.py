"""The UI in a real window: Debian's Blender 4.3.2 under Xvfb runs tools/ui_walk.py, which drives the workflow
through the sidebar's operators (import the MRI head → classify with a preset → mode: the Voxel Optics engine,
Apply, the viewport's shading RENDERED → cut with a plane → render), clicks the "Voxel Optics" tab and the step
panels' headers with xdotool, and screenshots each step with ImageMagick. The walk's JSON log and the screenshots
are checked here.

The screenshots stay in out/binary/ui/ and are compared, as the README's palette PNGs, with the golden ones in
docs/images/ui_<step>.png (the README's pictures) within a tolerance; with VOXEL_OPTICS_UPDATE_DOCS_IMAGES=1 they
become the golden ones, the root's package versions recorded beside them (docs/images/ui_golden.json).
"""

import json
import os
import shutil

import pytest

from binary_env import OUT, ROOT, SHARED_DATA, image_diff, image_stats, package_versions, run_in_root, walk_ui

VOLUME = os.path.join(SHARED_DATA, "volumes", "mri_head_colin27.nii.gz")
SCREEN = (1600, 1000)
STEPS = ("import", "classify", "mode", "cut", "render")
WALK_TIMEOUT = 1500  # the engine's kernel compiles on the first viewport draw (1-3 minutes on 2 loaded cores)
DOCS_IMAGES = os.path.join(ROOT, "docs", "images")
DOCS_MAX_BYTES = 500_000
GOLDEN_RECORD = os.path.join(DOCS_IMAGES, "ui_golden.json")
GOLDEN_PACKAGES = ("blender", "libgl1-mesa-dri", "xvfb", "imagemagick", "libfreetype6", "fonts-dejavu-core")
# Two walks on one root give identical pictures (0 pixels differ); another step's panel open differs in 5.9 % of the
# pixels (mean 0.020): the tolerance leaves room for fonts and Mesa of a rebuilt root, not for another panel.
GOLDEN_CHANGED, GOLDEN_MEAN = 0.005, 0.005


@pytest.fixture(scope="module")
def walk(blender_env):
    folder = os.path.join(OUT, "ui")
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    return walk_ui("ui_walk", folder, VOLUME, env=blender_env, timeout=WALK_TIMEOUT, screen=SCREEN)


def test_walk_completed(walk):
    log, result = walk["log"], walk["result"]
    assert log["ok"], f"{log.get('error')}\n{log.get('traceback')}\n{result.describe()}"
    assert result.returncode == 0, result.describe()
    assert log["blender"].startswith("4.3"), log["blender"]
    assert [s["step"] for s in log["steps"]] == list(STEPS)
    for step in log["steps"]:
        assert step["result"] == ["FINISHED"], step


def test_sidebar_tab_and_step_panels(walk):
    """The "Voxel Optics" tab was clicked open, and each screenshot shows its step's panel (and only it) unfolded."""
    sidebar = walk["log"]["sidebar"]
    assert sidebar["active_panel_category"] == "Voxel Optics", sidebar
    assert sidebar["geometry"]["width"] > 100, sidebar
    for name, step in walk["steps"].items():
        assert step["panels_drawn"] == sorted(["parent", name]), step["panels_drawn"]


def test_import_classify_mode_cut_state(walk):
    steps = walk["steps"]
    imported = steps["import"]["state"]
    assert imported["volume"]["name"] == "mri_head_colin27", imported
    assert imported["volume"]["value_range"] == [0.0, 254.0], imported["volume"]
    assert "Cube" not in imported["objects"]
    classified = steps["classify"]["state"]["volume"]
    assert classified["preset"] == "mri_t1_head" and classified["histogram"], classified
    assert classified["transfer_function"], classified
    mode = steps["mode"]["state"]
    assert mode["volume"]["mode"] == "EMISSION_ABSORPTION" and mode["volume"]["engine"] == "VOXEL_OPTICS", mode
    assert mode["render_engine"] == "VOXEL_OPTICS" and mode["shading"] == "RENDERED", mode
    cut = steps["cut"]["state"]
    assert cut["cutting_planes"] == ["VO Cutting Plane"], cut


def test_the_mouse_wheel_scrolls_the_sidebar_wherever_it_is(walk):
    """Over the Classify panel, its stop lists included, the wheel scrolls the sidebar (lists that scrolled
    themselves took it: the panels below were hard to reach)."""
    wheel = walk["steps"]["classify"]["wheel"]
    assert len(wheel) >= 10, wheel
    assert all(probe["scrolled"] for probe in wheel), [p["y"] for p in wheel if not p["scrolled"]]


def test_a_stop_edit_redraws_the_engine_viewport_at_once(walk):
    """The edit is the volume's transfer function at once, the engine's viewport draws with it within seconds
    (new tables, the grid kept), and the panel has a frame rate to report."""
    edit = walk["steps"]["mode"]["stop_edit"]
    assert edit["function_changed"] and edit["restored"], edit
    assert edit["viewport_render"]["ok"] and edit["seconds_to_redraw"] < 5.0, edit
    assert edit["frame_rate"] and edit["frame_rate"] > 0.2, edit


def test_engine_viewport_preview(walk):
    """The engine's view_draw ran with the 3D View's shading RENDERED and drew the volume at the region's size;
    the cutting plane changed what it drew."""
    viewport = walk["log"]["viewport"]
    assert viewport["view_draw_calls"] >= 2, viewport
    drawn = [r for r in viewport["renders"] if r["viewport"] and not r.get("compiling")]
    assert drawn and all(r.get("ok") for r in drawn), [r.get("error") for r in drawn]
    # while the workers compiled the kernel (a fresh install) the viewport drew its note, never waited, never failed
    compiling = [r for r in viewport["renders"] if r.get("compiling")]
    assert not compiling or max(r["at"] for r in compiling) <= min(r["at"] for r in drawn), viewport["renders"][:5]
    region = walk["log"]["window"]["view3d"]
    mode_image, cut_image = walk["steps"]["mode"]["viewport_render"], walk["steps"]["cut"]["viewport_render"]
    assert mode_image["shape"][:2] == [region["height"], region["width"]], (mode_image, region)
    assert mode_image["coverage"] > 0.1 and mode_image["std"] > 0.02, mode_image
    assert cut_image["coverage"] < 0.9 * mode_image["coverage"], (mode_image, cut_image)


def test_render_step(walk):
    step = walk["steps"]["render"]
    assert step["image"] and os.path.isfile(step["image"]), step
    report = step["report"]
    assert report["settings"]["engine"] == "VOXEL_OPTICS", report["settings"]
    assert list(report["settings"]["resolution"]) == [256, 256], report["settings"]
    stats = image_stats([step["image"]])[step["image"]]
    assert stats["middle"]["coverage"] > 0.05 and stats["middle"]["std"] > 0.01, stats


def viewport_crop(log):
    """The 3D View's drawing area below its headers and left of the sidebar, in screenshot pixels (top left origin)."""
    window, region, sidebar = log["window"], log["window"]["view3d"], log["sidebar"]["geometry"]
    top = window["height"] - (region["y"] + region["height"]) + 60
    return [80, top, sidebar["x"] - 80 - 40, region["height"] - 120]


def test_screenshots(walk):
    """Each step's screenshot is the whole 1600×1000 screen, not uniform; the sidebar and the 3D View show something;
    the engine's preview (mode) changed the viewport from the solid view (import)."""
    log, folder = walk["log"], walk["folder"]
    paths = [os.path.join(folder, f"ui_{name}.png") for name in STEPS]
    for path, name in zip(paths, STEPS):
        assert walk["steps"][name]["screenshot"] == path and os.path.isfile(path), walk["steps"][name]
    crop = viewport_crop(log)
    stats = image_stats(paths + ["--crop", *map(str, crop)])
    for path in paths:
        s = stats[path]
        assert (s["width"], s["height"]) == SCREEN, s
        assert s["all"]["std"] > 0.03, f"{path} is (nearly) uniform: {s['all']}"
        assert s["crop"]["std"] > 0.02, f"{path}: the 3D View is flat: {s['crop']}"
    sidebar = log["sidebar"]["geometry"]
    top = log["window"]["height"] - (sidebar["y"] + sidebar["height"])
    side = image_stats([paths[0], "--crop", str(sidebar["x"]), str(top), str(sidebar["width"]), "300"])[paths[0]]
    assert side["crop"]["std"] > 0.03, f"the sidebar looks empty: {side['crop']}"
    solid, rendered = stats[paths[0]]["crop"], stats[os.path.join(folder, "ui_mode.png")]["crop"]
    assert abs(solid["mean"] - rendered["mean"]) > 0.02 or abs(solid["std"] - rendered["std"]) > 0.02, (solid, rendered)


@pytest.fixture(scope="module")
def pictures(walk):
    """Each screenshot as the README shows it (a 256-colour PNG), in out/binary/ui/docs/; with
    VOXEL_OPTICS_UPDATE_DOCS_IMAGES=1 copied to docs/images/ as the new golden pictures, with the root's package
    versions recorded beside them (docs/images/ui_golden.json)."""
    docs = os.path.join(walk["folder"], "docs")
    os.makedirs(docs, exist_ok=True)
    smalls = {}
    for name in STEPS:
        path = os.path.join(walk["folder"], f"ui_{name}.png")
        small = os.path.join(docs, os.path.basename(path))
        run_in_root(
            f"docs_{name}",
            ["convert", path, "-strip", "-resize", "1600x>", "-colors", "256", f"PNG8:{small}"],
            timeout=120,
            check=True,
        )
        smalls[name] = small
    if os.environ.get("VOXEL_OPTICS_UPDATE_DOCS_IMAGES") == "1":
        for small in smalls.values():
            shutil.copyfile(small, os.path.join(DOCS_IMAGES, os.path.basename(small)))
        record = {"blender": walk["log"]["blender"], "packages": package_versions(GOLDEN_PACKAGES)}
        with open(GOLDEN_RECORD, "w") as handle:
            json.dump(record, handle, indent=1, sort_keys=True)
            handle.write("\n")
    return smalls


def test_readme_pictures_are_small(pictures):
    for small in pictures.values():
        assert os.path.getsize(small) < DOCS_MAX_BYTES, (small, os.path.getsize(small))


def test_screenshots_match_the_golden_ones(walk, pictures):
    """Each step's picture against the README's (docs/images/ui_<step>.png, the golden one) within a tolerance wide
    enough for fonts and Mesa of a rebuilt root: at most GOLDEN_CHANGED of the pixels differ by over 0.1, the mean
    difference at most GOLDEN_MEAN. On failure the differences are drawn into out/binary/ui/diff_<step>.png and the
    message compares the root's package versions with those recorded beside the golden pictures."""
    recorded = json.load(open(GOLDEN_RECORD)) if os.path.isfile(GOLDEN_RECORD) else {}
    failures = []
    for name, small in pictures.items():
        diff = os.path.join(walk["folder"], f"diff_{name}.png")
        found = image_diff(os.path.join(DOCS_IMAGES, os.path.basename(small)), small, diff)
        if found["changed"] > GOLDEN_CHANGED or found["mean_abs"] > GOLDEN_MEAN:
            failures.append(f"{name}: {found} (differences drawn in {diff})")
    if failures:
        now = package_versions(GOLDEN_PACKAGES)
        moved = {k: (recorded.get("packages", {}).get(k), v) for k, v in now.items()}
        moved = {k: v for k, v in moved.items() if v[0] != v[1]}
        raise AssertionError(
            "the UI looks different from the golden pictures:\n"
            + "\n".join(failures)
            + f"\npackages that changed since they were recorded: {moved or 'none'} "
            "(a deliberate change: make test-binary with VOXEL_OPTICS_UPDATE_DOCS_IMAGES=1, and look at them)"
        )
