"""A child Blender for tests/blender/test_faults.py: imports a file with the cache folder given (a tmpfs its parent
mounted read-only or tiny) and prints the outcome as one JSON line.

    python fault_child.py KIND CACHE_DIR SOURCE USER_DIR
"""

import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import blender_session  # noqa: E402

kind, cache, source, user_dir = sys.argv[1:5]
bpy = blender_session.start(user_dir)
bpy.ops.preferences.addon_enable(module=blender_session.MODULE)
bpy.context.preferences.addons[blender_session.MODULE].preferences.cache_dir = cache


def state():
    return [sorted(o.name for o in bpy.data.objects), len(bpy.data.volumes), len(bpy.data.materials)]


before = state()
outcome = {"kind": kind, "raised": False, "message": ""}
try:
    outcome["result"] = sorted(bpy.ops.voxel_optics.import_volume(filepath=source))
except RuntimeError as error:  # an operator's ERROR report, as bpy.ops raises it in background mode
    outcome.update(raised=True, message=str(error))
outcome.update(before=before, after=state(), cache_after=sorted(os.listdir(cache)) if os.path.isdir(cache) else [])
print(json.dumps(outcome), flush=True)
