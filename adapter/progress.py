"""Progress for long work: wm.progress_* in the UI, one console line per step in background mode."""

import sys

import bpy


class Progress:
    """`with Progress(context, "Importing", 4) as p: p.step("reading")` …"""

    def __init__(self, context, title, total):
        self.wm, self.title, self.total, self.done = context.window_manager, title, max(int(total), 1), 0
        self.console = bpy.app.background

    def __enter__(self):
        if not self.console:
            self.wm.progress_begin(0, self.total)
        return self

    def step(self, what):
        self.done += 1
        if self.console:
            print(f"Voxel Optics: {self.title}: [{self.done}/{self.total}] {what}", file=sys.stderr, flush=True)
        else:
            self.wm.progress_update(self.done)

    def __exit__(self, *exc):
        if not self.console:
            self.wm.progress_end()
        return False
