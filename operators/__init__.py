"""Operators: one module per user action, registered together."""
from . import cutting_plane, import_volume, sample, set_mode

_MODULES = (import_volume, sample, set_mode, cutting_plane)


def register():
    for module in _MODULES:
        module.register()


def unregister():
    for module in reversed(_MODULES):
        module.unregister()
