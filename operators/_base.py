"""What the operators on a Voxel Optics volume share."""

import functools

import bpy

from ..adapter.jobs import BackgroundWork
from ..adapter.volume_object import active_volume
from ..core import cancel


class OnVolume:
    """Mixin: an undoable operator that runs only with a Voxel Optics volume active."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return active_volume(context) is not None


def refusing(*errors):
    """Decorator of ``Operator.execute`` (or ``finish``): one of ``errors`` (what bad input raises) becomes the
    operator's ERROR report and ``{'CANCELLED'}``, a cancel (core.cancel) a WARNING and ``{'CANCELLED'}``; anything
    else is a bug and propagates."""

    def wrap(execute):
        @functools.wraps(execute)
        def run(self, context, *more):
            try:
                return execute(self, context, *more)
            except errors as error:
                self.report({"ERROR"}, str(error))
                return {"CANCELLED"}
            except cancel.Cancelled as stopped:  # a script's cancel token, the batch command's SIGTERM
                self.report({"WARNING"}, f"{self.bl_label}: {stopped}")
                return {"CANCELLED"}

        return run

    return wrap


def unset_from(operator, owner, names):
    """Each property in ``names`` the caller did not set takes ``owner``'s value of the same name: called without
    arguments (a panel's button), an operator applies what the panel shows; a script changes only what it names."""
    for name in names:
        if not operator.properties.is_property_set(name):
            setattr(operator, name, getattr(owner, name))


def finished(operator, message):
    """Report ``message`` as INFO and return {'FINISHED'}: how an operator ends when it did its work."""
    operator.report({"INFO"}, message)
    return {"FINISHED"}


class InBackground:
    """Mixin of an operator whose long, bpy-free part runs in a worker thread (adapter.jobs) when a person started
    it in the window: ``start_in_background(context, work, title, undo)`` returns {'RUNNING_MODAL'}; when ``work()`` is
    done, ``finish(context, result)`` runs in the main thread and returns the operator's result. Meanwhile the
    status bar and the progress cursor show how far it is; Esc cancels (the operator ends at once, nothing
    changed, and says so). An error of the work in ``background_errors`` becomes the operator's ERROR report."""

    background_errors = ()

    def start_in_background(self, context, work, title, undo=None):
        self._work = BackgroundWork(work, title, undo)
        window_manager = context.window_manager
        self._timer = window_manager.event_timer_add(0.1, window=context.window)
        window_manager.modal_handler_add(self)
        window_manager.progress_begin(0, 1000)
        context.workspace.status_text_set(self._work.status())
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        work = self._work
        if event.type == "ESC" and event.value == "PRESS":
            work.cancel()
            self._end(context)
            self.report({"WARNING"}, f"{work.title} cancelled: nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}  # the window stays live: views can be turned while the work runs
        if not work.done:
            context.window_manager.progress_update(int(1000 * work.token.fraction))
            context.workspace.status_text_set(work.status())
            return {"RUNNING_MODAL"}
        self._end(context)
        if isinstance(work.error, cancel.Cancelled):
            self.report({"WARNING"}, f"{work.title} cancelled: nothing was changed")
            return {"CANCELLED"}
        if isinstance(work.error, self.background_errors):
            self.report({"ERROR"}, str(work.error))
            return {"CANCELLED"}
        if work.error is not None:
            raise work.error
        return self.finish(context, work.result)

    def _end(self, context):
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.progress_end()
        context.workspace.status_text_set(None)

    def in_window(self, context):
        """True where the work may run in the background: a window, not `blender --background`."""
        return not bpy.app.background and context.window is not None
