"""One render of the large OME-Zarr in a fresh process, its peak memory measured (bench/cases/large_zarr.py).

`python -m bench.large_zarr_probe USER_DIR STORE OUT.png [--resolution N] [--max-voxels N] [--crop X0 X1 Y0 Y1 Z0 Z1]
[--plane]` installs the built zip into USER_DIR, sets an N × N render, imports STORE through the Import operator
(which frames the camera and reads the level it needs: adapter/ome_zarr.py), optionally adds a cutting plane through
the middle and matches the level again (its cut-away chunks unread), renders with the Voxel Optics engine (EA) and
prints one JSON object: the pyramid facts, seconds, and the process's peak resident memory (VmHWM), Blender's
own included.
"""

import argparse
import json
import os
import sys
import time

from .import_probe import _status_kb

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv):
    parser = argparse.ArgumentParser()
    parser.add_argument("user_dir")
    parser.add_argument("store")
    parser.add_argument("out")
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--max-voxels", type=int, default=0)
    parser.add_argument("--crop", type=int, nargs=6)
    parser.add_argument("--plane", action="store_true")
    args = parser.parse_args(argv)
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import build

    import blender_session

    bpy = blender_session.start(args.user_dir)
    blender_session.install(build.zip_path())
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = args.resolution
    scene.render.resolution_percentage = 100
    options = {"max_voxels": args.max_voxels}
    if args.crop:
        options.update(use_crop=True, crop_min=args.crop[0::2], crop_max=args.crop[1::2])
    rss_before = _status_kb("VmRSS") / 1024
    started = time.perf_counter()
    assert bpy.ops.voxel_optics.import_volume(filepath=args.store, **options) == {"FINISHED"}
    imported = time.perf_counter()
    obj = bpy.context.active_object
    if args.plane:
        assert bpy.ops.voxel_optics.add_cutting_plane(kind="PLANE") == {"FINISHED"}
        bpy.context.active_object.rotation_euler = (0.0, 1.5707963, 0.0)  # keeps +x: half the cell
        bpy.context.view_layer.update()
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.voxel_optics.match_pyramid_level() == {"FINISHED"}
    matched = time.perf_counter()
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="VOXEL_OPTICS") == {"FINISHED"}
    scene.render.filepath = args.out
    scene.render.image_settings.file_format = "PNG"
    moded = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    rendered = time.perf_counter()
    held = json.loads(obj.data.voxel_optics.pyramid_json)
    peak = _status_kb("VmHWM") / 1024  # (not ru_maxrss: after fork + exec it still holds the parent's size)
    print(
        json.dumps(
            {
                "level": held["level"],
                "shape": held["levels"][held["level"]]["shape"],
                "region": held["region"],
                "chunks_read": held["chunks_read"],
                "chunks_missing": held["chunks_missing"],
                "chunks_skipped": held["chunks_skipped"],
                "chunks_in_level": held["chunks_in_level"],
                "bytes_read": held["bytes_read"],
                "import_seconds": round(imported - started, 2),
                "match_seconds": round(matched - imported, 2),
                "mode_seconds": round(moded - matched, 2),
                "render_seconds": round(rendered - moded, 2),
                "peak_rss_mib": round(peak, 1),
                "rss_before_import_mib": round(rss_before, 1),
                "image": os.path.exists(args.out),
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1:])
