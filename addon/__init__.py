"""The Blender shell: property groups, preferences, panels and the batch command, registered in that order."""
from . import cli, panels, preferences, properties

_PARTS = (properties, preferences, panels, cli)


def register():
    for part in _PARTS:
        part.register()


def unregister():
    for part in reversed(_PARTS):
        part.unregister()
