"""What the operators on a Voxel Optics volume share."""

import functools

from ..adapter.volume_object import active_volume


class OnVolume:
    """Mixin: an undoable operator that runs only with a Voxel Optics volume active."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return active_volume(context) is not None


def refusing(*errors):
    """Decorator of ``Operator.execute``: one of ``errors`` (what bad input raises) becomes the operator's ERROR
    report and ``{'CANCELLED'}``; anything else is a bug and propagates."""

    def wrap(execute):
        @functools.wraps(execute)
        def run(self, context):
            try:
                return execute(self, context)
            except errors as error:
                self.report({"ERROR"}, str(error))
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
