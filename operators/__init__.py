"""Operators: one module per user action, registered together."""

from ..registration import parts_factory
from . import (
    boundaries,
    channels,
    classify,
    cutting_plane,
    grid_files,
    import_volume,
    labelled,
    labels,
    presentation,
    pyramid_level,
    render,
    sample,
    set_mode,
)

register, unregister = parts_factory(
    (
        import_volume,
        sample,
        set_mode,
        cutting_plane,
        classify,
        boundaries,
        labels,
        labelled,
        channels,
        presentation,
        render,
        grid_files,
        pyramid_level,
    )
)
