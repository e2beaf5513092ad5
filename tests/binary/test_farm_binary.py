"""tools/farm.py with `--blender`: the Dask LocalCluster on the host, each worker's Blender the real Debian 4.3.2
binary (`blender -b -t 1 -c voxel_optics serve`, through tools/debian_blender.sh), rendering a turntable in tasks."""

import json
import os
import shlex
import subprocess
import sys

import pytest

from binary_env import BINDS, ROOT, SCRIPT, image_stats

pytest.importorskip("distributed")


def test_farm_with_the_blender_binary(blender_env, tmp_path):
    spec = {
        "format": "voxel_optics.RenderSpec/1",
        "input": {"path": "sample:HEAD_PHANTOM:32:200"},
        "transfer_function": {"preset": "grey_ramp", "window": [0.05, 1.0]},
        "mode": "EMISSION_ABSORPTION",
        "engine": "CYCLES",
        "samples": 4,
        "camera": {"orbit": {"azimuth_deg": 40, "elevation_deg": 25, "distance_factor": 1.1}},
        "resolution": [64, 64],
        "animation": {"kind": "TURNTABLE", "frames": 4, "degrees": 360},
        "output": {"path": "turn_####.png"},
    }
    path = tmp_path / "turn.json"
    path.write_text(json.dumps(spec))
    blender = shlex.join([SCRIPT, *[w for b in BINDS for w in ("--bind", b)], "--", "blender"])
    done = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "tools", "farm.py"),
            str(path),
            "--workers",
            "2",
            "--frames-per-task",
            "2",
            "--blender",
            blender,
            "--report",
            str(tmp_path / "report.json"),
        ],
        env=dict(os.environ, **blender_env),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    report = json.load(open(tmp_path / "report.json"))
    assert report["launcher"] == "blender binary" and len(report["tasks"]) == 2
    assert {t["attempts"][0]["status"] for t in report["tasks"]} == {"done"}
    images = [str(tmp_path / f"turn_000{n}.png") for n in range(1, 5)]
    for image in images:
        frame = json.load(open(image[:-4] + ".report.json"))
        assert frame["blender"].startswith("4.3"), frame["blender"]  # Debian's binary rendered it, not the bpy module
    stats = image_stats(images)
    assert all(stats[image]["middle"]["std"] > 0.005 for image in images), stats
