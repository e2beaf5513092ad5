"""Shared by the binary tests: run a command in the Debian root (tools/debian_blender.sh) and read images there.

Nothing here imports bpy: the host only starts processes and reads files. Each command's output goes to
out/binary/logs/<name>.log and its time to out/binary/timings.json (written by conftest.py at the session's end).
"""

import glob
import json
import os
import shlex
import signal
import subprocess
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "tools", "debian_blender.sh")
SHARED_DATA = os.path.join(os.path.dirname(ROOT), "shared", "data")
OUT = os.path.join(ROOT, "out", "binary")
LOGS = os.path.join(OUT, "logs")
IMAGE_STATS = os.path.join(ROOT, "tests", "binary", "image_stats.py")
IMAGE_DIFF = os.path.join(ROOT, "tests", "binary", "image_diff.py")
EXTENSION_ID = "voxel_optics"
SETUP_TIMEOUT = 3600  # a first run builds the root: debootstrap + apt-get, 2-10 minutes with a fast mirror

TIMINGS = []
BINDS = []  # host folders bound into the root for every command (the session's temporary folder)


def write_timings():
    if TIMINGS:
        os.makedirs(OUT, exist_ok=True)
        with open(os.path.join(OUT, "timings.json"), "w") as f:
            json.dump(TIMINGS, f, indent=1)


class Result:
    def __init__(self, name, command, returncode, stdout, stderr, seconds):
        self.name, self.command, self.returncode = name, command, returncode
        self.stdout, self.stderr, self.seconds = stdout, stderr, seconds

    @property
    def output(self):
        return self.stdout + self.stderr

    def describe(self):
        """For assertion messages: the command, its status and the end of its output."""
        return (
            f"{shlex.join(self.command)}\n→ exit {self.returncode} after {self.seconds:.1f} s; log "
            f"{os.path.join(LOGS, self.name + '.log')}\n--- stdout (end) ---\n{self.stdout[-4000:]}\n"
            f"--- stderr (end) ---\n{self.stderr[-4000:]}"
        )


def run_in_root(name, command, env=None, timeout=600, check=False):
    """Run `command` inside the Debian root (tools/debian_blender.sh), the session's temporary folder bound in.

    Its output is kept in out/binary/logs/<name>.log; a command past `timeout` is killed with its process group."""
    full = [SCRIPT] + [word for path in BINDS for word in ("--bind", path)] + ["--"] + list(command)
    environment = dict(os.environ, **(env or {}))
    started = time.monotonic()
    process = subprocess.Popen(
        full,
        cwd=ROOT,
        env=environment,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        start_new_session=True,
    )
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            stdout, stderr = process.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            stdout, stderr = process.communicate()
        stderr += f"\n[killed after {timeout} s]"
        process.returncode = -9 if process.returncode is None else process.returncode
    result = Result(name, list(command), process.returncode, stdout, stderr, time.monotonic() - started)
    os.makedirs(LOGS, exist_ok=True)
    with open(os.path.join(LOGS, name + ".log"), "w") as f:
        f.write(
            f"$ {shlex.join(full)}\n# exit {result.returncode} after {result.seconds:.1f} s\n"
            f"--- stdout ---\n{stdout}\n--- stderr ---\n{stderr}\n"
        )
    TIMINGS.append({"name": name, "returncode": result.returncode, "seconds": round(result.seconds, 2)})
    if check:
        assert result.returncode == 0, result.describe()
    return result


def walk_ui(name, folder, volume, *walk_args, env=None, timeout=1500, screen=(1600, 1000)):
    """tools/ui_walk.py on ``volume`` in Debian's Blender under Xvfb, its screenshots and log in ``folder`` (which
    must exist); {"result", "log", "folder", "steps": {step name: entry}} (the log's "ok" is the caller's to check)."""
    width, height = map(str, screen)
    command = ["xvfb-run", "-a", "-s", f"-screen 0 {width}x{height}x24", "blender", "--window-geometry", "0", "0"]
    command += [width, height, "--python", os.path.join(ROOT, "tools", "ui_walk.py"), "--"]
    command += ["--volume", os.path.relpath(volume, ROOT), *walk_args, "--out", folder, "--timeout", str(timeout - 100)]
    result = run_in_root(name, command, env=env, timeout=timeout)
    log_path = os.path.join(folder, "ui_walk.json")
    assert os.path.isfile(log_path), result.describe()
    with open(log_path) as handle:
        log = json.load(handle)
    return {"result": result, "log": log, "folder": folder, "steps": {s["step"]: s for s in log["steps"]}}


def image_stats(paths):
    """Pixel statistics of image files (PNG, EXR, …), read inside the root by Debian's OpenImageIO."""
    result = run_in_root(f"image_stats_{len(TIMINGS)}", ["python3", IMAGE_STATS, *paths], timeout=300, check=True)
    return json.loads(result.stdout)


def image_diff(golden, new, diff):
    """How ``new`` differs from ``golden`` (tests/binary/image_diff.py, inside the root); the differences drawn
    into ``diff``."""
    name = f"image_diff_{os.path.basename(new)[:-4]}"
    return json.loads(run_in_root(name, ["python3", IMAGE_DIFF, golden, new, diff], timeout=300, check=True).stdout)


def package_versions(names):
    """{package: version} of Debian packages installed in the root."""
    result = run_in_root("package_versions", ["dpkg-query", "-W", "-f", "${Package} ${Version}\\n", *names])
    return dict(line.split(" ", 1) for line in result.stdout.splitlines() if " " in line)


def spec_files():
    return sorted(glob.glob(os.path.join(ROOT, "sample_data", "specs", "*.json")))
