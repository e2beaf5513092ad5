"""Multichannel volumes: several scalar fields on one grid (a microscope's fluorescence channels), each with its
own transfer function, drawn as one volume.

Blending the channels (``blend``):

- ``ADDITIVE`` — the physically additive model: at each point the channels' extinctions add, σ = Σ σ_c(v_c), and
  so do their emissions, ε = Σ σ_c(v_c)·c_c(v_c); one ray march composites the sum (in a segment of constant
  σ and ε the colour is the σ-weighted mean colour ε/σ, the opacity 1 − e^(−σΔ)). X-ray and emission-only add
  the channels' optical depths and emissions. MIP, MinIP and the average project each channel on its own and
  add the transfer functions' colours of the projected values (Fiji's *composite* display).
- ``INDEPENDENT`` — each channel rendered as if alone, the images added (premultiplied colours, the
  opacities combined as 1 − Π(1 − α_c)): no channel hides another. The same as ADDITIVE for every mode but
  the ones that absorb their own emission (emission–absorption, shadows).

:class:`Channels` holds the transfer functions and which channels are shown; :meth:`Channels.extinction` and
:meth:`Channels.color` evaluate the additive model on values shaped (…, C), so that the reference renderer's
classifier takes it where it takes a transfer function (core.reference.render_channels).
"""

from dataclasses import dataclass, field

import numpy as np

from .transfer import TransferFunction

BLENDS = ("ADDITIVE", "INDEPENDENT")

CHANNEL_COLORS = {
    "GREEN": (0.0, 1.0, 0.0),
    "MAGENTA": (1.0, 0.0, 1.0),
    "CYAN": (0.0, 1.0, 1.0),
    "YELLOW": (1.0, 1.0, 0.0),
    "RED": (1.0, 0.0, 0.0),
    "BLUE": (0.0, 0.0, 1.0),
    "GRAY": (1.0, 1.0, 1.0),
}
"""Fiji's channel colour maps (a ramp from black to the colour over the channel's window), linear RGB."""

DEFAULT_COLORS = ("GREEN", "MAGENTA", "CYAN", "YELLOW", "RED", "BLUE", "GRAY")
"""The colour map of channel 1, 2, … (green and magenta first: told apart by every kind of colour vision)."""

MAX_CHANNELS = 8
"""Channels one volume holds at most (every renderer samples each at each step: 8 is a microscope's most)."""

MODES = ("EMISSION_ABSORPTION", "EMISSION", "XRAY", "MIP", "MINIP", "AVERAGE")
"""The modes a multichannel volume renders in (shading needs one field's gradient: which one is the user's
choice, so SHADED, SHADOWS, LIT and ISOSURFACE ask for one channel's volume)."""

PROJECTIONS = ("MIP", "MINIP", "AVERAGE")


def grid_name(c):
    """The grid of channel ``c`` in a multichannel volume's .vdb: channel 0 is the value grid (``density``, which
    every part that reads one field reads), the others ``channel_1``, ``channel_2``, …"""
    return "density" if c == 0 else f"channel_{c}"


def default_color(index):
    """The colour map name of channel ``index`` (0-based)."""
    return DEFAULT_COLORS[index % len(DEFAULT_COLORS)]


def channel_tf(color, window, opacity=0.5, name=None):
    """A channel's transfer function: colour from black at window[0] to ``color`` (a CHANNEL_COLORS name or an RGB
    triple) at window[1], opacity from 0 to ``opacity`` over the same window (so dim voxels neither glow nor
    absorb)."""
    if isinstance(color, str) and color not in CHANNEL_COLORS:
        raise ValueError(f"unknown channel colour {color!r}: expected one of {tuple(CHANNEL_COLORS)}")
    rgb = CHANNEL_COLORS[color] if isinstance(color, str) else tuple(float(c) for c in color)
    lo, hi = float(window[0]), float(window[1])
    if not hi > lo:
        raise ValueError(f"a channel's window needs high > low, found ({lo}, {hi})")
    return TransferFunction(
        name or f"channel_{color.lower() if isinstance(color, str) else 'custom'}",
        [(lo, 0.0, 0.0, 0.0), (hi, *rgb)],
        [(lo, 0.0), (hi, float(opacity))],
        metadata={"channel_color": color if isinstance(color, str) else list(rgb)},
    )


@dataclass
class Channels:
    """The transfer functions of a volume's channels, which are shown, and how they blend.

    tfs      one core.transfer.TransferFunction per channel (the data's last axis, in order).
    visible  one bool per channel (hidden ones add nothing).
    blend    one of BLENDS.
    names    the channels' names (from the file, else "channel 1", …).
    """

    tfs: list
    visible: list = None
    blend: str = "ADDITIVE"
    names: list = field(default_factory=list)

    def __post_init__(self):
        self.tfs = list(self.tfs)
        if not 1 <= len(self.tfs) <= MAX_CHANNELS:
            raise ValueError(f"a multichannel volume has 1…{MAX_CHANNELS} channels, found {len(self.tfs)}")
        self.visible = [True] * len(self.tfs) if self.visible is None else [bool(v) for v in self.visible]
        if len(self.visible) != len(self.tfs):
            raise ValueError(f"{len(self.tfs)} transfer functions but {len(self.visible)} visibility flags")
        if self.blend not in BLENDS:
            raise ValueError(f"unknown channel blend {self.blend!r}: expected one of {BLENDS}")
        self.names = list(self.names) or [f"channel {c + 1}" for c in range(len(self.tfs))]

    @property
    def count(self):
        return len(self.tfs)

    @property
    def shown(self):
        """Indices of the visible channels."""
        return [c for c, v in enumerate(self.visible) if v]

    @property
    def value_range(self):
        """(lo, hi) over every channel's transfer function."""
        ranges = np.array([tf.value_range for tf in self.tfs])
        return float(ranges[:, 0].min()), float(ranges[:, 1].max())

    # -- the additive model on values (…, C)

    def extinctions(self, values, voxel_size):
        """σ_c of each channel (…, C): 0 for hidden channels."""
        values = np.asarray(values, dtype=np.float64)
        sigma = np.zeros(values.shape)
        for c in self.shown:
            sigma[..., c] = self.tfs[c].extinction(values[..., c], voxel_size)
        return sigma

    def extinction(self, values, voxel_size):
        """σ = Σ σ_c(v_c), per scene unit."""
        return self.extinctions(values, voxel_size).sum(axis=-1)

    def color(self, values, voxel_size=1.0):
        """ε/σ: the σ-weighted mean of the channels' colours (…, 3); where no channel absorbs, the plain mean of
        the visible channels' colours (a segment of no extinction emits nothing, whatever its colour)."""
        values = np.asarray(values, dtype=np.float64)
        sigma = self.extinctions(values, voxel_size)
        total = sigma.sum(axis=-1)
        emitted = np.zeros(values.shape[:-1] + (3,))
        plain = np.zeros(values.shape[:-1] + (3,))
        for c in self.shown:
            color = self.tfs[c].color(values[..., c])
            emitted += sigma[..., c, None] * color
            plain += color / max(len(self.shown), 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total[..., None] > 0.0, emitted / np.where(total > 0.0, total, 1.0)[..., None], plain)

    def projected_color(self, values):
        """MIP/MinIP/average: Σ_c c_c(v_c) of each channel's projected value (…, 3)."""
        values = np.asarray(values, dtype=np.float64)
        total = np.zeros(values.shape[:-1] + (3,))
        for c in self.shown:
            total += self.tfs[c].color(values[..., c])
        return total

    # -- storing

    def to_dict(self):
        return {
            "tfs": [tf.to_dict() for tf in self.tfs],
            "visible": list(self.visible),
            "blend": self.blend,
            "names": list(self.names),
        }

    @classmethod
    def from_dict(cls, d):
        return cls(
            [TransferFunction.from_dict(t) for t in d["tfs"]],
            d.get("visible"),
            d.get("blend", "ADDITIVE"),
            d.get("names", []),
        )


def channel_window(values):
    """A channel's automatic window: from its background (Otsu's threshold, or the 1st percentile if higher) to
    its 99.5th percentile, the single-field microscopy rule (core.transfer_presets.default_for): a fluorescence
    channel's dim background is clear and dark, its signal spans the ramp."""
    from .transfer import percentile_window
    from .transfer_presets import otsu_threshold

    lo, hi = percentile_window(values)
    background = otsu_threshold(values)
    if background is not None and lo < background < hi:
        lo = background
    return lo, hi


def default_channels(data, names=()):
    """Channels for ``data`` (nx, ny, nz, C): channel c coloured :func:`default_color` (c) over its own
    :func:`channel_window`."""
    tfs = [channel_tf(default_color(c), channel_window(data[..., c])) for c in range(data.shape[-1])]
    return Channels(tfs, names=list(names))


def renders_separately(mode, blend):
    """Whether ``mode`` under ``blend`` is each visible channel's own render, combined (:func:`combine`): the
    projections, and INDEPENDENT emission–absorption; else one march of the channels together."""
    return mode in PROJECTIONS or (blend == "INDEPENDENT" and mode == "EMISSION_ABSORPTION")


def combine(parts, mode, background, shape):
    """(image (H, W, 3), alpha (H, W)) of the channels' own renders ``parts`` [(image, alpha)], each over black:
    the images added; a projection is opaque where any channel's ray reached the volume and the background
    elsewhere; emission–absorption lets the background through the product of the channels' transparencies."""
    image, clear = np.zeros(tuple(shape) + (3,)), np.ones(tuple(shape))
    hit = np.zeros(tuple(shape), dtype=bool)
    for part_image, part_alpha in parts:
        image += part_image
        clear *= 1.0 - np.asarray(part_alpha, dtype=np.float64)
        hit |= np.asarray(part_alpha) > 0.0
    background = np.asarray(background, dtype=np.float64).reshape(3)
    if mode in PROJECTIONS:
        image[~hit] = background
        return image, hit.astype(np.float64)
    return image + clear[..., None] * background, 1.0 - clear


def check_mode(mode, blend="ADDITIVE"):
    """A ValueError naming what works, for a mode a multichannel volume does not render in."""
    if mode not in MODES:
        raise ValueError(
            f"a multichannel volume renders in {', '.join(MODES)}; found {mode!r} (shading needs one field: "
            "render one channel, or pick one of these)"
        )
    if blend not in BLENDS:
        raise ValueError(f"unknown channel blend {blend!r}: expected one of {BLENDS}")
