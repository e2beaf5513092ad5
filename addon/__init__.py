"""The Blender shell: property groups, preferences and panels, registered in that order."""
from . import panels, preferences, properties

_PARTS = (properties, preferences, panels)


def register():
    for part in _PARTS:
        part.register()


def unregister():
    for part in reversed(_PARTS):
        part.unregister()
