"""Long work in a worker thread while Blender's window stays live, stoppable with Esc.

A modal operator (operators/_base.py's ``InBackground``) hands the bpy-free part of its work — reading a file,
downsampling it, writing its grids: core/ code, which never touches bpy — to :class:`BackgroundWork`, which runs it
in a thread under a cancel token (core.cancel). The operator's timer shows the work's progress; Esc cancels the
token and the operator ends at once, the scene untouched; the thread stops at its next checkpoint and removes
whatever it had begun to write. When the thread is done, the operator does the bpy part in the main thread.

(OpenVDB's Python calls hold the GIL: while one runs — 0.85 s to write a 128 MB grid here — the window waits.)
"""

import threading
import time

from ..core import cancel


class BackgroundWork:
    """``work()`` running in a daemon thread under its own cancel token; its result or the error it raised.

    ``undo(result)`` takes back what a finished work made (its files) when the cancel comes after the work's last
    checkpoint: called once, by whichever of the thread and :meth:`cancel` comes second."""

    def __init__(self, work, title, undo=None):
        self.title, self.token, self.undo = title, cancel.Token(), undo
        self.result = self.error = None
        self.started = time.perf_counter()
        self._lock, self._finished = threading.Lock(), False
        self._thread = threading.Thread(target=self._run, args=(work,), name=f"Voxel Optics: {title}", daemon=True)
        self._thread.start()

    def _run(self, work):
        result = None
        with cancel.scope(self.token):
            try:
                result = work()
            except BaseException as error:  # (Cancelled included) handed to the main thread, which reports it
                self.error = error
        with self._lock:
            self.result, self._finished = result, True
            if self.token.cancelled:
                self._take_back()

    def cancel(self):
        with self._lock:
            self.token.cancel()
            if self._finished:
                self._take_back()

    def _take_back(self):
        if self.result is not None and self.undo is not None:
            self.undo(self.result)
        self.result = None

    @property
    def done(self):
        return not self._thread.is_alive()

    def wait(self, seconds):
        """Wait up to ``seconds`` for the thread to end; True if it did."""
        self._thread.join(seconds)
        return self.done

    def status(self):
        """The status bar's line: what is being done, how far, how long, and how to stop it."""
        what = self.token.what or self.title
        seconds = time.perf_counter() - self.started
        return f"{self.title}: {what} — {self.token.fraction:.0%}, {seconds:.0f} s (Esc to cancel)"
