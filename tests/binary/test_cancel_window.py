"""Esc in a real window: Debian's Blender 4.3.2 under Xvfb runs tests/binary/cancel_in_window.py, which starts an
import as a person does (the window stays live, the status bar shows the progress), presses Esc with xdotool, then
imports again uncancelled, then presses Esc during a large F12 render with the Voxel Optics engine and during Apply
Mode to Cycles (its grids made in the background). Checked here:
each cancel ends within a second and leaves the scene and the cache folder as they were."""

import json
import os
import shutil

import numpy as np
import pytest

from binary_env import OUT, ROOT, run_in_root

SCREEN = (1280, 800)


@pytest.fixture(scope="module")
def log(blender_env):
    import nibabel

    folder = os.path.join(OUT, "cancel")
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    volume = os.path.join(folder, "noise.nii.gz")  # 64 MB of noise: seconds to read and convert
    data = np.random.default_rng(0).integers(0, 4000, (320, 320, 320), dtype=np.int16)
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), volume)
    width, height = map(str, SCREEN)
    command = ["xvfb-run", "-a", "-s", f"-screen 0 {width}x{height}x24"]
    command += ["blender", "--window-geometry", "0", "0", width, height]
    command += ["--python", os.path.join(ROOT, "tests", "binary", "cancel_in_window.py"), "--"]
    command += ["--volume", volume, "--out", folder, "--timeout", "840"]
    result = run_in_root("cancel_in_window", command, env=blender_env, timeout=900)
    path = os.path.join(folder, "cancel.json")
    assert os.path.isfile(path), result.describe()
    found = json.load(open(path))
    assert found["ok"], f"{found.get('error')}\n{found.get('traceback')}\n{result.describe()}"
    return found


def test_escape_cancels_an_import_within_a_second_and_changes_nothing(log):
    step = log["cancelled_import"]
    assert step["invoke_result"] == ["RUNNING_MODAL"] and step["modal_running"], step
    assert step["draws_while_running"] >= 3, step  # the window drew while the worker read
    assert step["seconds_to_end"] is not None and step["seconds_to_end"] < 1.0, step
    before = step["before"]
    assert step["right_after"]["objects"] == before["objects"] and step["right_after"]["volumes"] == before["volumes"]
    assert step["worker_seconds_to_stop"] is not None, step  # the worker thread stopped too
    assert step["after_worker"] == before, step  # and left no file in the cache


def test_the_same_import_uncancelled_makes_the_volume(log):
    step, before = log["finished_import"], log["cancelled_import"]["before"]
    assert step["invoke_result"] == ["RUNNING_MODAL"] and step["seconds"] is not None, step
    assert step["after"]["volumes"] == before["volumes"] + 1 and step["after"]["cache"], step


def test_escape_stops_an_engine_render_within_a_second(log):
    whole, cancelled = log["engine_render"]["whole"], log["engine_render"]["cancelled"]
    assert whole["cancelled"] is False and whole["seconds"] > 2.0, whole  # long enough to stop in the middle
    assert cancelled["running_before_escape"] and cancelled["engine"]["cancelled"] is True, cancelled
    assert cancelled["engine_seconds_after_escape"] < 1.0, cancelled
    assert cancelled["job_seconds_after_escape"] is not None, cancelled  # and Blender's render job ended


def test_escape_cancels_apply_mode_within_a_second_and_changes_nothing(log):
    step = log["cancelled_apply_mode"]
    assert step["invoke_result"] == ["RUNNING_MODAL"] and step["modal_running"], step
    assert step["seconds_to_end"] is not None and step["seconds_to_end"] < 1.0, step
    assert step["worker_seconds_to_stop"] is not None, step
    assert step["after"] == step["before"] and step["engine_after"] == "VOXEL_OPTICS", step


def test_apply_mode_in_the_background_applies_its_grids(log):
    step = log["finished_apply_mode"]
    assert step["invoke_result"] == ["RUNNING_MODAL"] and step["seconds"] is not None, step
    assert step["engine"] == "CYCLES" and step["render_engine"] == "CYCLES", step
    assert "-prepared-" in step["filepath"] and os.path.basename(step["filepath"]) in step["cache"], step
