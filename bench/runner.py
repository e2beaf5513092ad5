"""Finds the case modules (bench/cases/*.py), starts Blender once, runs each case and writes its results.

`python -m bench [--quick] [--only NAME[,NAME…]] [--list]`; see bench/README.md.
"""

import argparse
import glob
import importlib
import json
import os
import pkgutil
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import traceback

from . import metrics, summary
from .context import Context

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")
SHARED_DATA = os.path.join(os.path.dirname(ROOT), "shared", "data")
VOLUMES = os.path.join(SHARED_DATA, "volumes")
SOURCE_FOLDERS = ("core", "addon", "operators", "nodes", "engine", "sample_data")


def discover():
    """{NAME: module} of every module in bench/cases with a NAME and a run(ctx), ordered by (ORDER, NAME)."""
    from . import cases

    found = {}
    for info in pkgutil.iter_modules(cases.__path__):
        if info.name.startswith("_"):
            continue
        try:
            module = importlib.import_module(f"{cases.__name__}.{info.name}")
        except Exception:  # a broken plug-in must not stop the others
            print(
                f"[bench] WARNING: bench/cases/{info.name}.py does not import; skipped:\n{traceback.format_exc()}",
                file=sys.stderr,
                flush=True,
            )
            continue
        if not (isinstance(getattr(module, "NAME", None), str) and callable(getattr(module, "run", None))):
            continue
        if module.NAME in found:
            raise RuntimeError(
                f"two bench cases are named {module.NAME!r}: {found[module.NAME].__file__}, {module.__file__}"
            )
        found[module.NAME] = module
    return dict(sorted(found.items(), key=lambda item: (getattr(item[1], "ORDER", 100), item[0])))


def built_zip():
    """This platform's extension zip in dist/ (tools/build.py's zip_path; built first if missing); warns when
    sources are newer than it."""
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import build

    path = build.zip_path()
    if not os.path.exists(path):
        subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build.py"), "build"], check=True)
    newest_source = max(
        (
            os.path.getmtime(p)
            for folder in SOURCE_FOLDERS
            for p in glob.glob(os.path.join(ROOT, folder, "**", "*.py"), recursive=True)
        ),
        default=0.0,
    )
    if newest_source > os.path.getmtime(path):
        print(
            f"[bench] WARNING: sources are newer than {os.path.basename(path)}: run `make build` "
            "(or `make bench`, which builds first)",
            flush=True,
        )
    return path


def run_probe(module, *args, timeout=600):
    """``python -m <module> ARGS`` in a fresh process (a measurement that needs one): its last stdout line as JSON."""
    command = [sys.executable, "-m", module, *args]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def start_blender(work_dir):
    """bpy with an isolated user folder and the built zip installed by Blender's extension machinery."""
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import blender_session

    bpy = blender_session.start(os.path.join(work_dir, "user"))
    module = blender_session.install(built_zip())
    import importlib

    kernel = importlib.import_module(module + ".engine.kernel")  # enabling started the kernel's compile workers:
    ahead = importlib.import_module(module + ".engine.compile_ahead")  # let them finish before anything is timed
    for storage in ahead.STORAGE:
        ahead.wait(kernel.configure_cache_dir(), storage)
    return bpy, module


def add_speedups(rows, baseline="baseline"):
    """Give every row of a (case, mode) with a ``baseline`` curve its speed-up over that curve at equal RMSE:
    ``speedup`` from wall seconds, and ``speedup_cpu`` from cpu_seconds where every row of the group has them
    (other load on the machine inflates wall times, not CPU times)."""
    groups = {}
    for row in rows:
        if isinstance(row, dict) and row.get("seconds") is not None and row.get("rmse") is not None:
            groups.setdefault((row.get("case"), row.get("mode")), []).append(row)
    for group in groups.values():
        base = [r for r in group if r.get("renderer") == baseline]
        if not base:
            continue
        points = [(r["seconds"], r["rmse"]) for r in base]
        cpu_points = [(r["cpu_seconds"], r["rmse"]) for r in base if r.get("cpu_seconds")]
        for row in group:
            if row.get("renderer") in (baseline, "blender-default"):
                continue  # blender-default renders another image (no transfer function): no equal-error comparison
            row["speedup"] = metrics.speedup_at_equal_error(row["seconds"], row["rmse"], points)
            row["speedup"]["baseline"] = baseline
            if row.get("cpu_seconds") and len(cpu_points) == len(points):
                row["speedup_cpu"] = metrics.speedup_at_equal_error(row["cpu_seconds"], row["rmse"], cpu_points)
    return rows


def _environment(bpy):
    return {
        "blender": bpy.app.version_string,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
    }


def parse(argv):
    parser = argparse.ArgumentParser(prog="python -m bench", description="Voxel Optics speed-against-error bench")
    parser.add_argument("--quick", action="store_true", help="tiny settings for development (< 3 min in all)")
    parser.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="NAME",
        help="run only these cases (repeat or comma-separate); see --list",
    )
    parser.add_argument(
        "--skip",
        action="append",
        default=[],
        metavar="NAME",
        help="run every case but these (repeat or comma-separate)",
    )
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--results", help="results folder (default bench/results, bench/results/quick with --quick)")
    parser.add_argument("--keep-work", action="store_true", help="keep the scratch folder (EXRs, .vdb cache)")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    cases = discover()
    if args.list:
        for name, module in cases.items():
            print(f"{name:22s} {(module.__doc__ or '').strip().splitlines()[0] if module.__doc__ else ''}")
        return 0
    only = [n for item in args.only for n in item.split(",") if n]
    skip = [n for item in args.skip for n in item.split(",") if n]
    unknown = sorted((set(only) | set(skip)) - set(cases))
    if unknown:
        print(f"unknown case(s) {', '.join(unknown)}; cases are {', '.join(cases)}", file=sys.stderr)
        return 2
    selected = {  # an OPT_IN case (the large OME-Zarr: `make bench-large`) runs only when named
        n: m
        for n, m in cases.items()
        if (n in only or (not only and not getattr(m, "OPT_IN", False))) and n not in skip
    }
    results_dir = args.results or (os.path.join(RESULTS, "quick") if args.quick else RESULTS)
    work_dir = tempfile.mkdtemp(prefix="voxel-optics-bench-")
    started = time.perf_counter()
    failures = []
    try:
        bpy, module = start_blender(work_dir)
        ctx = Context(bpy, module, work_dir, results_dir, quick=args.quick)
        bpy.context.preferences.addons[module].preferences.cache_dir = os.path.join(work_dir, "cache")
        environment = _environment(bpy)
        for name, case in selected.items():
            ctx.case, ctx.notes = name, []
            ctx.clean_scene()
            print(f"[bench] === {name} ({'quick' if args.quick else 'full'}) ===", flush=True)
            case_started = time.perf_counter()
            load_before = os.getloadavg()[0]
            payload = {
                "case": name,
                "description": (case.__doc__ or "").strip(),
                "quick": args.quick,
                "resolution": ctx.resolution,
                "environment": environment,
                "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                "summary": getattr(case, "SUMMARY", True),
                "baseline": getattr(case, "BASELINE", "baseline"),
            }
            try:
                rows = list(case.run(ctx) or [])
                add_speedups(rows, payload["baseline"])
                payload["rows"] = rows
            except Exception:  # one case failing must not lose the others' results
                payload["rows"], payload["error"] = [], traceback.format_exc()
                failures.append(name)
                print(payload["error"], file=sys.stderr, flush=True)
            payload["notes"] = list(ctx.notes)
            payload["seconds"] = time.perf_counter() - case_started
            payload["load_average"] = {
                "before": round(load_before, 2),
                "after": round(os.getloadavg()[0], 2),
                "cpus": os.cpu_count(),
            }
            if callable(getattr(case, "summary", None)) and payload["rows"]:
                try:
                    payload["markdown"] = case.summary(payload["rows"])
                except Exception:
                    payload["markdown"] = "summary() failed:\n\n```\n" + traceback.format_exc() + "```"
            if hasattr(case, "plot"):
                payload["plot"] = case.plot(ctx, payload["rows"])
            elif payload["rows"]:
                payload["plot"] = ctx.plot(name, payload["rows"], title=name)
            with open(os.path.join(results_dir, f"{name}.json"), "w") as handle:
                json.dump(payload, handle, indent=1, default=_json_default)
            print(f"[bench] {name}: {len(payload['rows'])} rows in {payload['seconds']:.1f} s", flush=True)
        total = time.perf_counter() - started
        summary.write(results_dir, total_seconds=total, run_cases=list(selected))
        print(
            f"[bench] done in {total:.1f} s; results in {os.path.relpath(results_dir, ROOT)}/"
            + (f"; FAILED: {', '.join(failures)}" if failures else ""),
            flush=True,
        )
    finally:
        if not args.keep_work:
            shutil.rmtree(work_dir, ignore_errors=True)
        else:
            print(f"[bench] scratch folder kept: {work_dir}")
    return 1 if failures else 0


def _json_default(value):
    import numpy as np

    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
