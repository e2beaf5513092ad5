"""Built-in transfer-function presets, named colour maps and the default TF for a modality.

Every preset is a template over a *reference window*: CT presets over Hounsfield units
(−1024 … 3071 HU), MRI and microscopy presets over [0, 1] (meant for a percentile window of
the data, see :func:`~.transfer.percentile_window`), potential presets over [−1, 1] (a
window symmetric about 0). ``preset(name, value_range)`` maps the reference window affinely
onto ``value_range``; without ``value_range`` the template's own window is used.

Template colours are written as the sRGB display values of the classic pictures they come
from and decoded to linear RGB (:func:`~.transfer.srgb_to_linear`); opacities are per voxel
(``unit_distance_voxels`` = 1).

Named colour maps (viridis, magma, inferno, plasma, gray, hot, and any other name the
`cmap` package knows) come from the pure-Python `cmap` package (BSD-3-Clause; its tables
for the matplotlib maps are matplotlib's own 256-entry lists), imported only when needed.
"""

import numpy as np

from .transfer import TransferFunction, _subsample, percentile_window, srgb_to_linear, window_opacity_points

HU_WINDOW = (-1024.0, 3071.0)
UNIT_WINDOW = (0.0, 1.0)
SIGNED_WINDOW = (-1.0, 1.0)

SKIN = (240 / 255, 184 / 255, 160 / 255)
IVORY = (1.0, 1.0, 240 / 255)

# name: (reference window, units, description, colour points (value, sRGB r, g, b), opacity points (value, α))
_TEMPLATES = {
    "ct_bone": (
        HU_WINDOW,
        "HU",
        "CT: bone only (trabecular from 150 HU, cortical opaque), soft tissue clear",
        [(-1024, 0, 0, 0), (150, 0.55, 0.25, 0.15), (300, 0.90, 0.82, 0.56), (1000, 1, 0.98, 0.92), (3071, 1, 1, 1)],
        [(-1024, 0), (150, 0), (300, 0.35), (700, 0.8), (3071, 0.8)],
    ),
    "ct_skin_bone": (
        HU_WINDOW,
        "HU",
        "CT: translucent skin shell (the air/tissue boundary) over ivory bone, as in the classic head CT",
        [(-1024, 0, 0, 0), (-600, *SKIN), (100, *SKIN), (300, *IVORY), (3071, *IVORY)],
        [(-1024, 0), (-700, 0), (-500, 0.5), (-300, 0.5), (-150, 0), (200, 0), (500, 0.8), (3071, 0.8)],
    ),
    "ct_soft_tissue": (
        HU_WINDOW,
        "HU",
        "CT: fat (yellow) and muscle/organs (red) faint, bone brighter",
        [
            (-1024, 0, 0, 0),
            (-200, 0, 0, 0),
            (-100, 0.9, 0.8, 0.5),
            (40, 0.8, 0.3, 0.25),
            (300, 1, 0.95, 0.9),
            (3071, 1, 1, 1),
        ],
        [(-1024, 0), (-200, 0), (-80, 0.03), (60, 0.08), (300, 0.2), (1000, 0.5), (3071, 0.5)],
    ),
    "ct_lung": (
        HU_WINDOW,
        "HU",
        "CT: lung vessels and airway walls (the −800…−300 HU band); chest wall clear",
        [(-1024, 0, 0, 0), (-800, 0.8, 0.4, 0.4), (-400, 1, 0.75, 0.7), (3071, 1, 0.75, 0.7)],
        [(-1024, 0), (-800, 0), (-600, 0.25), (-400, 0.25), (-300, 0), (3071, 0)],
    ),
    "ct_vessels": (
        HU_WINDOW,
        "HU",
        "CT angiography: contrast-filled vessels (150–400 HU) red, bone white",
        [(-1024, 0, 0, 0), (100, 0.5, 0.05, 0.05), (250, 0.9, 0.15, 0.1), (600, 1, 0.9, 0.85), (3071, 1, 1, 1)],
        [(-1024, 0), (100, 0), (200, 0.5), (400, 0.7), (3071, 0.7)],
    ),
    "xray": (
        HU_WINDOW,
        "HU",
        "Radiograph-like: grey ramp, opacity linear in attenuation (air clear)",
        [(-1024, 0, 0, 0), (3071, 1, 1, 1)],
        [(-1024, 0), (3071, 0.04)],
    ),
    "mri_t1_head": (
        UNIT_WINDOW,
        "",
        "T1 MRI head: scalp and fat skin-coloured, background clear (percentile window)",
        [(0, 0, 0, 0), (0.2, 0.6, 0.35, 0.25), (0.5, 0.9, 0.7, 0.55), (1, 1, 0.95, 0.9)],
        [(0, 0), (0.12, 0), (0.25, 0.3), (1, 0.6)],
    ),
    "mri_brain": (
        UNIT_WINDOW,
        "",
        "T1 MRI brain: white matter (0.55–0.7 of the window) opaque, CSF and the brightest fat clear",
        [(0, 0, 0, 0), (0.3, 0.5, 0.3, 0.3), (0.55, 0.85, 0.6, 0.55), (0.75, 1, 0.9, 0.85), (1, 1, 1, 1)],
        [(0, 0), (0.35, 0), (0.5, 0.02), (0.58, 0.25), (0.68, 0.25), (0.78, 0), (1, 0)],
    ),
    "microscopy_green": (
        UNIT_WINDOW,
        "",
        "Fluorescence: black → green, opacity ramp (percentile window)",
        [(0, 0, 0, 0), (1, 0, 1, 0)],
        [(0, 0), (1, 0.5)],
    ),
    "microscopy_magenta": (
        UNIT_WINDOW,
        "",
        "Fluorescence: black → magenta, opacity ramp (percentile window)",
        [(0, 0, 0, 0), (1, 1, 0, 1)],
        [(0, 0), (1, 0.5)],
    ),
    "grey_ramp": (
        UNIT_WINDOW,
        "",
        "Grey ramp with a linear opacity ramp (percentile window)",
        [(0, 0, 0, 0), (1, 1, 1, 1)],
        [(0, 0), (1, 0.5)],
    ),
    "potential_diverging": (
        SIGNED_WINDOW,
        "kT/e",
        "Signed field: blue (negative) – white (0, clear) – red (positive); Moreland's cool-to-warm end colours",
        [(-1, 0.23, 0.30, 0.75), (0, 0.865, 0.865, 0.865), (1, 0.71, 0.016, 0.15)],
        [(-1, 0.3), (0, 0), (1, 0.3)],
    ),
    "potential_shells": (
        SIGNED_WINDOW,
        "kT/e",
        "Signed field: thin shells at −k (blue) and +k (red); window (−k, k)",
        [(-1, 0.2, 0.3, 1), (-0.5, 0.2, 0.3, 1), (0.5, 1, 0.2, 0.15), (1, 1, 0.2, 0.15)],
        [(-1.15, 0), (-1, 0.6), (-0.85, 0), (0.85, 0), (1, 0.6), (1.15, 0)],
    ),
}

PRESETS = tuple(_TEMPLATES)
"""Names accepted by :func:`preset`."""

NAMED_COLORMAPS = ("viridis", "magma", "inferno", "plasma", "gray", "hot")
"""The colour maps the UI offers; :func:`named_colormap` accepts any name `cmap` knows."""

COLORMAP_SAMPLES = 256
"""Control points of a :func:`named_colormap` TF (the matplotlib tables have 256 entries)."""


def preset(name, value_range=None):
    """The preset TF ``name`` (one of :data:`PRESETS`), its reference window mapped onto ``value_range``.

    CT presets are in HU (reference window −1024 … 3071); MRI, microscopy and "grey_ramp"
    over [0, 1] (pass a percentile window); potential presets over [−1, 1] (pass (−k, k):
    "potential_shells" then puts its shells at exactly −k and +k).
    """
    if name not in _TEMPLATES:
        raise ValueError(f"unknown preset {name!r}; presets are {', '.join(PRESETS)}")
    window, units, description, colors, opacities = _TEMPLATES[name]
    colors = np.array(colors, dtype=np.float64)
    colors[:, 1:] = srgb_to_linear(colors[:, 1:])
    tf = TransferFunction(
        name, colors, opacities, units=units, metadata={"source": "voxel_optics preset", "description": description}
    )
    return tf if value_range is None else tf.remapped(window, value_range)


def named_colormap(name, value_range, opacity=((0.0, 0.0), (1.0, 1.0))):
    """A TF with the colour map ``name`` over ``value_range`` (lo, hi) and the given opacity.

    The map is sampled at :data:`COLORMAP_SAMPLES` evenly spaced points (for viridis, magma,
    inferno and plasma exactly matplotlib's table) and decoded from sRGB to linear RGB.
    ``opacity``: a constant α or (t, α) pairs over the window, see
    :func:`~.transfer.window_opacity_points` (default: a 0 → 1 ramp, as ParaView).
    Needs the `cmap` package (bundled with the extension as a wheel).
    """
    try:
        import cmap
    except ImportError as exc:
        raise ImportError(
            f"named_colormap({name!r}) needs the 'cmap' package (pip install cmap==0.8.0); "
            "the Voxel Optics extension bundles it as a wheel"
        ) from exc
    try:
        colormap = cmap.Colormap(name)
    except ValueError as exc:
        raise ValueError(f"unknown colour map {name!r}: {exc}") from exc
    srgb = np.asarray(colormap.lut(COLORMAP_SAMPLES), dtype=np.float64)[:, :3]
    lo, hi = float(value_range[0]), float(value_range[1])
    colors = np.column_stack([np.linspace(lo, hi, len(srgb)), srgb_to_linear(np.clip(srgb, 0, 1))])
    return TransferFunction(
        name, colors, window_opacity_points(opacity, (lo, hi)), metadata={"source": f"cmap {colormap.name}"}
    )


DENSITY_SIGMAS = 1.5
"""A density map's automatic window starts this many standard deviations above its mean (the display level
programs start a map at: solvent and noise below it stay clear)."""


def otsu_threshold(data, bins=256):
    """The value that best splits the finite values of ``data`` in two (Otsu 1979: the largest between-class
    variance over a ``bins``-bin histogram of a strided sample); None for constant data."""
    sample = np.asarray(_subsample(data), dtype=np.float64).ravel()
    sample = sample[np.isfinite(sample)]
    if sample.size == 0 or sample.min() == sample.max():
        return None
    counts, edges = np.histogram(sample, bins)
    centres = 0.5 * (edges[:-1] + edges[1:])
    below = np.cumsum(counts)[:-1].astype(np.float64)
    above = sample.size - below
    first = np.cumsum(counts * centres)[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = below * above * (first / below - (first[-1] + counts[-1] * centres[-1] - first) / above) ** 2
    spread[(below == 0) | (above == 0)] = -1.0
    return float(edges[int(np.argmax(spread)) + 1])


def _label_range(data, most=256):
    """(background, largest label) when ``data`` looks like a label map — whole numbers, at most ``most`` distinct
    values, the least of them the commonest (the background) — else None."""
    sample = np.asarray(_subsample(data)).ravel()
    if sample.size == 0 or (sample.dtype.kind == "f" and not np.all(np.isfinite(sample))):
        return None
    if sample.dtype.kind == "f" and not np.array_equal(sample, np.round(sample)):
        return None
    values, counts = np.unique(sample, return_counts=True)
    if len(values) < 2 or len(values) > most or int(np.argmax(counts)) != 0:
        return None
    return float(values[0]), float(values[-1])


def _clear_fraction(tf):
    """The fraction of ``tf``'s window, from its low end, over which its opacity is zero (0 when none)."""
    points = np.asarray(tf.opacity_points, dtype=np.float64)
    lo, hi = tf.value_range
    clear = points[0, 0]
    for x, alpha in points:
        if alpha > 0:
            break
        clear = x
    return float((clear - lo) / (hi - lo)) if hi > lo else 0.0


def _ruled(tf, rule):
    """``tf`` with the rule that chose it, in words with its numbers (the UI and the reports show it)."""
    tf.metadata["rule"] = rule
    return tf


def _g(value):
    return f"{value:.4g}"


def default_for(modality, data_range, data=None):
    """A sensible first TF for a volume of ``modality`` whose values span ``data_range`` (lo, hi); its
    ``metadata["rule"]`` says in words, with the numbers, how it was chosen.

    CT          "ct_skin_bone" when the data reach air (lo < −500 HU), else "ct_bone".
    MR          "mri_t1_head" over the percentile window of ``data`` (or over data_range), moved up where needed so
                that its clear range reaches Otsu's threshold (the background).
    MICROSCOPY  "microscopy_green" from the background (Otsu's threshold, or the 1st percentile if higher: what
                lies below is clear) to the 99.5th percentile; a label map (whole numbers, ≤ 256 of them, the
                least the commonest) from its background (clear) to its largest label.
    DENSITY     "grey_ramp" from mean + DENSITY_SIGMAS·σ (solvent and noise clear) to the 99.5th percentile.
    POTENTIAL   "potential_diverging" over (−m, m), m = the larger |v| of the 0.5/99.5
                percentile window (of data_range without data), so that 0 is white.
    otherwise   "grey_ramp" over the percentile window.
    """
    modality = (modality or "").upper()
    lo, hi = float(data_range[0]), float(data_range[1])
    source = "the 1st–99.5th percentiles" if data is not None else "the value range"

    def window(lo_pct=1.0, hi_pct=99.5):
        return percentile_window(data, lo_pct, hi_pct) if data is not None else (lo, hi if hi > lo else lo + 1.0)

    if modality == "CT":
        name = "ct_skin_bone" if lo < -500 else "ct_bone"
        reach = "reach air (below −500 HU): skin and bone" if lo < -500 else "do not reach air: bone"
        return _ruled(preset(name), f"CT in HU; the data {reach}")
    if modality in ("MR", "MRI"):
        lo_w, hi_w = window()
        rule = f"MR: {source} {_g(lo_w)} … {_g(hi_w)}"
        background = otsu_threshold(data) if data is not None else None
        if background is not None:
            clear = _clear_fraction(preset("mri_t1_head"))  # of its window, wherever it is mapped
            if lo_w + clear * (hi_w - lo_w) < background < hi_w and clear < 1.0:
                lo_w = (background - clear * hi_w) / (1.0 - clear)  # the clear range now ends at the background
                rule += f", moved to {_g(lo_w)} … {_g(hi_w)} so that the background (Otsu's threshold"
                rule += f" {_g(background)}) is clear"
            else:
                rule += f"; the background (Otsu's threshold {_g(background)}) is already clear"
        return _ruled(preset("mri_t1_head", (lo_w, hi_w)), rule)
    if modality == "MICROSCOPY":
        lo_w, hi_w = window()
        labels = _label_range(data) if data is not None else None
        if labels is not None:  # a label map: the ramp is clear at its background and every label shows
            return _ruled(
                preset("microscopy_green", labels),
                f"microscopy label map: clear at its background {_g(labels[0])}, up to its largest label "
                f"{_g(labels[1])}",
            )
        background = otsu_threshold(data) if data is not None else None
        rule = f"microscopy: {source} {_g(lo_w)} … {_g(hi_w)}"
        if background is not None and lo_w < background < hi_w:
            lo_w = background
            rule = f"microscopy: from the background (Otsu's threshold {_g(background)}) to the 99.5th percentile"
            rule += f" {_g(hi_w)}"
        return _ruled(preset("microscopy_green", (lo_w, hi_w)), rule)
    if modality == "DENSITY" and data is not None:
        sample = np.asarray(_subsample(data), dtype=np.float64).ravel()
        sample = sample[np.isfinite(sample)]
        lo_w, hi_w = window(1.0, 99.5)
        level = float(sample.mean() + DENSITY_SIGMAS * sample.std()) if sample.size else lo_w
        if level < hi_w:
            rule = f"density map: from mean + {DENSITY_SIGMAS:g}σ = {_g(level)} (solvent and noise clear) to the"
            return _ruled(preset("grey_ramp", (level, hi_w)), rule + f" 99.5th percentile {_g(hi_w)}")
        return _ruled(preset("grey_ramp", (lo_w, hi_w)), f"density map: {source} {_g(lo_w)} … {_g(hi_w)}")
    if modality == "POTENTIAL":
        m = max(abs(v) for v in window(0.5, 99.5)) or 1.0
        return _ruled(
            preset("potential_diverging", (-m, m)),
            f"potential: symmetric about 0, ±{_g(m)} (the larger end of the 0.5–99.5th percentiles)",
        )
    lo_w, hi_w = window()
    return _ruled(
        preset("grey_ramp", (lo_w, hi_w)), f"{modality.lower() or 'no modality'}: {source} {_g(lo_w)} … {_g(hi_w)}"
    )
