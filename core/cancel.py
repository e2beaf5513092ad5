"""Stopping long work: a token whoever started the work may cancel, and checkpoints the work passes.

Long work — reading a file, downsampling it, writing its grids, building prepared and level-of-detail grids,
rendering — calls :func:`checkpoint` between its steps. That records its progress (for a progress bar) and raises
:class:`Cancelled` once the token in force (:func:`scope`) was cancelled: from the UI (Esc), another thread, a
signal handler or a time limit. Work that writes files writes them whole or not at all (a temporary file moved
into place last), so cancelled work leaves nothing behind.

The token travels in a context variable, so the work needs no parameter for it, and it reaches an operator a
script calls in the same thread::

    token = cancel.Token()
    threading.Timer(30.0, token.cancel).start()      # or a signal handler, or another thread
    with cancel.scope(token):
        bpy.ops.voxel_optics.import_volume(filepath=path)    # {'CANCELLED'} after at most 30 s

:func:`cancel_all` cancels every live token (the batch command's SIGINT/SIGTERM handlers call it).

``Cancelled`` is a BaseException, as KeyboardInterrupt is: the ``except Exception`` that turns a parser's error
into "cannot read this file" must not turn a cancel into one.
"""

import contextlib
import contextvars
import threading
import weakref

_LIVE = weakref.WeakSet()
_CURRENT = contextvars.ContextVar("voxel_optics_cancel_token", default=None)


class Cancelled(BaseException):
    """The work was told to stop (Esc, Token.cancel, cancel_all); nothing it would have made was kept."""


class Token:
    """A cancel flag shared by the work and whoever may stop it, with the work's progress (0…1, and what it does)."""

    def __init__(self):
        self._event = threading.Event()
        self.fraction, self.what = 0.0, ""
        _LIVE.add(self)

    def cancel(self):
        self._event.set()

    @property
    def cancelled(self):
        return self._event.is_set()

    def check(self):
        """Raise Cancelled if the work was told to stop."""
        if self._event.is_set():
            raise Cancelled(f"cancelled{' while ' + self.what if self.what else ''}")

    def record(self, fraction=None, what=None):
        """Record progress: ``fraction`` of the whole is done, ``what`` is being done."""
        if fraction is not None:
            self.fraction = min(1.0, max(0.0, float(fraction)))
        if what is not None:
            self.what = what

    def step(self, fraction=None, what=None):
        """:meth:`record`, then :meth:`check`."""
        self.record(fraction, what)
        self.check()


class _Part:
    """The part of a token's work from ``start`` to ``stop`` of the whole: its fractions are the part's."""

    def __init__(self, whole, start, stop):
        self.whole, self.start, self.stop = whole, start, stop

    @property
    def cancelled(self):
        return self.whole.cancelled

    def record(self, fraction=None, what=None):
        whole = None if fraction is None else self.start + (self.stop - self.start) * float(fraction)
        self.whole.record(whole, what)

    def check(self):
        self.whole.check()

    def step(self, fraction=None, what=None):
        self.record(fraction, what)
        self.check()


@contextlib.contextmanager
def scope(token):
    """Make ``token`` the one the work in this block checks (None: nothing cancels it)."""
    reset = _CURRENT.set(token)
    try:
        yield token
    finally:
        _CURRENT.reset(reset)


@contextlib.contextmanager
def phase(start, stop, what=None):
    """The block is the part of the work in force from ``start`` to ``stop`` (fractions of it): its checkpoints'
    fractions are the part's own. A checkpoint on entry (``what``); on exit the progress is recorded, not checked
    (what the block made is the caller's to keep or undo: a cancel there would skip its bookkeeping)."""
    token = _CURRENT.get()
    if token is None:
        yield
        return
    part = _Part(token, start, stop)
    with scope(part):
        checkpoint(0.0, what)
        yield
        part.record(1.0)


def checkpoint(fraction=None, what=None):
    """Record progress with the token in force and raise Cancelled if it was cancelled (nothing without one)."""
    token = _CURRENT.get()
    if token is not None:
        token.step(fraction, what)


def cancelled():
    """True when the token in force was cancelled (for work that stops by itself, e.g. a render between bands)."""
    token = _CURRENT.get()
    return token is not None and token.cancelled


def cancel_all():
    """Cancel every live token (safe from a signal handler or another thread)."""
    for token in list(_LIVE):
        token.cancel()
