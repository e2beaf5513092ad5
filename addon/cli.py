"""The batch command: `blender --background --command voxel_optics render SPEC.json …` (tools/render_spec.py's too).

    blender -b -c voxel_optics render SPEC.json [SPEC.json …] [--output PATH | --output-dir DIR]
                                     [--resolution W H] [--samples N] [--frames N] [--keep-scene]
                                     [--only-frames LIST] [--skip-done] [--threads N]
    blender -b -c voxel_optics validate SPEC.json [SPEC.json …]
    blender -b -c voxel_optics serve     (render tasks read from stdin: tools/farm.py's workers; addon/serve.py)

Exit status 0 when every spec rendered (or validated), 1 when one failed (the message names the spec,
the field, what was expected and what was found; with several specs a summary names each failure last), 2 for a
wrong command line, 130 when SIGTERM (or a script's core.cancel call) cancelled it: the frame being rendered
stops, the frames already written stay whole.
"""

import argparse
import contextlib
import signal
import sys

import bpy

from ..core import cancel

COMMAND = "voxel_optics"
_handles = []


def _parser():
    parser = argparse.ArgumentParser(
        prog=f"blender --background --command {COMMAND}",
        description="Voxel Optics batch rendering from RenderSpec JSON files.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="{render,validate,serve}")
    render = commands.add_parser("render", help="render each spec (images + a .report.json beside each)")
    render.add_argument("specs", nargs="+", metavar="SPEC.json")
    render.add_argument("--output", help="image path replacing the spec's output (one spec only)")
    render.add_argument("--output-dir", help="folder for the images (the spec's file names kept)")
    render.add_argument(
        "--resolution", nargs=2, type=int, metavar=("WIDTH", "HEIGHT"), help="quick look: another resolution"
    )
    render.add_argument("--samples", type=int, help="quick look: another sample count")
    render.add_argument("--frames", type=int, metavar="N", help="quick look: only the first N frames")
    render.add_argument(
        "--keep-scene",
        action="store_true",
        help="keep the objects already in the scene (default: start from an empty scene)",
    )
    render.add_argument(
        "--only-frames",
        type=_frame_list,
        metavar="LIST",
        help="render only these scene frames of the spec's, e.g. 1-6,9 (a farm's task, a Flamenco chunk)",
    )
    render.add_argument(
        "--skip-done", action="store_true", help="skip frames whose image and report exist (resume a job)"
    )
    render.add_argument("--threads", type=int, metavar="N", help="render threads (default: all cores)")
    validate = commands.add_parser("validate", help="check each spec and the files it names, render nothing")
    validate.add_argument("specs", nargs="+", metavar="SPEC.json")
    commands.add_parser("serve", help="render the tasks read from stdin, one JSON object a line (tools/farm.py)")
    return parser


def _frame_list(text):
    from ..core.spec import parse_frame_list

    try:
        return parse_frame_list(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _error(text):
    print(f"Voxel Optics: error: {text}", file=sys.stderr, flush=True)


def _scene_context():
    """The context operators need; in `--command` mode there may be no window to give a scene."""
    context = bpy.context
    if context.scene is not None:
        return contextlib.nullcontext()
    scene = bpy.data.scenes[0] if bpy.data.scenes else bpy.data.scenes.new("Scene")
    return context.temp_override(scene=scene, view_layer=scene.view_layers[0], collection=scene.collection)


def main(argv):
    """Run the command line ``argv`` (the words after `--command voxel_optics`); returns the exit status."""
    from ..adapter.render_job import RenderError
    from ..core.spec import SpecError

    parser = _parser()
    try:
        args = parser.parse_args(list(argv))
    except SystemExit as exit_:  # argparse: --help (0) or a usage error (2, message printed)
        return int(exit_.code or 0)
    if args.command == "serve":
        from . import serve

        with _scene_context():
            return serve.serve(sys.stdin)
    if args.command == "render":
        if args.output and len(args.specs) > 1:
            _error(f"--output names one image path, so it takes one spec; found {len(args.specs)} specs")
            return 2
        if args.output and args.output_dir:
            _error("give --output or --output-dir, not both")
            return 2
        for name, value in (("--samples", args.samples), ("--frames", args.frames), ("--threads", args.threads)):
            if value is not None and value < 1:
                _error(f"{name} must be at least 1, found {value}")
                return 2
    failures = []
    with cancel.scope(cancel.Token()), _cancelled_by_signals():
        for n, path in enumerate(args.specs):
            try:
                _run_spec(args, path)
            except cancel.Cancelled:
                left = len(args.specs) - n
                _error(f"cancelled (SIGTERM or a cancel call) in {path}: {left} spec(s) not finished")
                _summary(args.specs, failures, cancelled=args.specs[n:])
                return 130
            except (SpecError, RenderError, OSError, ValueError) as error:
                _error(str(error))
                failures.append((path, str(error)))
            except Exception as error:  # an unexpected failure still ends in a message and a non-zero status
                import traceback

                traceback.print_exc()
                _error(f"{path}: {type(error).__name__}: {error}")
                failures.append((path, f"{type(error).__name__}: {error}"))
    _summary(args.specs, failures)
    return 1 if failures else 0


def _run_spec(args, path):
    """Validate or render one spec."""
    from ..adapter.render_job import render_spec_file
    from ..core.spec import RenderSpec

    if args.command == "validate":
        RenderSpec.load(path).check_files()
        print(f"Voxel Optics: {path}: valid", flush=True)
        return
    with _scene_context():
        reports = render_spec_file(
            bpy.context,
            path,
            args.output,
            clear_scene=not args.keep_scene,
            output_dir=args.output_dir,
            resolution=args.resolution,
            samples=args.samples,
            max_frames=args.frames,
            only=args.only_frames,
            skip_done=args.skip_done,
            threads=args.threads,
        )
    if not reports:
        print(f"Voxel Optics: {path}: nothing to render (every frame asked for is done)", flush=True)
        return
    print(f"Voxel Optics: {path}: {len(reports)} frame(s) written, last {reports[-1]['image']}", flush=True)


def _summary(specs, failures, cancelled=()):
    """The last lines of a batch of several specs: how many did what, and each failure with its message."""
    if len(specs) < 2 and not cancelled:
        return
    ok = len(specs) - len(failures) - len(cancelled)
    print(
        f"Voxel Optics: {ok} of {len(specs)} spec(s) done, {len(failures)} failed"
        + (f", {len(cancelled)} cancelled" if cancelled else ""),
        file=sys.stderr,
        flush=True,
    )
    for path, message in failures:
        print(f"  failed: {path}: {message}", file=sys.stderr, flush=True)
    for path in cancelled:
        print(f"  cancelled: {path}", file=sys.stderr, flush=True)


@contextlib.contextmanager
def _cancelled_by_signals():
    """SIGTERM (a scheduler's, `kill`) cancels the work in force (core.cancel): the frame being rendered stops at
    its next checkpoint, finished frames stay whole, and the command exits 130. (SIGINT stays Blender's own: its
    first Ctrl-C stops the render in progress.)"""
    try:
        previous = signal.signal(signal.SIGTERM, lambda signum, frame: cancel.cancel_all())
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def register():
    _handles.append(bpy.utils.register_cli_command(COMMAND, main))


def unregister():
    while _handles:
        bpy.utils.unregister_cli_command(_handles.pop())
