"""A volume's .vdb files in the cache: what is wrong with them (adapter/grid_rebuild.py writes them again).

A volume renders from files the extension wrote into its cache folder: the imported values (one file per frame of a
series) and, for Cycles and EEVEE, the prepared grids in use. Either may be gone (the cache folder cleaned, another
machine) or damaged (a disk that filled up, a copy cut short, another program's file under the name). Blender then
renders nothing where the volume is, and says nothing. :func:`problems` finds it, cheaply enough for a panel's
draw (the file's structure and stamp, checked once per size and time), and :func:`describe` says it in a sentence
with what to do.
"""

import glob
import os

import bpy

from ..core import io as core_io
from ..core import vdb as core_vdb
from ..core.sequence import sequence_frame
from ..core.spec import SAMPLE_PREFIX
from .volume_object import name_digest

_CHECKED = {}  # (path, size, mtime_ns) → problem: a panel redraws often, a file is checked once per state


def values_paths(obj):
    """The .vdb files of the volume's imported values: one, or one per frame of a series (`<name>_0001.vdb`, …)."""
    settings = obj.data.voxel_optics
    first = bpy.path.abspath(settings.values_path or obj.data.filepath)
    if not obj.data.is_sequence:
        return [first]
    base = first[: -len("_0001.vdb")] if first.endswith("_0001.vdb") else first[:-4]
    return [f"{base}_{t + 1:04d}.vdb" for t in range(obj.data.frame_duration)]


def frame_values_path(obj, scene_frame):
    """The values file the volume shows at ``scene_frame``: its only one, or the time series' frame by Blender's
    rule (core.sequence: Start, Frames, Offset, Mode); None where the series shows nothing (Clip)."""
    paths = values_paths(obj)
    if not obj.data.is_sequence:
        return paths[0]
    volume = obj.data
    number = sequence_frame(
        scene_frame, volume.frame_start, volume.frame_duration, volume.frame_offset, volume.sequence_mode
    )
    if number is None or not 1 <= number <= len(paths):
        return None  # (an offset past the files: Blender finds no file either, and draws nothing)
    return paths[number - 1]


def file_problem(path):
    """core.vdb.cache_file_problem for one of our cache files (its name's digest checked), remembered per state."""
    try:
        stat = os.stat(path)
        key = (path, stat.st_size, stat.st_mtime_ns)
    except OSError:
        return "is missing"
    if key not in _CHECKED:
        if len(_CHECKED) > 256:
            _CHECKED.clear()
        _CHECKED[key] = core_vdb.cache_file_problem(path, name_digest(path))
    return _CHECKED[key]


def problems(obj):
    """[(path, phrase)] for each of the volume's files that is missing or damaged: the values, the file in use."""
    found = [(path, file_problem(path)) for path in values_paths(obj)]
    in_use = bpy.path.abspath(obj.data.filepath)
    if not obj.data.is_sequence and in_use not in (p for p, _ in found):
        found.append((in_use, file_problem(in_use)))
    return [(path, problem) for path, problem in found if problem]


def describe(obj, found=None):
    """One sentence for the user: which file, what is wrong, and whether a rebuild can mend it."""
    found = problems(obj) if found is None else found
    if not found:
        return ""
    path, problem = found[0]
    more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
    source = obj.data.voxel_optics.source_path
    if source_available(source):
        remedy = "Rebuild Grids writes it again from " + (source if is_sample(source) else os.path.basename(source))
    else:
        remedy = f"its source {source or '(not recorded)'} is gone too: import the scan again"
    return f"{obj.name}: the grid file {os.path.basename(path)}{more} {problem}; {remedy}"


def source_gone(obj):
    """The note for a volume whose source file is gone but whose grid files are whole."""
    return (
        f"Its source {obj.data.voxel_optics.source_path or '(not recorded)'} is gone: the cached grids are used "
        "(keep the cache folder, or the volume cannot be rebuilt)"
    )


def is_sample(source):
    return source.startswith(SAMPLE_PREFIX)


def source_available(source):
    """The source file (a sample, a file, or a time series' pattern whose frames are there) can be read again."""
    if not source:
        return False
    if is_sample(source):
        return True
    if core_io.series.is_series(source):
        return len(glob.glob(source)) >= 2
    return os.path.exists(source)
