"""Voxel Optics: direct volume rendering for Blender. register()/unregister() only."""
from . import addon, operators

_PARTS = (addon, operators)


def register():
    for part in _PARTS:
        part.register()


def unregister():
    for part in reversed(_PARTS):
        part.unregister()
