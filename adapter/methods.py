"""The method a volume renders by (core.modes.METHODS), checked against the volume: one rule for set_mode, a render
spec's scene and the engine's render (which reads the settings as they are then)."""

from ..core import modes as registry
from ..nodes.modes import ModeError
from . import channels as channel_rows
from . import labelled
from . import labels as label_rows
from . import transfer2d as two_d


def check_method(obj, mode, engine, classification, method):
    """A ModeError when ``engine`` does not render ``mode`` by ``method`` (core.modes.check_method), or when the
    method is shear-warp or splatting and the volume or the classification asks for what only ray casting does."""
    try:
        registry.check_method(engine, mode, method)
        registry.check_method_classification(engine, method, classification)
    except ValueError as error:
        raise ModeError(str(error)) from None
    chosen = registry.method(registry.method_used(engine, method))
    if not chosen.one_intensity:
        return
    kind = (
        "a multichannel volume"
        if channel_rows.is_multichannel(obj)
        else "a label map"
        if label_rows.is_label_map(obj)
        else "a 2D transfer function"
        if two_d.is_2d(obj)
        else "label colours"
        if labelled.colouring(obj) is not None
        else None
    )
    if kind is not None:
        raise ModeError(
            f"{chosen.label} renders one intensity with a 1D transfer function, not {kind}: use Ray Casting"
        )
