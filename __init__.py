"""Voxel Optics: direct volume rendering for Blender. register()/unregister() only."""
from . import addon, engine, operators

_PARTS = (addon, operators, engine)


def register():
    for part in _PARTS:
        part.register()


def unregister():
    for part in reversed(_PARTS):
        part.unregister()
