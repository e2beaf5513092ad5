"""Transfer functions: data value → linear-RGB colour and opacity per reference length.

A :class:`TransferFunction` is two piecewise-linear curves over the data's own values (in the
data's units, e.g. Hounsfield units): colour (linear RGB in [0, 1]) and opacity α in [0, 1].
α is the opacity of a slab one *reference length* Δ0 thick; Δ0 = ``unit_distance_voxels`` ×
the volume's mean voxel spacing (VTK's "scalar opacity unit distance", default one voxel).
Renderers never composite α directly: :meth:`TransferFunction.extinction` converts it to an
extinction σ = −ln(1−α)/Δ0 per scene unit (``core.optics``), so an image is the same whatever
the step size, the voxel size or the scene scale.

Values beyond the first/last control point take the end point's colour and opacity. NaN
values are empty space: colour black, opacity 0.

Colours are *linear* RGB (what Cycles and EEVEE add up). Colour tables made for screens
(3D Slicer, ParaView, matplotlib, MRIcron) hold sRGB-encoded values; importers and presets
decode them with :func:`srgb_to_linear`, so that Blender's "Standard" view shows the colours
the source program shows.

This module also holds the helpers every TF source shares (:func:`percentile_window`,
:func:`classify_voxels`, :func:`window_opacity_points`). Presets and colour maps live in
``transfer_presets``, file importers in ``transfer_import``; both are re-exported here, so
``from .transfer import preset, load_slicer_presets`` works.
"""

import importlib
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .optics import extinction_from_opacity

DICT_FORMAT = "voxel_optics.TransferFunction/1"
"""The ``format`` key of :meth:`TransferFunction.to_dict` (bumped if the layout ever changes)."""


def _points(array, columns, what):
    """``array`` as a float64 (n, columns) array sorted (stably) by its first column."""
    points = np.array(array, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != columns:
        raise ValueError(f"{what} must be shaped (n, {columns}), found shape {points.shape}")
    if len(points) == 0:
        raise ValueError(f"{what} needs at least one control point")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{what} holds a NaN or infinite number")
    return points[np.argsort(points[:, 0], kind="stable")]


def _interp(values, xs, ys):
    """Piecewise-linear interpolation of ``ys`` over ``xs`` at ``values``, ends clamped, NaN → 0."""
    values = np.asarray(values, dtype=np.float64)
    result = np.interp(values, xs, ys)
    return np.where(np.isnan(values), 0.0, result)


@dataclass(eq=False)
class TransferFunction:
    """Piecewise-linear colour and opacity over data values.

    name                     a short name ("ct_bone", "CT-AAA", …).
    color_points             (n, 4) float64: value, r, g, b (linear RGB in [0, 1]), sorted by value.
    opacity_points           (m, 2) float64: value, α (opacity per reference length, in [0, 1]).
    unit_distance_voxels     Δ0, the reference length of α, in voxels (VTK's unit distance).
    units                    units of the values ("HU", "kT/e", "" when unknown).
    gradient_opacity_points  None, or (k, 2) float64: gradient magnitude |∇f| (value units per
                             mm, as VTK/3D Slicer give it), opacity multiplier in [0, 1].
    metadata                 JSON-serialisable facts from the source (file, shading hints, …).

    Several control points may share one value (a step); np.interp then takes the last one.
    """

    name: str
    color_points: np.ndarray
    opacity_points: np.ndarray
    unit_distance_voxels: float = 1.0
    units: str = ""
    gradient_opacity_points: Optional[np.ndarray] = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.color_points = _points(self.color_points, 4, f"{self.name}: color_points")
        self.opacity_points = _points(self.opacity_points, 2, f"{self.name}: opacity_points")
        if self.gradient_opacity_points is not None:
            self.gradient_opacity_points = _points(
                self.gradient_opacity_points, 2, f"{self.name}: gradient_opacity_points"
            )
        self.unit_distance_voxels = float(self.unit_distance_voxels)
        if not self.unit_distance_voxels > 0:
            raise ValueError(f"{self.name}: unit_distance_voxels must be > 0, found {self.unit_distance_voxels}")
        if np.any(self.color_points[:, 1:] < 0) or np.any(self.color_points[:, 1:] > 1):
            raise ValueError(f"{self.name}: colours must lie in [0, 1]")
        if np.any(self.opacity_points[:, 1] < 0) or np.any(self.opacity_points[:, 1] > 1):
            raise ValueError(f"{self.name}: opacities must lie in [0, 1]")

    # -- evaluation ---------------------------------------------------------------------------

    def color(self, values):
        """Linear-RGB colour at ``values``: float64 array shaped values.shape + (3,); NaN → black."""
        xs = self.color_points[:, 0]
        return np.stack([_interp(values, xs, self.color_points[:, c]) for c in (1, 2, 3)], axis=-1)

    def opacity(self, values):
        """Opacity α per reference length at ``values``: float64 in [0, 1], shaped like values; NaN → 0."""
        return _interp(values, self.opacity_points[:, 0], self.opacity_points[:, 1])

    def gradient_opacity(self, gradient_magnitude):
        """Opacity multiplier at gradient magnitudes |∇f| (all ones when there is no gradient curve)."""
        if self.gradient_opacity_points is None:
            return np.ones(np.shape(gradient_magnitude))
        return _interp(gradient_magnitude, self.gradient_opacity_points[:, 0], self.gradient_opacity_points[:, 1])

    def reference_length(self, voxel_size):
        """Δ0 in scene units: ``unit_distance_voxels`` × ``voxel_size`` (the volume's mean spacing, scene units)."""
        return self.unit_distance_voxels * float(voxel_size)

    def extinction(self, values, voxel_size):
        """Extinction σ per scene unit at ``values``: −ln(1−α)/Δ0 with Δ0 = :meth:`reference_length`.

        ``voxel_size`` is the volume's mean spacing in scene units. α is clamped to 1 − 1e-6.
        """
        return extinction_from_opacity(self.opacity(values), self.reference_length(voxel_size))

    # -- ranges and tables --------------------------------------------------------------------

    @property
    def value_range(self):
        """(lo, hi): the span of all colour and opacity control points."""
        xs = np.concatenate([self.color_points[:, 0], self.opacity_points[:, 0]])
        return float(xs.min()), float(xs.max())

    def lut(self, n=256, value_range=None, thickness=False):
        """Sampled table ``(lo, hi, rgba)``; rgba is float32 (n, 4), alpha = opacity α (not σ), or with
        ``thickness`` the optical thickness per reference length −ln(1 − α) = σ·Δ0 (computed in float64).

        Every renderer's table holds the thickness and interpolates it linearly between texels (the kernel,
        the OSL shader and Blender's node groups: one rule, and no ln(1 − α) in float32 at render time).

        Texel i holds the TF at the *centre* of its cell, v_i = lo + (i + 0.5)·(hi − lo)/n, so a
        texture read at u = (v − lo)/(hi − lo) with linear filtering and clamp-to-edge (Blender's
        Image Texture with "Linear" and "Extend") reproduces the TF up to the sampling error.
        ``value_range`` defaults to :attr:`value_range`.
        """
        lo, hi = self.value_range if value_range is None else (float(value_range[0]), float(value_range[1]))
        if not hi >= lo:
            raise ValueError(f"{self.name}: lut value_range must have hi >= lo, found ({lo}, {hi})")
        values = lo + (np.arange(n) + 0.5) / n * (hi - lo)
        rgba = np.empty((n, 4), dtype=np.float32)
        rgba[:, :3] = self.color(values)
        rgba[:, 3] = extinction_from_opacity(self.opacity(values), 1.0) if thickness else self.opacity(values)
        return lo, hi, rgba

    def remapped(self, source, target):
        """The same curves under the affine map of values sending ``source`` (a, b) onto ``target`` (c, d).

        Control points outside (a, b) move with the map too. Gradient magnitudes scale by
        |d − c|/|b − a|, so the gradient curve keeps its meaning for the rescaled values.
        """
        (a, b), (c, d) = (float(source[0]), float(source[1])), (float(target[0]), float(target[1]))
        if a == b:
            raise ValueError(f"{self.name}: cannot remap from the empty interval ({a}, {b})")
        if c == d:
            raise ValueError(f"{self.name}: cannot remap onto the empty interval ({c}, {d})")
        scale = (d - c) / (b - a)

        def moved(points):
            points = points.copy()
            points[:, 0] = c + (points[:, 0] - a) * scale
            return points

        gradient = self.gradient_opacity_points
        if gradient is not None:
            gradient = gradient.copy()
            gradient[:, 0] *= abs(scale)
        return TransferFunction(
            self.name,
            moved(self.color_points),
            moved(self.opacity_points),
            self.unit_distance_voxels,
            self.units,
            gradient,
            dict(self.metadata),
        )

    def scaled(self, opacity_scale):
        """This transfer function with its extinction multiplied by ``opacity_scale`` (the volume's Opacity Scale):
        the reference length Δ0 divided by it (0: no extinction anywhere)."""
        opacity_scale = float(opacity_scale)
        if not opacity_scale >= 0.0:
            raise ValueError(f"{self.name}: opacity scale must be >= 0, found {opacity_scale}")
        if opacity_scale == 1.0:
            return self
        copy = TransferFunction.from_dict(self.to_dict())
        copy.unit_distance_voxels = self.unit_distance_voxels / opacity_scale if opacity_scale > 0 else math.inf
        return copy

    def windowed(self, lo, hi):
        """The same shape rescaled so that :attr:`value_range` becomes the window [lo, hi] (hi < lo mirrors it)."""
        if self.value_range[0] == self.value_range[1]:
            raise ValueError(f"{self.name}: cannot rescale a TF whose control points all sit at {self.value_range[0]}")
        return self.remapped(self.value_range, (lo, hi))

    # -- serialisation ------------------------------------------------------------------------

    def to_dict(self):
        """A JSON-serialisable dict (plain floats and lists); :meth:`from_dict` restores it exactly."""
        return {
            "format": DICT_FORMAT,
            "name": self.name,
            "units": self.units,
            "unit_distance_voxels": self.unit_distance_voxels,
            "color_points": self.color_points.tolist(),
            "opacity_points": self.opacity_points.tolist(),
            "gradient_opacity_points": (
                None if self.gradient_opacity_points is None else self.gradient_opacity_points.tolist()
            ),
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, d):
        """The TransferFunction of a :meth:`to_dict` dict."""
        if d.get("format", DICT_FORMAT) != DICT_FORMAT:
            raise ValueError(f"not a {DICT_FORMAT} dict: format is {d.get('format')!r}")
        return cls(
            name=d["name"],
            color_points=d["color_points"],
            opacity_points=d["opacity_points"],
            unit_distance_voxels=d.get("unit_distance_voxels", 1.0),
            units=d.get("units", ""),
            gradient_opacity_points=d.get("gradient_opacity_points"),
            metadata=dict(d.get("metadata", {})),
        )

    def __eq__(self, other):
        if not isinstance(other, TransferFunction):
            return NotImplemented
        return self.to_dict() == other.to_dict()


# -- colour encoding ------------------------------------------------------------------------------


def srgb_to_linear(srgb):
    """Linear RGB of sRGB-encoded values in [0, 1] (IEC 61966-2-1 decoding), float64."""
    c = np.asarray(srgb, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(linear):
    """sRGB encoding of linear RGB values in [0, 1] (the inverse of :func:`srgb_to_linear`), float64."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def window_opacity_points(opacity, value_range):
    """Opacity control points over ``value_range`` (lo, hi) for sources that carry no opacity.

    ``opacity`` is a number (a constant α) or a sequence of (t, α) pairs with t in [0, 1]
    across the window (t = 0 at lo, t = 1 at hi); ((0, 0), (1, 1)) is ParaView's default ramp.
    Returns a float64 (m, 2) array of (value, α).
    """
    lo, hi = float(value_range[0]), float(value_range[1])
    if np.ndim(opacity) == 0:
        return np.array([[lo, float(opacity)], [hi, float(opacity)]])
    points = np.array(opacity, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"opacity must be a number or (t, alpha) pairs, found shape {points.shape}")
    points[:, 0] = lo + points[:, 0] * (hi - lo)
    return points


# -- data-driven windows --------------------------------------------------------------------------

PERCENTILE_SAMPLES = 2_000_000
"""About how many voxels :func:`percentile_window` looks at (a regular sub-grid of the array)."""


def _subsample(data, samples=PERCENTILE_SAMPLES):
    """A regular strided view of ``data`` with about ``samples`` elements (no copy of the array)."""
    data = np.asarray(data)
    if data.size <= samples:
        return data
    stride = int(np.ceil((data.size / samples) ** (1.0 / data.ndim)))
    return data[(slice(None, None, stride),) * data.ndim]


def percentile_window(data, lo_pct=1.0, hi_pct=99.5):
    """(lo, hi): the ``lo_pct`` and ``hi_pct`` percentiles of the finite values of ``data``.

    Arrays of more than :data:`PERCENTILE_SAMPLES` voxels are read on a regular strided
    sub-grid (a view, so a 100M-voxel array costs ~2M reads). A window that comes out empty
    (lo == hi) widens to the sample's min..max, and for a constant field to (v, v + 1).
    """
    sample = np.asarray(_subsample(data), dtype=np.float64).ravel()
    sample = sample[np.isfinite(sample)]
    if sample.size == 0:
        raise ValueError("percentile_window: the data holds no finite value")
    lo, hi = (float(v) for v in np.percentile(sample, [lo_pct, hi_pct]))
    if hi <= lo:
        lo, hi = float(sample.min()), float(sample.max())
    if hi <= lo:
        hi = lo + 1.0
    return lo, hi


# -- pre-classification ---------------------------------------------------------------------------

CLASSIFY_CHUNK_VOXELS = 1 << 22
"""Voxels classified per pass in :func:`classify_voxels` (bounds its float64 temporaries)."""


def classify_voxels(tf, data, voxel_size, gradient_magnitude=None):
    """Pre-classified grids for ``data``: ``(rgb, extinction)``.

    rgb         float32 data.shape + (3,): linear-RGB colour of each voxel.
    extinction  float32 data.shape: σ per scene unit, from α (× the gradient-opacity factor of
                ``gradient_magnitude`` |∇f| when given and the TF has a gradient curve) with
                Δ0 = ``tf.unit_distance_voxels`` × ``voxel_size`` (mean spacing, scene units).

    8- and 16-bit integer data are looked up in a table of every value the dtype can hold
    (exactly what :meth:`TransferFunction.color` / :meth:`~TransferFunction.extinction` give);
    other data are evaluated directly. Work goes in slabs along the first axis of about
    :data:`CLASSIFY_CHUNK_VOXELS` voxels, so temporaries stay small.
    """
    data = np.asarray(data)
    if gradient_magnitude is not None and np.shape(gradient_magnitude) != data.shape:
        raise ValueError(f"gradient_magnitude shape {np.shape(gradient_magnitude)} != data shape {data.shape}")
    if data.ndim == 0:
        grad = None if gradient_magnitude is None else np.reshape(gradient_magnitude, 1)
        rgb, extinction = classify_voxels(tf, data.reshape(1), voxel_size, grad)
        return rgb[0], extinction[0]
    delta0 = tf.reference_length(voxel_size)
    rgb = np.empty(data.shape + (3,), dtype=np.float32)
    extinction = np.empty(data.shape, dtype=np.float32)
    table = None
    if data.dtype.kind in "iu" and data.dtype.itemsize <= 2:
        info = np.iinfo(data.dtype)
        values = np.arange(info.min, info.max + 1, dtype=np.float64)
        alpha = tf.opacity(values)
        table = (
            info.min,
            tf.color(values).astype(np.float32),
            alpha,
            extinction_from_opacity(alpha, delta0).astype(np.float32),
        )
    step = max(1, CLASSIFY_CHUNK_VOXELS // max(1, int(np.prod(data.shape[1:]))))
    for start in range(0, data.shape[0], step):
        slab = slice(start, start + step)
        chunk = data[slab]
        if table is None:
            rgb[slab] = tf.color(chunk)
            alpha = tf.opacity(chunk)
        else:
            index = chunk.astype(np.intp) - table[0]
            np.take(table[1], index, axis=0, out=rgb[slab])
            if gradient_magnitude is None:
                np.take(table[3], index, out=extinction[slab])
                continue
            alpha = table[2][index]
        if gradient_magnitude is not None:
            alpha = alpha * tf.gradient_opacity(gradient_magnitude[slab])
        extinction[slab] = extinction_from_opacity(alpha, delta0)
    return rgb, extinction


# -- re-exports -----------------------------------------------------------------------------------

_ELSEWHERE = {
    "transfer_presets": ("PRESETS", "NAMED_COLORMAPS", "preset", "named_colormap", "default_for"),
    "transfer_import": ("load_slicer_presets", "load_slicer_vp", "load_paraview_colormaps", "load_lut"),
}
_HOME = {name: module for module, names in _ELSEWHERE.items() for name in names}

__all__ = [
    "TransferFunction",
    "srgb_to_linear",
    "linear_to_srgb",
    "window_opacity_points",
    "percentile_window",
    "classify_voxels",
    "max_opacity_over",
    *_HOME,
]


def __getattr__(name):
    """Presets and importers, loaded on first use (they import this module: no import cycle)."""
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_HOME[name]}", __package__), name)


def max_opacity_over(tf, low, high):
    """The largest TF opacity over each value interval [low, high] (arrays); 0 where low > high.

    Exact for the piecewise-linear TransferFunction: the max is at an end or a control point inside.
    """
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    empty = low > high
    lo, hi = np.where(empty, 0.0, low), np.where(empty, 0.0, high)
    result = np.maximum(tf.opacity(lo), tf.opacity(hi))
    xs, alphas = tf.opacity_points[:, 0], tf.opacity_points[:, 1]
    for x, alpha in zip(xs, alphas):
        result = np.where((lo <= x) & (x <= hi), np.maximum(result, alpha), result)
    return np.where(empty, 0.0, result)
