"""Batch renders beyond one process: the batch command's frame selection (--only-frames, --skip-done), and
tools/farm.py on a real Dask LocalCluster of 2 workers, each with its own long-lived Blender (bpy module): the same
images as one process, the scene built once per worker and spec, a bad spec failing alone after tries on both
workers, a killed worker losing no finished frame, and a second run rendering only what is missing."""

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from blender_env import ROOT
from test_batch import read_pixels, run_batch, write_spec

FARM = os.path.join(ROOT, "tools", "farm.py")
pytest.importorskip("distributed")


def turntable_spec(folder, name, frames, resolution=40, samples=2, **changes):
    return write_spec(
        folder,
        name,
        animation={"kind": "TURNTABLE", "frames": frames, "degrees": 360},
        resolution=[resolution, resolution],
        samples=samples,
        output={"path": f"{os.path.splitext(name)[0]}_####.png"},
        **changes,
    )


def run_farm(*args, user_dir, report, timeout=600):
    return subprocess.run(
        [sys.executable, FARM, *map(str, args), "--user-dir", str(user_dir), "--report", str(report)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def farm_until(report, spec, *args, user_dir, ignoring_sigint=False):
    """The farm on 2 workers in a process of its own, returned once ``report`` (a frame's) exists; started with
    SIGINT ignored (``ignoring_sigint``), as a parent that ignores it starts it."""
    farm = subprocess.Popen(
        [
            sys.executable,
            FARM,
            spec,
            "--workers",
            "2",
            *args,
            "--user-dir",
            str(user_dir),
            "--report",
            str(report.parent / "report.json"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignoring_sigint else None,
    )
    deadline = time.monotonic() + 300
    while not os.path.exists(report):
        if farm.poll() is not None or time.monotonic() > deadline:
            farm.kill()
            raise AssertionError(f"the farm ended or stalled before {report.name}: {farm.communicate()[0][-3000:]}")
        time.sleep(0.05)
    return farm


def frame_images(folder):
    return sorted(name for name in os.listdir(folder) if name.endswith(".png"))


@pytest.fixture(scope="module")
def user_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("farm-user")


SAMPLE_SPECS = sorted(glob.glob(os.path.join(ROOT, "sample_data", "specs", "*.json")))
QUICK_LOOK = ("--resolution", "40", "40", "--samples", "2", "--frames", "3")


@pytest.fixture(scope="module")
def farm_job(tmp_path_factory, user_dir):
    """Every sample spec (the first 3 frames of the turntable and the sweep), a frame a task, on 2 workers."""
    folder = tmp_path_factory.mktemp("farm-job")
    report = folder / "report.json"
    done = run_farm(
        *SAMPLE_SPECS,
        *QUICK_LOOK,
        "--workers",
        "2",
        "--frames-per-task",
        "1",
        "--output-dir",
        folder / "farm",
        user_dir=user_dir,
        report=report,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return {"folder": folder, "report": json.load(open(report)), "stdout": done.stdout}


# -- the batch command's frame selection ----------------------------------------------------------------------


def test_only_frames_renders_those_frames_and_skip_done_resumes(tmp_path, user_dir):
    spec = turntable_spec(tmp_path, "turn.json", 4)
    done = run_batch(spec, "--only-frames", "2-3", "--threads", "1", user_dir=user_dir)
    assert done.returncode == 0, done.stderr[-2000:]
    assert frame_images(tmp_path) == ["turn_0002.png", "turn_0003.png"]
    report = json.load(open(tmp_path / "turn_0002.report.json"))
    assert (report["frame_index"], report["frames"]) == (2, 4)  # its place in the whole animation
    before = os.stat(tmp_path / "turn_0002.report.json").st_mtime_ns
    done = run_batch(spec, "--skip-done", user_dir=user_dir)
    assert done.returncode == 0, done.stderr[-2000:]
    assert frame_images(tmp_path) == [f"turn_000{n}.png" for n in (1, 2, 3, 4)]
    assert os.stat(tmp_path / "turn_0002.report.json").st_mtime_ns == before  # not rendered again
    assert done.stdout.count("Voxel Optics: frame ") == 2


def test_only_frames_refuses_frames_the_spec_does_not_have(tmp_path, user_dir):
    spec = turntable_spec(tmp_path, "turn.json", 4)
    done = run_batch(spec, "--only-frames", "3-9", user_dir=user_dir)
    assert done.returncode == 1
    assert "expected frames of the spec (1-4), found 5-9" in done.stderr
    assert frame_images(tmp_path) == []
    done = run_batch(spec, "--only-frames", "two", user_dir=user_dir)
    assert done.returncode == 2 and "a frame list such as 1-4,9" in done.stderr


# -- the farm -------------------------------------------------------------------------------------------------


def images(folder):
    return sorted(name for name in os.listdir(folder) if name.endswith((".png", ".exr")))


def test_farm_renders_the_images_one_process_renders(farm_job, user_dir):
    folder = farm_job["folder"]
    single = run_batch(*SAMPLE_SPECS, *QUICK_LOOK, "--output-dir", folder / "single", user_dir=user_dir)
    assert single.returncode == 0, single.stderr[-2000:]
    names = images(folder / "farm")
    assert names == images(folder / "single") and len(names) == 4 + 2 * 3  # four stills, 3 frames of two animations
    for name in names:
        farm, one = read_pixels(folder / "farm" / name), read_pixels(folder / "single" / name)
        assert farm.std() > 0.005, f"{name} is blank"
        assert np.array_equal(farm, one), f"{name}: the farm's image differs from one process's"


def test_farm_reports_each_task_and_builds_each_scene_once_per_worker(farm_job):
    report = farm_job["report"]
    assert len(report["workers"]) == 2 and all(w["threads"] == 1 for w in report["workers"].values())
    assert len(report["tasks"]) == 4 + 2 * 3
    for task in report["tasks"]:
        (attempt,) = task["attempts"]
        assert attempt["status"] == "done" and attempt["rendered"] == task["frames"] and attempt["threads"] == 1
        assert attempt["worker"] in report["workers"] and attempt["peak_memory_mib"] > 0
    for spec in report["specs"]:
        attempts = [t["attempts"][0] for t in report["tasks"] if t["spec"] == spec["spec"]]
        workers = {attempt["worker"] for attempt in attempts}
        built = [attempt for attempt in attempts if attempt["scene"] == "built"]
        assert spec["status"] == "done" and spec["rendered"] == spec["frames"]
        assert len(built) == spec["scenes_built"] <= len(workers)  # once per worker and spec
        assert all(a["input_bytes_read"] == 0 for a in attempts if a["scene"] == "reused")
        if "sample:" not in open(spec["spec"]).read():
            assert all(a["input_bytes_read"] > 0 for a in built)
        if len(attempts) == 3:  # an animation's 3 tasks on 2 workers: one worker renders two in a row
            assert any(attempt["scene"] == "reused" for attempt in attempts)
    stdout = farm_job["stdout"]
    assert stdout.count("farm: [") == 10 and "10/10 tasks, 10/10 frames" in stdout
    logs = os.listdir(os.path.join(farm_job["folder"], "logs"))
    assert len(logs) == 2 and all(name.startswith("worker-") for name in logs)


def test_farm_run_again_renders_only_the_missing_frames(farm_job, user_dir, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(farm_job["folder"] / "farm", out)
    os.remove(out / "mri_head_0002.png")
    kept = {name: os.stat(out / name).st_mtime_ns for name in images(out)}
    done = run_farm(
        *SAMPLE_SPECS,
        *QUICK_LOOK,
        "--workers",
        "2",
        "--output-dir",
        out,
        user_dir=user_dir,
        report=tmp_path / "report.json",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.load(open(tmp_path / "report.json"))
    (task,) = report["tasks"]
    assert task["frames"] == [2] and task["attempts"][0]["rendered"] == [2]
    assert {name: os.stat(out / name).st_mtime_ns for name in kept} == kept
    assert "mri_head_turntable.json: 2 frame(s) already done, skipped" in done.stdout
    again = read_pixels(out / "mri_head_0002.png")
    assert np.array_equal(again, read_pixels(farm_job["folder"] / "farm" / "mri_head_0002.png"))


def test_a_bad_spec_fails_alone_after_a_try_on_each_worker(tmp_path, user_dir):
    corrupt = tmp_path / "corrupt.nii"
    corrupt.write_bytes(b"not a NIfTI file" * 40)
    specs = [
        turntable_spec(tmp_path, "good.json", 2),
        write_spec(tmp_path, "corrupt.json", input={"path": "corrupt.nii"}),
        write_spec(tmp_path, "typo.json", modee="XRAY"),
    ]
    done = run_farm(*specs, "--workers", "2", "--retries", "1", user_dir=user_dir, report=tmp_path / "report.json")
    assert done.returncode == 1, done.stdout[-2000:]
    report = json.load(open(tmp_path / "report.json"))
    status = {os.path.basename(entry["spec"]): entry for entry in report["specs"]}
    assert status["good.json"]["status"] == "done" and frame_images(tmp_path) == ["good_0001.png", "good_0002.png"]
    assert status["typo.json"]["status"] == "failed" and "modee" in status["typo.json"]["message"]
    assert status["corrupt.json"]["status"] == "failed" and "corrupt.nii" in status["corrupt.json"]["message"]
    (task,) = [task for task in report["tasks"] if task["spec"].endswith("corrupt.json")]
    assert [a["status"] for a in task["attempts"]] == ["failed", "failed"]
    assert len({a["worker"] for a in task["attempts"]}) == 2  # the retry ran on the other worker
    assert "FAILED" in done.stderr and "corrupt.json" in done.stderr and "typo.json" in done.stderr


def test_a_killed_worker_loses_no_finished_frame(tmp_path, user_dir):
    import psutil

    spec = turntable_spec(tmp_path, "turn.json", 8, resolution=96, samples=64)
    farm = farm_until(tmp_path / "turn_0002.report.json", spec, "--frames-per-task", "8", user_dir=user_dir)
    try:
        before = {n: os.stat(tmp_path / n).st_mtime_ns for n in os.listdir(tmp_path) if n.endswith(".report.json")}
        (server,) = [
            p
            for p in psutil.process_iter(["cmdline"])
            if "serve" in (p.info["cmdline"] or []) and str(user_dir) in p.info["cmdline"]
        ]
        killed = server.parent()
        os.kill(killed.pid, signal.SIGKILL)
        output, _ = farm.communicate(timeout=300)
    finally:
        if farm.poll() is None:
            farm.kill()
    assert farm.returncode == 0, output[-3000:]
    assert frame_images(tmp_path) == [f"turn_000{n}.png" for n in range(1, 9)]
    after = {name: os.stat(tmp_path / name).st_mtime_ns for name in before}
    assert after == before  # no finished frame was rendered again
    (task,) = json.load(open(tmp_path / "report.json"))["tasks"]
    last = task["attempts"][-1]
    done_before = {int(name[5:9]) for name in before}
    assert done_before <= set(last["skipped"]) and sorted(last["skipped"] + last["rendered"]) == list(range(1, 9))
    time.sleep(1.0)
    assert not server.is_running() or server.status() == psutil.STATUS_ZOMBIE  # the orphan stopped


def test_farm_on_a_running_scheduler_with_workers_started_by_hand(tmp_path, user_dir):
    """`--scheduler`: the way a SLURM or Kubernetes cluster is used, here `dask scheduler` + two `dask worker`."""
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    processes = [
        subprocess.Popen(
            [*dask, "--scheduler-file", scheduler_file, "--port", "0", "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        for name in ("a", "b"):
            processes.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "distributed.cli.dask_worker",
                        "--scheduler-file",
                        scheduler_file,
                        "--nthreads",
                        "1",
                        "--resources",
                        "blender=1",
                        "--name",
                        name,
                        "--no-dashboard",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        address = json.load(open(scheduler_file))["address"]
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        spec = turntable_spec(tmp_path, "turn.json", 4)
        done = run_farm(
            spec, "--scheduler", address, "--frames-per-task", "1", user_dir=user_dir, report=tmp_path / "report.json"
        )
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    finally:
        for process in processes[::-1]:
            process.terminate()
            process.wait(timeout=30)
    report = json.load(open(tmp_path / "report.json"))
    assert sorted(w["name"] for w in report["workers"].values()) == ["a", "b"]
    assert frame_images(tmp_path) == [f"turn_000{n}.png" for n in (1, 2, 3, 4)]
    assert {t["attempts"][0]["worker_name"] for t in report["tasks"]} <= {"a", "b"}


def test_ctrl_c_cancels_the_job_keeps_its_frames_and_a_second_run_finishes_it(tmp_path, user_dir):
    import psutil

    """Also when the farm's parent ignores SIGINT (a Blender session, a test runner after one, does): the farm
    restores Ctrl-C for itself (it once ran to the end and exited 0)."""
    spec = turntable_spec(tmp_path, "turn.json", 8, resolution=96, samples=64)
    farm = farm_until(
        tmp_path / "turn_0001.report.json", spec, "--frames-per-task", "2", user_dir=user_dir, ignoring_sigint=True
    )
    try:
        farm.send_signal(signal.SIGINT)
        output, _ = farm.communicate(timeout=120)
    finally:
        if farm.poll() is None:
            farm.kill()
    assert farm.returncode == 130, output[-3000:]
    assert "interrupted" in output and "CANCELLED" in output
    report = json.load(open(tmp_path / "report.json"))
    (entry,) = report["specs"]
    assert entry["status"] == "cancelled" and len(entry["rendered"]) < 8
    assert any(task.get("cancelled") for task in report["tasks"])
    time.sleep(1.0)
    serving = [
        p
        for p in psutil.process_iter(["cmdline"])
        if str(user_dir) in (p.info["cmdline"] or [])
        and "serve" in p.info["cmdline"]
        and p.status() != psutil.STATUS_ZOMBIE
    ]
    assert serving == [], "a worker's Blender outlived the cancelled job"
    kept = {n: os.stat(tmp_path / n).st_mtime_ns for n in os.listdir(tmp_path) if n.endswith(".report.json")}
    done = run_farm(spec, "--workers", "2", user_dir=user_dir, report=tmp_path / "again.json")
    assert done.returncode == 0, done.stdout[-2000:]
    assert frame_images(tmp_path) == [f"turn_000{n}.png" for n in range(1, 9)]
    assert {name: os.stat(tmp_path / name).st_mtime_ns for name in kept} == kept
