"""Files written whole or not at all: every file the extension writes (grids, atlases, reports, specs) is written
to a hidden temporary file beside its place and moved there last (os.replace, atomic within a folder). A failed,
killed or cancelled write leaves the old file (or none), and no temporary file."""

import os
import tempfile

from . import cancel


def write_whole(path, write, suffix=None, fixed=False):
    """``write(temporary)`` into a temporary file beside ``path``, then move it into place; returns ``path``.

    ``suffix`` (default: ``path``'s extension) ends the temporary name, for writers that pick a format by it. The
    temporary file is made unique (two processes may write one cache file), or with ``fixed`` named
    `.<stem>.part<suffix>` and not made beforehand: a process killed while it renders a frame for seconds then
    leaves at most that file, which the next write of the frame replaces. A cancel checkpoint (core.cancel) comes
    last before the move: a cancelled write leaves nothing."""
    path = os.fspath(path)
    folder, name = os.path.split(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    suffix = os.path.splitext(name)[1] if suffix is None else suffix
    if fixed:
        temporary = os.path.join(folder, f".{os.path.splitext(name)[0]}.part{suffix}")
    else:
        handle, temporary = tempfile.mkstemp(prefix=f".{name}.", suffix=suffix, dir=folder)
        os.close(handle)
    try:
        write(temporary)
        cancel.checkpoint()
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)
    return path


def write_text(path, text):
    """``text`` (UTF-8) into ``path``, whole or not at all."""

    def write(temporary):
        with open(temporary, "w", encoding="utf-8") as handle:
            handle.write(text)

    return write_whole(path, write)
