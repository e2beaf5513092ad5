"""Render RenderSpec files with the bpy module, through the same code as `blender -b -c voxel_optics render`.

    .venv/bin/python tools/render_spec.py SPEC.json [SPEC.json …] [--output PATH | --output-dir DIR]
                                          [--resolution W H] [--samples N] [--frames N]
                                          [--only-frames LIST] [--skip-done] [--threads N]
    .venv/bin/python tools/render_spec.py serve     (tools/farm.py's workers: tasks on stdin, addon/serve.py)

Starts bpy with its own Blender user folder (out/blender-user, or --user-dir / $VOXEL_OPTICS_USER_DIR),
installs this platform's dist/voxel_optics-*.zip there with Blender's extension machinery (building it if
missing), and runs the extension's batch command. The exit status is the command's: 0 done, 1 a spec
failed (the message says which field and why), 2 a wrong command line.
"""

import importlib
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import blender_session  # noqa: E402


def _take_user_dir(argv):
    user_dir = os.environ.get("VOXEL_OPTICS_USER_DIR", os.path.join(ROOT, "out", "blender-user"))
    if "--user-dir" in argv:
        i = argv.index("--user-dir")
        if i + 1 >= len(argv):
            sys.exit("--user-dir needs a folder")
        user_dir = argv[i + 1]
        del argv[i : i + 2]
    return os.path.abspath(user_dir)


def _zip():
    """This platform's extension zip (tools/build.py builds one per platform), built first if missing."""
    import build

    if not os.path.exists(build.zip_path()):
        subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build.py"), "build"], check=True)
    return build.zip_path()


def main(argv):
    argv = list(argv)
    blender_session.start(_take_user_dir(argv))
    if argv[:1] == ["serve"]:  # several serving processes share a user folder: install there once
        blender_session.install_once(_zip())
    else:
        blender_session.install(_zip())
    cli = importlib.import_module(blender_session.MODULE + ".addon.cli")
    return cli.main(["render", *argv] if not argv or argv[0] not in ("render", "validate", "serve") else argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
