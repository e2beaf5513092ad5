"""Render many RenderSpecs, and long animations, on a Dask cluster: one task per chunk of frames.

    .venv/bin/python tools/farm.py SPEC.json [SPEC.json …] [--scheduler ADDRESS] [--workers N]
                                  [--threads-per-worker T] [--frames-per-task K] [--retries R] [--report PATH]
                                  [--blender PATH] [--user-dir DIR]
                                  [--output-dir DIR] [--resolution W H] [--samples N] [--frames N]

Without --scheduler it starts a LocalCluster of N worker processes on this machine (default: one per core, one
thread each). Each Dask worker runs its tasks in one long-lived Blender process (`serve`, addon/serve.py): the
bpy module through tools/render_spec.py (the zip installed once into --user-dir), or with --blender a Blender
binary that has the extension installed (`blender -b -t T -c voxel_optics serve`). Blender renders one scene at
a time, so a worker runs one task at a time (Dask's resource "blender": start remote workers with
`--resources blender=1`) and gives its Blender the worker's threads (or --threads-per-worker).

Why one Blender per worker rather than one per task: the volume is then read, converted to OpenVDB and prepared
(the engine's grids, Cycles' loaded volume) once per worker and spec — a task of the spec the worker's Blender
has already built reuses that scene — and Blender's start, the extension's enable and the kernel's load are paid
once per worker instead of once per task. The job report says for each task whether its scene was built or reused
and how many bytes of input it read.

Faults: a task that fails is retried on another worker (up to --retries times); a spec that fails everywhere is
reported and the others finish. A lost worker's task is re-run by Dask elsewhere; frames whose image and report
exist are never rendered again, within a job or when it is run again (resume: only missing frames become tasks).

Prints a line per finished task with a progress bar; writes one JSON report (--report, default
out/farm/report.json) and each worker's Blender log beside it (logs/). Exit status 0 when every spec is done,
1 when one failed, 2 for a wrong command line.
"""

import argparse
import collections
import datetime
import importlib.util
import json
import logging
import os
import shlex
import signal
import subprocess
import sys
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import source_package  # noqa: E402

source_package.install()
from voxel_optics.core import spec as core_spec  # noqa: E402

REPORT_FORMAT = "voxel_optics.FarmReport/1"
RESOURCE = "blender"


def _parser():
    parser = argparse.ArgumentParser(prog="tools/farm.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("specs", nargs="+", metavar="SPEC.json")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: a LocalCluster)")
    parser.add_argument("--workers", type=int, help="LocalCluster: worker processes (default: one per core)")
    parser.add_argument(
        "--threads-per-worker",
        type=int,
        metavar="T",
        help="threads each worker's Blender renders with (default: the worker's)",
    )
    parser.add_argument("--frames-per-task", type=int, default=4, metavar="K", help="frames in one task (default 4)")
    parser.add_argument("--retries", type=int, default=2, help="tries on other workers after a failure (default 2)")
    parser.add_argument("--report", default=os.path.join(ROOT, "out", "farm", "report.json"), help="the job report")
    parser.add_argument(
        "--blender",
        metavar="PATH",
        help="a Blender binary with the extension installed (or a command line that runs one, split as a shell would)",
    )
    parser.add_argument(
        "--user-dir",
        default=os.environ.get("VOXEL_OPTICS_USER_DIR", os.path.join(ROOT, "out", "blender-user")),
        help="the bpy module's Blender user folder (as tools/render_spec.py's)",
    )
    parser.add_argument("--output-dir", help="folder for the images (the specs' file names kept)")
    parser.add_argument("--resolution", nargs=2, type=int, metavar=("WIDTH", "HEIGHT"), help="quick look")
    parser.add_argument("--samples", type=int, help="quick look: another sample count")
    parser.add_argument("--frames", type=int, metavar="N", help="quick look: only the first N frames of each spec")
    return parser


# -- the plan: which frames of which spec, in tasks ----------------------------------------------------------------


def plan(paths, args):
    """(tasks, specs): a task per chunk of frames still to render; per spec its frames, those already done, or
    the reason it cannot be rendered (a bad spec or a missing file fails here, on no worker)."""
    tasks, specs = [], {}
    for path in paths:
        if os.path.abspath(path) in specs:  # named twice: its frames once
            continue
        entry = specs.setdefault(os.path.abspath(path), {"spec": os.path.abspath(path), "status": "planned"})
        try:
            spec = core_spec.apply_overrides(
                core_spec.RenderSpec.load(path), None, args.output_dir, args.resolution, args.samples
            )
            spec.check_files()
        except (core_spec.SpecError, OSError, ValueError) as error:
            entry.update(status="failed", message=str(error), frames=[], done_before=[])
            continue
        frames = list(zip(spec.animation.frame_numbers(), spec.output_paths()))[: args.frames]
        todo = [frame for frame, image in frames if not core_spec.frame_done(image)]
        entry.update(
            frames=[frame for frame, _ in frames],
            done_before=[frame for frame, image in frames if core_spec.frame_done(image)],
            images=[image for _, image in frames],
        )
        for start in range(0, len(todo), args.frames_per_task):
            chunk = todo[start : start + args.frames_per_task]
            tasks.append(
                {
                    "id": f"{os.path.basename(path)}:{core_spec.format_frame_list(chunk)}",
                    "spec": os.path.abspath(path),
                    "frames": chunk,
                    "output_dir": os.path.abspath(args.output_dir) if args.output_dir else None,
                    "resolution": args.resolution,
                    "samples": args.samples,
                }
            )
        if not todo:
            entry["status"] = "done"
    return tasks, specs


# -- on a worker: its Blender process -------------------------------------------------------------------------------
# Dask pickles these functions by value (this file is not importable on a remote worker or scheduler), so they use
# the standard library only (what they need of ours comes in `launch`), and what must outlive a task (the Blender
# process, its lock) hangs on the worker object, not in this module's globals.


def launch_command(launch, threads):
    if launch["blender"]:  # a path, or a command line that runs Blender (a container's or a chroot's wrapper)
        blender = shlex.split(launch["blender"])
        return [*blender, "--background", "--threads", str(threads), "--command", "voxel_optics", "serve"]
    return [launch["python"], launch["render_spec"], "serve", "--user-dir", launch["user_dir"]]


class BlenderServer:
    """One `serve` process: a task in on stdin, its result line out on stdout, the rest into the worker's log."""

    def __init__(self, command, log_path, env, result_prefix):
        self.result_prefix = result_prefix
        os.makedirs(os.path.dirname(log_path), exist_ok=True)
        self.log = open(log_path, "a", encoding="utf-8", buffering=1)
        self.log.write(f"--- {datetime.datetime.now().isoformat(timespec='seconds')} {' '.join(command)}\n")
        self.process = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            env=env,
        )
        self.tail = collections.deque(maxlen=15)

    def alive(self):
        return self.process.poll() is None

    def run(self, task):
        try:
            self.process.stdin.write(json.dumps(task) + "\n")
            self.process.stdin.flush()
        except OSError:
            pass  # it has died: the read below says how
        for line in self.process.stdout:
            if line.startswith(self.result_prefix):
                return json.loads(line[len(self.result_prefix) :])
            self.log.write(line)
            self.tail.append(line.rstrip())
        status = self.process.wait()
        return {
            "status": "failed",
            "message": f"Blender exited with status {status} during the task; its last lines: " + " | ".join(self.tail),
            "died": True,
        }

    def close(self):
        if self.alive():
            self.process.stdin.close()
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
        self.log.close()


def render_task(task, launch):
    """Run one task on this Dask worker, in its Blender process (started, or restarted after a crash, here)."""
    from distributed import get_worker

    worker = get_worker()
    threads = launch["threads"] or worker.state.nthreads
    lock = worker.__dict__.setdefault("_voxel_optics_lock", threading.Lock())
    with lock:
        server = getattr(worker, "_voxel_optics_server", None)
        if server is None or not server.alive():
            env = dict(os.environ, VOXEL_OPTICS_FARM_WORKER=str(worker.name))
            name = f"worker-{worker.name}-{os.getpid()}.log"
            log = os.path.join(launch["log_dir"], name)
            server = BlenderServer(launch_command(launch, threads), log, env, launch["result_prefix"])
            worker._voxel_optics_server = server
        result = server.run(dict(task, threads=threads))
        if result.pop("died", False):
            worker._voxel_optics_server = None
    result.update(worker=worker.address, worker_name=str(worker.name), threads=threads)
    return result


def close_servers(dask_worker=None, kill=False):
    """Stop this worker's Blender process (client.run at the end of a job; ``kill``: now, mid-frame, on Ctrl-C)."""
    server = getattr(dask_worker, "_voxel_optics_server", None)
    if server is not None:
        if kill:
            server.process.kill()
        server.close()
        dask_worker._voxel_optics_server = None
    return True


# -- the job ----------------------------------------------------------------------------------------------------


class Job:
    """The tasks in flight, their tries and the report; prints a line per finished task."""

    def __init__(self, client, tasks, specs, args, launch):
        self.client, self.tasks, self.specs, self.args, self.launch = client, tasks, specs, args, launch
        self.started = time.perf_counter()
        self.frames_total = sum(len(task["frames"]) for task in tasks)
        self.frames_done = self.tasks_done = 0
        self.records = []
        workers = client.scheduler_info()["workers"]
        self.resources = (
            {RESOURCE: 1}
            if workers and all(RESOURCE in info.get("resources", {}) for info in workers.values())
            else None
        )

    def submit(self, task, worker):
        return self.client.submit(
            render_task,
            task,
            self.launch,
            pure=False,
            key=f"render-{task['id']}-{time.monotonic_ns()}",
            resources=self.resources,
            workers=[worker],
            allow_other_workers=True,  # if that worker is lost, Dask runs the task on another
        )

    def run(self):
        """Feed each worker one task at a time, in the plan's order, preferring the spec its Blender has built
        (Dask assigns independent tasks with restrictions to workers at once and in no order of ours, which
        would make a worker's Blender switch between specs) and, for a retry, a worker that has not tried it."""
        from distributed import wait

        self.queue = queue = [(task, []) for task in self.tasks]
        self.inflight = inflight = {}
        last_spec, waited = {}, False
        while queue or inflight:
            workers = list(self.client.scheduler_info()["workers"])
            busy = {worker for _, _, worker in inflight.values()}
            for worker in workers:
                if worker not in busy and queue:
                    chosen = self._next_for(worker, workers, queue, last_spec.get(worker))
                    if chosen is not None:
                        queue.remove(chosen)
                        inflight[self.submit(chosen[0], worker)] = (*chosen, worker)
            if not inflight:
                if not waited:
                    print("farm: waiting for workers to join the scheduler", flush=True)
                    waited = True
                time.sleep(1.0)
                continue
            try:
                done, _ = wait(list(inflight), timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue  # look again for workers that joined (a lost worker's replacement)
            for future in done:
                task, attempts, _ = inflight.pop(future)
                try:
                    result = future.result()
                except Exception as error:  # a task Dask gave up on (a worker lost too often: KilledWorker)
                    result = {"status": "failed", "message": f"{type(error).__name__}: {error}", "worker": None}
                attempts.append(result)
                if result.get("worker"):
                    last_spec[result["worker"]] = task["spec"]
                if result["status"] != "done" and len(attempts) <= self.args.retries:
                    self.say(task, result, f"failed ({result['message']}); trying another worker")
                    queue.insert(0, (task, attempts))
                else:
                    self.finish(task, attempts)
        return self.report()

    @staticmethod
    def _next_for(worker, workers, queue, spec):
        """The first queued task this worker may run (not one it failed, unless every worker has), of ``spec`` if
        there is one."""
        allowed = [
            entry
            for entry in queue
            if worker not in {a.get("worker") for a in entry[1]} or set(workers) <= {a.get("worker") for a in entry[1]}
        ]
        same = [entry for entry in allowed if entry[0]["spec"] == spec]
        return (same or allowed or [None])[0]

    def cancel(self):
        """Ctrl-C: the tasks not finished are cancelled (their finished frames stay: run the job again to resume)."""
        self.client.cancel(list(self.inflight))
        for task, attempts in [*self.queue, *[(task, attempts) for task, attempts, _ in self.inflight.values()]]:
            self.records.append(
                {
                    "task": task["id"],
                    "spec": task["spec"],
                    "frames": task["frames"],
                    "attempts": attempts,
                    "cancelled": True,
                }
            )
            entry = self.specs[task["spec"]]
            if entry["status"] != "failed":
                entry["status"], entry["message"] = "cancelled", "the job was interrupted (Ctrl-C)"
        self.queue, self.inflight = [], {}

    def finish(self, task, attempts):
        last = attempts[-1]
        self.tasks_done += 1
        if last["status"] == "done":
            self.frames_done += len(task["frames"])
            detail = (
                f"{len(last['rendered'])} rendered"
                + (f", {len(last['skipped'])} already done" if last["skipped"] else "")
                + f", scene {last['scene']}, {last['seconds']:.1f} s"
            )
        else:
            detail = f"FAILED after {len(attempts)} tries: {last['message']}"
        self.say(task, last, detail)
        self.records.append({"task": task["id"], "spec": task["spec"], "frames": task["frames"], "attempts": attempts})
        entry = self.specs[task["spec"]]
        if last["status"] != "done":
            entry["status"], entry["message"] = "failed", last["message"]
            entry.setdefault("failed_frames", []).extend(task["frames"])

    def say(self, task, result, detail):
        width = 24
        filled = round(width * self.tasks_done / max(1, len(self.tasks)))
        bar = "#" * filled + "-" * (width - filled)
        worker = result.get("worker_name", result.get("worker"))
        print(
            f"farm: [{bar}] {self.tasks_done}/{len(self.tasks)} tasks, {self.frames_done}/{self.frames_total} frames, "
            f"{time.perf_counter() - self.started:.0f} s | {task['id']} on worker {worker}: {detail}",
            flush=True,
        )

    def report(self):
        for entry in self.specs.values():
            attempts = [a for r in self.records if r["spec"] == entry["spec"] for a in r["attempts"]]
            if entry["status"] == "planned":
                entry["status"] = "done"
            entry["rendered"] = sorted(f for a in attempts if a["status"] == "done" for f in a["rendered"])
            entry["scenes_built"] = sum(a.get("scene") == "built" for a in attempts)
            entry["input_bytes_read"] = sum(a.get("input_bytes_read", 0) for a in attempts)
        info = self.client.scheduler_info()
        return {
            "format": REPORT_FORMAT,
            "scheduler": info.get("address"),
            "workers": {
                address: {"name": str(w.get("name")), "threads": w.get("nthreads")}
                for address, w in info["workers"].items()
            },
            "launcher": "blender binary" if self.launch["blender"] else "bpy module",
            "frames_per_task": self.args.frames_per_task,
            "retries": self.args.retries,
            "seconds": time.perf_counter() - self.started,
            "finished": datetime.datetime.now().isoformat(timespec="seconds"),
            "specs": list(self.specs.values()),
            "tasks": self.records,
        }


def _cluster(args):
    from distributed import LocalCluster

    cores = os.cpu_count() or 1
    workers = args.workers or cores
    return LocalCluster(
        n_workers=workers,
        threads_per_worker=args.threads_per_worker or max(1, cores // workers),
        processes=True,
        resources={RESOURCE: 1},
        dashboard_address=":0" if importlib.util.find_spec("bokeh") else None,
        silence_logs=logging.ERROR,
    )


def _launch(args, log_dir):
    """What a worker needs to start its Blender (plain data: it travels to the workers)."""
    common = {"threads": args.threads_per_worker, "log_dir": log_dir, "result_prefix": core_spec.SERVE_RESULT_PREFIX}
    if args.blender:
        return {"blender": args.blender, **common}
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import build

    if not os.path.exists(build.zip_path()):  # build once here, not in every worker
        subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build.py"), "build"], check=True)
    return {
        "blender": None,
        "python": sys.executable,
        "render_spec": os.path.join(ROOT, "tools", "render_spec.py"),
        "user_dir": os.path.abspath(args.user_dir),
        **common,
    }


def _write(path, report):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".part", "w", encoding="utf-8") as handle:
        json.dump(report, handle, indent=2)
    os.replace(path + ".part", path)


def main(argv):
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    for name in ("workers", "threads_per_worker", "frames_per_task", "samples", "frames"):
        value = getattr(args, name)
        if value is not None and value < 1:
            print(f"farm: error: --{name.replace('_', '-')} must be at least 1, found {value}", file=sys.stderr)
            return 2
    if args.retries < 0:
        print(f"farm: error: --retries must be at least 0, found {args.retries}", file=sys.stderr)
        return 2
    if args.scheduler and args.workers:
        print("farm: error: --workers sizes a LocalCluster; a --scheduler's cluster has its own", file=sys.stderr)
        return 2
    # Ctrl-C cancels the job also when the farm was started with SIGINT ignored: a parent that ignores it (a Blender
    # session, a test runner after one, some job runners) passes that on, and Python then raises no
    # KeyboardInterrupt; measured: with SIGINT ignored in the parent the job ran to its end and exited 0
    signal.signal(signal.SIGINT, signal.default_int_handler)
    tasks, specs = plan(args.specs, args)
    for entry in specs.values():
        if entry["status"] == "failed":
            print(f"farm: error: {entry['message']}", file=sys.stderr, flush=True)
        elif entry["done_before"]:
            print(f"farm: {entry['spec']}: {len(entry['done_before'])} frame(s) already done, skipped", flush=True)
    report_path = os.path.abspath(args.report)
    launch = _launch(args, os.path.join(os.path.dirname(report_path), "logs"))
    from distributed import Client

    cluster = None if args.scheduler else _cluster(args)
    client = Client(args.scheduler or cluster)
    try:
        if importlib.util.find_spec("bokeh"):
            print(f"farm: Dask dashboard {client.dashboard_link}", flush=True)
        count = len(client.scheduler_info()["workers"])
        print(f"farm: {len(tasks)} task(s), {sum(len(t['frames']) for t in tasks)} frame(s) on {count} worker(s)")
        job = Job(client, tasks, specs, args, launch)
        try:
            report = job.run()
            client.run(close_servers)
        except KeyboardInterrupt:
            print("farm: interrupted: cancelling the tasks not finished (run the job again to resume)", flush=True)
            job.cancel()
            client.run(close_servers, kill=True)
            report = job.report()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    _write(report_path, report)
    failed = [entry for entry in report["specs"] if entry["status"] in ("failed", "cancelled")]
    print(
        f"farm: {len(report['specs']) - len(failed)}/{len(report['specs'])} spec(s) done in "
        f"{report['seconds']:.1f} s; report {report_path}",
        flush=True,
    )
    for entry in failed:
        print(f"farm: {entry['status'].upper()} {entry['spec']}: {entry['message']}", file=sys.stderr, flush=True)
    if any(entry["status"] == "cancelled" for entry in failed):
        return 130
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
