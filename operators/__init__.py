"""Operators: one module per user action, registered together."""
from . import classify, cutting_plane, import_volume, presentation, render, sample, set_mode

_MODULES = (import_volume, sample, set_mode, cutting_plane, classify, presentation, render)


def register():
    for module in _MODULES:
        module.register()


def unregister():
    for module in reversed(_MODULES):
        module.unregister()
