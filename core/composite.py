"""Compositing operators of the reference renderer: one small accumulator per optical model, and Blinn–Phong shading.

These are the "what to do at a sample" half of core.reference (core.march walks the rays). Each
accumulator holds per-ray state for N rays and is fed segments of rays ``rows``; ``finish``
returns the pixel colour (N, 3) and alpha (N,). The formulas, per segment k of length Δ_k
(scene units), are those of docs/CONVENTIONS.md:

- over (EMISSION_ABSORPTION, SHADED, SHADOWS): a segment brings a premultiplied colour C_k and
  an optical depth τ_k. C ← C + e^(−τ)·C_k; τ ← τ + τ_k. P = C + e^(−τ)·B; alpha = 1 − e^(−τ).
  With classified colour c and extinction σ constant on the segment, C_k = c·α′_k,
  α′_k = 1 − e^(−σΔ_k) (exact for piecewise-constant c, σ), τ_k = σΔ_k.
- XRAY: τ ← τ + τ_k; P = e^(−τ) (white back-light, every channel); alpha = 1 − e^(−τ).
- EMISSION: C ← C + ∫ c σ ds over the segment (c·τ_k for constant c); P = C + B; alpha = 1 − e^(−τ) for information.
- MIP / MINIP: v ← max / min over valid sample values; P = c(v), alpha = 1; rays without a
  valid sample: P = B, alpha = 0.
- AVERAGE: v̄ = Σ v_k Δ_k / Σ Δ_k over valid samples; P = c(v̄), alpha = 1 (else B, 0).
- ISOSURFACE: the first crossing, shaded (core.reference), alpha = 1 (else B, 0).

Transmittance is kept as optical depth τ in float64 and exponentiated when used, so optical
depths from 1e-8 (alpha via expm1) to 1e4 (transmittance 0, no NaN) are exact.
"""

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ShadingParams:
    """Blinn–Phong shading: c·(k_a + k_d·max(0, n·l)) + k_s·max(0, n·h)^shininess.

    ambient k_a, diffuse k_d, specular k_s (white), shininess p. A normal exists where the
    gradient magnitude exceeds gradient_epsilon × (transfer-function value span) / voxel size;
    elsewhere n = 0 and the colour is c·k_a (what normalize(0) = 0 gives in OSL and node trees).
    """

    ambient: float = 0.3
    diffuse: float = 0.7
    specular: float = 0.2
    shininess: float = 32.0
    gradient_epsilon: float = 1e-6

    def to_dict(self):
        return asdict(self)

    def gradient_threshold(self, value_range, voxel_size):
        """ε in value per scene unit: gradient_epsilon × the transfer function's value span (1 where the span is
        0) / the voxel size. Every renderer's normals start at it (reference, kernel, OSL)."""
        span = value_range[1] - value_range[0]
        return self.gradient_epsilon * (span if span > 0 else 1.0) / float(voxel_size)


def opacity_of_depth(optical_depth):
    """Opacity 1 − e^(−τ) of an optical depth τ (expm1: exact for tiny τ): α′_k of a segment, or a ray's alpha."""
    return -np.expm1(-optical_depth)


def over(color, depth, segment_color, segment_depth):
    """Front-to-back 'over' of premultiplied segment colours: (C + e^(−τ)·C_k, τ + τ_k)."""
    return color + np.exp(-depth)[:, None] * segment_color, depth + segment_depth


def unit_normals(gradient_world, epsilon):
    """n = −∇f/|∇f| where |∇f| > epsilon (pointing from high to low values), else 0; NaN gradients give 0."""
    magnitude = np.linalg.norm(gradient_world, axis=-1)
    valid = magnitude > epsilon
    safe = np.where(valid, magnitude, 1.0)
    return np.where(valid[:, None], -gradient_world / safe[:, None], 0.0)


def lighting(normals, to_light, to_viewer, shading):
    """Blinn–Phong terms per sample: (k_a + k_d·max(0, n·l), k_s·max(0, n·h)^p), h = normalize(l + v).

    ``normals``, ``to_light`` and ``to_viewer`` are (N, 3); l and v unit, n unit or 0.
    """
    half = to_light + to_viewer
    half_length = np.linalg.norm(half, axis=-1, keepdims=True)
    half = np.where(half_length > 0, half / np.where(half_length > 0, half_length, 1.0), 0.0)
    lambert = np.maximum(np.sum(normals * to_light, axis=-1), 0.0)
    highlight = np.maximum(np.sum(normals * half, axis=-1), 0.0) ** shading.shininess
    return shading.ambient + shading.diffuse * lambert, shading.specular * highlight


def shade_premultiplied(segment_color, opacity, factor, highlight):
    """A shaded segment: C_k·(k_a + k_d·max(0, n·l)) + k_s·max(0, n·h)^p·α′_k (the colour c shaded, times α′_k)."""
    return segment_color * factor[:, None] + (highlight * opacity)[:, None]


class Over:
    """EMISSION_ABSORPTION, SHADED, SHADOWS: front-to-back compositing of premultiplied segments."""

    def __init__(self, count):
        self.color = np.zeros((count, 3))
        self.depth = np.zeros(count)

    def add(self, rows, segment_color, segment_depth):
        self.color[rows], self.depth[rows] = over(self.color[rows], self.depth[rows], segment_color, segment_depth)

    def finish(self, background):
        transmittance = np.exp(-self.depth)
        return self.color + transmittance[:, None] * background, opacity_of_depth(self.depth)


class Absorption:
    """XRAY: optical depth only; P = e^(−τ) in every channel."""

    def __init__(self, count):
        self.depth = np.zeros(count)

    def add(self, rows, segment_depth):
        self.depth[rows] += segment_depth

    def finish(self, background):
        transmittance = np.exp(-self.depth)
        return np.repeat(transmittance[:, None], 3, axis=1), opacity_of_depth(self.depth)


class Emission:
    """EMISSION: additive ∫ c σ ds, no absorption."""

    def __init__(self, count):
        self.color = np.zeros((count, 3))
        self.depth = np.zeros(count)

    def add(self, rows, emitted, segment_depth):
        """``emitted`` = ∫ c σ ds over each segment (c·τ_k for constant c), ``segment_depth`` = τ_k."""
        self.color[rows] += emitted
        self.depth[rows] += segment_depth

    def finish(self, background):
        return self.color + background, opacity_of_depth(self.depth)


class Extremum:
    """MIP (``largest=True``) or MINIP: the largest/smallest valid value along each ray."""

    def __init__(self, count, largest=True):
        self.largest = largest
        self.value = np.full(count, -np.inf if largest else np.inf)

    def add(self, rows, values):
        pick = np.fmax if self.largest else np.fmin
        self.value[rows] = pick(self.value[rows], values)

    def finish(self, background, color_of):
        hit = np.isfinite(self.value)
        return _value_pixels(hit, self.value, background, color_of)


class Average:
    """AVERAGE: the length-weighted mean of valid values along each ray."""

    def __init__(self, count):
        self.weighted = np.zeros(count)
        self.length = np.zeros(count)

    def add(self, rows, values, lengths):
        valid = np.isfinite(values)
        self.weighted[rows] += np.where(valid, values * lengths, 0.0)
        self.length[rows] += np.where(valid, lengths, 0.0)

    def finish(self, background, color_of):
        hit = self.length > 0
        mean = self.weighted / np.where(hit, self.length, 1.0)
        return _value_pixels(hit, mean, background, color_of)


def _value_pixels(hit, values, background, color_of):
    """P = color_of(v) where ``hit``, else the background; alpha = 1 where hit."""
    rgb = np.broadcast_to(np.asarray(background, dtype=np.float64), (len(hit), 3)).copy()
    if np.any(hit):
        rgb[hit] = color_of(values[hit])
    return rgb, hit.astype(np.float64)


# -- several volumes in one view ----------------------------------------------------------------------------------

LAYER_RULES = {"XRAY": "product", "EMISSION": "sum", "MIP": "brightest", "MINIP": "darkest", "AVERAGE": "mean"}
"""How the images of several volumes seen by one camera combine, per mode (others: "over", front to back)."""


def entry_depths(origins, directions, index_to_world, shape):
    """(H, W): where each ray (origins, directions (H, W, 3), scene space) enters the voxel-cell box of a grid of
    ``shape`` seen through ``index_to_world`` (0 for a ray starting inside), inf where it misses. Distances are in
    the rays' units (unit directions: scene units)."""
    from .march import box_interval

    height, width = origins.shape[:2]
    world_to_index = np.linalg.inv(np.asarray(index_to_world, dtype=np.float64))
    o = origins.reshape(-1, 3) @ world_to_index[:3, :3].T + world_to_index[:3, 3]
    d = directions.reshape(-1, 3) @ world_to_index[:3, :3].T
    near, far = box_interval(o, d, np.full(3, -0.5), np.asarray(shape, dtype=np.float64) - 0.5)
    near = np.maximum(near, 0.0)
    return np.where(far >= near, near, np.inf).reshape(height, width)


def composite_layers(layers, mode, background):
    """Several volumes' images of one view as one image: ``layers`` = [(rgb (H, W, 3), alpha (H, W), depth (H, W))],
    each volume rendered alone over black (XRAY: its transmittance, as XRAY renders), ``depth`` where the pixel's
    ray enters its box (:func:`entry_depths`). Returns (rgb, alpha, rule) with ``background`` behind.

    The rule per mode (:data:`LAYER_RULES`): XRAY multiplies transmittances and EMISSION adds emissions — both
    exact however the volumes overlap (optical depths and emissions add along a ray); MIP / MINIP keep the
    brightest / darkest hit (exact for transfer functions monotone in brightness); AVERAGE the mean of the hits;
    the others ("over": emission–absorption, shaded, shadows, lit, isosurface) composite front to back in the order
    the ray enters the volumes — exact where their boxes do not overlap along the ray (one behind the other),
    an approximation where they do (each is integrated whole in turn; a joint march would interleave them)."""
    background = np.asarray(background, dtype=np.float64).reshape(3)
    rule = LAYER_RULES.get(mode, "over")
    rgb = np.stack([np.asarray(layer[0], dtype=np.float64) for layer in layers])
    alpha = np.stack([np.asarray(layer[1], dtype=np.float64) for layer in layers])
    if rule == "product":
        transmittance = np.prod(rgb, axis=0)
        return transmittance, 1.0 - transmittance.mean(axis=-1), rule
    if rule == "sum":
        return rgb.sum(axis=0) + background, 1.0 - np.prod(1.0 - alpha, axis=0), rule
    if rule in ("brightest", "darkest", "mean"):
        hit = alpha > 0.0
        brightness = rgb @ np.array([0.2126, 0.7152, 0.0722])
        if rule == "mean":
            count = hit.sum(axis=0)
            mean = np.where(hit[..., None], rgb, 0.0).sum(axis=0) / np.maximum(count, 1)[..., None]
            chosen, any_hit = mean, count > 0
        else:
            score = np.where(hit, brightness if rule == "brightest" else -brightness, -np.inf)
            index = np.argmax(score, axis=0)
            chosen = np.take_along_axis(rgb, index[None, ..., None], axis=0)[0]
            any_hit = hit.any(axis=0)
        return np.where(any_hit[..., None], chosen, background), any_hit.astype(np.float64), rule
    order = np.argsort(np.stack([np.asarray(layer[2], dtype=np.float64) for layer in layers]), axis=0, kind="stable")
    color, remaining = np.zeros(rgb.shape[1:]), np.ones(alpha.shape[1:])
    for k in range(len(layers)):
        index = order[k]
        layer_rgb = np.take_along_axis(rgb, index[None, ..., None], axis=0)[0]
        layer_alpha = np.take_along_axis(alpha, index[None], axis=0)[0]
        color += remaining[..., None] * layer_rgb
        remaining *= 1.0 - layer_alpha
    return color + remaining[..., None] * background, 1.0 - remaining, rule
