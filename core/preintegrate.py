"""Pre-integrated classification: the Ψ function of partial pre-integration and full pre-integration tables.

A ray segment of length D runs from its *front* (nearer the viewer) to its *back*. Along it the
extinction τ (per unit length) and the transfer-function colour c vary linearly from τ_f, c_f at
the front to τ_b, c_b at the back. The segment's premultiplied colour and opacity are

    C = ∫₀ᴰ c(x)·τ(x)·exp(−∫₀ˣ τ) dx,   α = 1 − ζ,   ζ = exp(−(τ_f + τ_b)·D/2)    (x from the front).

Moreland & Angel (2004, "A Fast High Accuracy Volume Renderer for Unstructured Data") integrate
by parts: d/dx of exp(−∫₀ˣ τ) is −τ·exp(−∫₀ˣ τ), so for linear c

    C = c_f·(1 − Ψ) + c_b·(Ψ − ζ),   Ψ = (1/D)·∫₀ᴰ exp(−∫₀ˣ τ) dx

exactly (no assumption on c·τ), with Ψ depending on τ_b·D and τ_f·D only. In the paper's own
parametrisation t runs from the back (0) to the front (1) and Ψ = ∫₀¹ exp(−∫_t¹ τ(s)·D ds) dt;
with v = 1 − t the fraction of the way from the front,

    Ψ(τ_b·D, τ_f·D) = ∫₀¹ exp(−(a·v + β·v²)) dv,   a = τ_f·D,   β = (τ_b − τ_f)·D/2,

which gives the paper's reference values Ψ(0.5, 2) = 0.506134 and Ψ(2, 0.5) = 0.645800.

Full pre-integration tabulates (C, α) for a transfer function over all pairs (front value, back
value) at one segment length. Here each table entry is built by compositing the segment's pieces
between consecutive table values, each of which has linear c and τ and so is integrated exactly
with Ψ: the table is exact for a transfer function that is piecewise linear between its nodes (no
neglected self-attenuation, unlike the Engel–Kraus–Ertl approximation).
"""

import math

import numpy as np

from .analytic import dawson, erfcx, one_minus_exp_over

_SERIES_BELOW = 1e-4
"""|β| below which Ψ uses its Taylor series in β (the closed forms lose ~ε/√|β| there)."""


def _exp_moment(power, a):
    """∫₀¹ v^power·e^(−a·v) dv for a ≥ 0 (elementwise), power a non-negative integer."""
    a = np.asarray(a, dtype=np.float64)
    if power == 0:
        return np.asarray(one_minus_exp_over(a))
    result = np.empty_like(a)
    small = a < 30.0
    if np.any(small):
        # e^(−a)·Σₙ aⁿ/((k+1)(k+2)…(k+1+n)): every term positive.
        x = a[small]
        term = np.full_like(x, 1.0 / (power + 1))
        total = term.copy()
        x_max = float(x.max())
        for n in range(1, int(x_max + 12.0 * math.sqrt(x_max) + 40.0)):
            term = term * x / (power + 1 + n)
            total = total + term
        result[small] = np.exp(-x) * total
    if np.any(~small):
        # k!/a^(k+1)·(1 − e^(−a)·Σ_{j≤k} a^j/j!): the sum is ≤ 1e-7 here, no cancellation.
        x = a[~small]
        partial = np.zeros_like(x)
        term = np.ones_like(x)
        for j in range(power + 1):
            partial = partial + term
            term = term * x / (j + 1)
        result[~small] = math.factorial(power) / x ** (power + 1) * (1.0 - np.exp(-x) * partial)
    return result


def psi(tau_back_D, tau_front_D):
    """Ψ of partial pre-integration for back and front optical depths τ_b·D and τ_f·D (see module docstring).

    Ψ = ∫₀¹ exp(−(a·v + β·v²)) dv with a = τ_f·D, β = (τ_b − τ_f)·D/2; ζ = e^(−(a + β)). Evaluated as
    - β > 0: √π/(2√β)·[erfcx(y0) − ζ·erfcx(y0 + √β)], y0 = a/(2√β);
    - β < 0: (1/√|β|)·[D(y0) − ζ·D(y0 − √|β|)], y0 = a/(2√|β|), D Dawson's integral;
    - |β| < 1e-4: M0 − β·M2 + β²/2·M4, Mk = ∫₀¹ vᵏ e^(−a·v) dv; β = 0 gives (1 − e^(−τD))/(τD),
      and 1 as τD → 0.
    Vectorised (arguments broadcast), float64; for finite arguments the result is finite and in
    [0, 1] (relative error ~1e-13 over 1e-8 ≤ τD ≤ 1e4). Negative optical depths count as 0.
    """
    back = np.maximum(np.asarray(tau_back_D, dtype=np.float64), 0.0)
    front = np.maximum(np.asarray(tau_front_D, dtype=np.float64), 0.0)
    back, front = np.broadcast_arrays(back, front)
    a = front
    beta = 0.5 * (back - front)
    zeta = np.exp(-0.5 * (front + back))
    result = np.empty(a.shape, dtype=np.float64)

    series = np.abs(beta) < _SERIES_BELOW
    if np.any(series):
        aa, bb = a[series], beta[series]
        result[series] = _exp_moment(0, aa) - bb * _exp_moment(2, aa) + 0.5 * bb * bb * _exp_moment(4, aa)

    rising = ~series & (beta > 0.0)
    if np.any(rising):
        root = np.sqrt(beta[rising])
        y0 = a[rising] / (2.0 * root)
        result[rising] = (0.5 * math.sqrt(math.pi) / root) * (erfcx(y0) - zeta[rising] * erfcx(y0 + root))

    falling = ~series & (beta < 0.0)
    if np.any(falling):
        root = np.sqrt(-beta[falling])
        y0 = a[falling] / (2.0 * root)
        y1 = np.maximum(y0 - root, 0.0)
        result[falling] = (dawson(y0) - zeta[falling] * dawson(y1)) / root

    result = np.clip(result, 0.0, 1.0)
    return result if result.ndim else float(result)


# --- Ψ table ------------------------------------------------------------------------------------


def gamma_from_optical_depth(tau_D):
    """Table coordinate γ = τD/(1 + τD) ∈ [0, 1) of an optical depth τD ≥ 0 (γ = 1 stands for τD = ∞)."""
    tau_D = np.maximum(np.asarray(tau_D, dtype=np.float64), 0.0)
    return tau_D / (1.0 + tau_D)


def psi_table(n=512):
    """Ψ tabulated on an n × n grid: ``table[i_front, i_back]`` at γ_front = i_front/(n − 1), γ_back = i_back/(n − 1).

    γ = τD/(1 + τD) maps τD ∈ [0, ∞] onto [0, 1]; the last row and column (γ = 1, τD = ∞) hold the
    limit Ψ = 0. Look values up with psi_from_table.
    """
    gamma = np.linspace(0.0, 1.0, n)
    inner = gamma[:-1]
    tau_D = inner / (1.0 - inner)
    table = np.zeros((n, n), dtype=np.float64)
    table[:-1, :-1] = psi(tau_D[None, :], tau_D[:, None])
    return table


def psi_from_table(table, tau_back_D, tau_front_D):
    """Ψ(τ_b·D, τ_f·D) by bilinear interpolation in a psi_table (vectorised).

    Absolute error of the default 512² table (tests/core/test_preintegrate.py): ≤ 2e-6 where both
    optical depths are ≤ 1, ≤ 1e-5 up to 10, ≤ 2e-4 up to 100 and ≤ 0.015 anywhere (largest in
    the last cell toward τ_b·D = ∞, where Ψ ~ √(π/(2·τ_b·D)) is not linear in γ).
    """
    n = table.shape[0]
    u = gamma_from_optical_depth(tau_front_D) * (n - 1)
    w = gamma_from_optical_depth(tau_back_D) * (n - 1)
    u, w = np.broadcast_arrays(u, w)
    i = np.minimum(u.astype(np.int64), n - 2)
    j = np.minimum(w.astype(np.int64), n - 2)
    fu = u - i
    fw = w - j
    result = (1.0 - fu) * ((1.0 - fw) * table[i, j] + fw * table[i, j + 1]) + fu * (
        (1.0 - fw) * table[i + 1, j] + fw * table[i + 1, j + 1]
    )
    return result if result.ndim else float(result)


# --- Segments -----------------------------------------------------------------------------------


def partial_segment(color_front, color_back, extinction_front, extinction_back, segment_length, table=None):
    """Premultiplied colour and opacity of a segment with linear colour and extinction (Moreland–Angel).

    C = c_f·(1 − Ψ) + c_b·(Ψ − ζ), α = 1 − ζ, ζ = exp(−(τ_f + τ_b)·D/2), Ψ = psi(τ_b·D, τ_f·D), or
    its lookup in ``table`` (a psi_table) when one is given. Extinctions are per unit length, D is
    ``segment_length`` in the same unit. Colours may carry a trailing channel axis (…, 3).
    Returns (premultiplied_color, opacity).
    """
    tau_front_D = np.asarray(extinction_front, dtype=np.float64) * segment_length
    tau_back_D = np.asarray(extinction_back, dtype=np.float64) * segment_length
    if table is None:
        psi_value = np.asarray(psi(tau_back_D, tau_front_D))
    else:
        psi_value = np.asarray(psi_from_table(table, tau_back_D, tau_front_D))
    zeta = np.exp(-0.5 * (tau_front_D + tau_back_D))
    color_front = np.asarray(color_front, dtype=np.float64)
    color_back = np.asarray(color_back, dtype=np.float64)
    psi_c, zeta_c = psi_value, zeta
    if max(color_front.ndim, color_back.ndim) > np.ndim(zeta):
        psi_c, zeta_c = psi_value[..., None], zeta[..., None]
    color = color_front * (1.0 - psi_c) + color_back * (psi_c - zeta_c)
    return color, 1.0 - zeta


def segment_integral(color_at, extinction_at, segment_length, samples=20001):
    """Brute-force premultiplied colour and opacity of one segment, by fine quadrature (ground truth).

    ``color_at(u)`` and ``extinction_at(u)`` give the colour (…, 3) or (…) and the extinction per
    unit length at the fractions u ∈ [0, 1] of the way from the front (u = 0) to the back (u = 1).
    Optical depth is a cumulative trapezoid of τ·D, the colour integral ∫ c·τ·e^(−optical depth)
    a trapezoid; the error falls as 1/samples². Returns (premultiplied_color, opacity).
    """
    u = np.linspace(0.0, 1.0, samples)
    du = 1.0 / (samples - 1)
    sigma_D = np.asarray(extinction_at(u), dtype=np.float64) * segment_length
    depth = np.concatenate(([0.0], np.cumsum(0.5 * (sigma_D[1:] + sigma_D[:-1]) * du)))
    weight = sigma_D * np.exp(-depth)
    color = np.asarray(color_at(u), dtype=np.float64)
    if color.ndim > 1:
        weight = weight[:, None]
    integrand = color * weight
    premultiplied = du * (integrand.sum(axis=0) - 0.5 * (integrand[0] + integrand[-1]))
    return premultiplied, -math.expm1(-depth[-1])


# --- Full pre-integration ------------------------------------------------------------------------


def _ascending_segments(colors, extinction, segment_length):
    """Colour and transmittance of segments whose value rises from table node i (front) to node i + m.

    Returns (color[m, i, 3], transmittance[m, i]) for m = 0 … n − 1 (row 0 unused), valid where
    i + m ≤ n − 1. The segment is the front-to-back composite of its m cells, each of length D/m
    with linear colour and extinction, integrated exactly by partial_segment.
    """
    n = extinction.shape[0]
    spans = np.arange(1, n, dtype=np.float64)[:, None]
    cell_length = segment_length / spans
    cell_color, cell_opacity = partial_segment(
        colors[None, :-1], colors[None, 1:], extinction[None, :-1], extinction[None, 1:], cell_length
    )
    # Pad the cells so that cell i + t exists for every start i: empty cells (α = 0) beyond the end.
    padded_color = np.zeros((n, 2 * n, 3))
    padded_transmittance = np.ones((n, 2 * n))
    padded_color[1:, : n - 1] = cell_color
    padded_transmittance[1:, : n - 1] = 1.0 - cell_opacity
    color = np.zeros((n, n, 3))
    transmittance = np.ones((n, n))
    for offset in range(n - 1):
        rows = slice(offset + 1, n)
        color[rows] += transmittance[rows, :, None] * padded_color[rows, offset : offset + n]
        transmittance[rows] *= padded_transmittance[rows, offset : offset + n]
    return color, transmittance


def full_table(values, colors_rgb, extinction, segment_length, n=256):
    """Full pre-integration table of a transfer function for segments of length ``segment_length``.

    The transfer function is given on the increasing value grid ``values`` (m,): linear-RGB
    colours ``colors_rgb`` (m, 3) and ``extinction`` (m,) per unit length (see
    core.optics.extinction_from_opacity), interpolated linearly between nodes. The table is
    indexed ``[i_front, i_back]`` on the value grid np.linspace(values[0], values[-1], n) and holds
    (n, n, 4): premultiplied RGB colour and opacity of a segment whose value varies linearly from
    the front value to the back value. Exact (to ~1e-12) when the transfer function is linear
    between consecutive table values, e.g. when its nodes lie on the table grid; s_front == s_back
    is the homogeneous segment c·(1 − e^(−σD)).
    """
    values = np.asarray(values, dtype=np.float64)
    grid = np.linspace(values[0], values[-1], n)
    colors_rgb = np.asarray(colors_rgb, dtype=np.float64)
    colors = np.stack([np.interp(grid, values, colors_rgb[:, c]) for c in range(3)], axis=-1)
    sigma = np.interp(grid, values, np.asarray(extinction, dtype=np.float64))

    table = np.zeros((n, n, 4))
    opacity = -np.expm1(-sigma * segment_length)
    diagonal = np.arange(n)
    table[diagonal, diagonal, :3] = colors * opacity[:, None]
    table[diagonal, diagonal, 3] = opacity

    span, start = np.nonzero(np.arange(n)[None, :] + np.arange(n)[:, None] <= n - 1)
    keep = span > 0
    span, start = span[keep], start[keep]
    rising_color, rising_transmittance = _ascending_segments(colors, sigma, segment_length)
    table[start, start + span, :3] = rising_color[span, start]
    table[start, start + span, 3] = 1.0 - rising_transmittance[span, start]
    # Falling values: the same segments of the mirrored transfer function.
    falling_color, falling_transmittance = _ascending_segments(colors[::-1], sigma[::-1], segment_length)
    table[n - 1 - start, n - 1 - start - span, :3] = falling_color[span, start]
    table[n - 1 - start, n - 1 - start - span, 3] = 1.0 - falling_transmittance[span, start]
    return table


def full_from_table(table, value_min, value_max, value_front, value_back):
    """Premultiplied RGB and opacity (…, 4) of segments from a full_table by bilinear lookup.

    ``value_min`` and ``value_max`` are the ends of the table's value grid (values[0], values[-1]
    of full_table); values outside are clamped.
    """
    n = table.shape[0]
    scale = (n - 1) / (value_max - value_min)
    u = np.clip((np.asarray(value_front, dtype=np.float64) - value_min) * scale, 0.0, n - 1)
    w = np.clip((np.asarray(value_back, dtype=np.float64) - value_min) * scale, 0.0, n - 1)
    u, w = np.broadcast_arrays(u, w)
    i = np.minimum(u.astype(np.int64), n - 2)
    j = np.minimum(w.astype(np.int64), n - 2)
    fu = (u - i)[..., None]
    fw = (w - j)[..., None]
    return (1.0 - fu) * ((1.0 - fw) * table[i, j] + fw * table[i, j + 1]) + fu * (
        (1.0 - fw) * table[i + 1, j] + fw * table[i + 1, j + 1]
    )


# -- the tables of a transfer function (one setup for the reference, the kernel and the OSL atlases) -------------


def table_range(tf_range, data_range):
    """(lo, hi) of a transfer function's pre-integration tables: its value range joined with the data's
    (hi = lo + 1 where that range is empty)."""
    lo, hi = min(tf_range[0], data_range[0]), max(tf_range[1], data_range[1])
    if hi <= lo:
        hi = lo + 1.0
    return lo, hi


def tf_full_table(tf, voxel_size, segment_length, lo, hi, n=256):
    """:func:`full_table` of a transfer function (``tf.color``, ``tf.extinction``) on n values from lo to hi."""
    values = np.linspace(lo, hi, n)
    return full_table(values, tf.color(values), tf.extinction(values, voxel_size), segment_length, n)


def cumulative_trapezoid(values, grid):
    """∫ from grid[0] to each grid point of ``values`` (trapezoid rule), starting at 0."""
    return np.concatenate(([0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(grid))))


def sigma_integral(tf, voxel_size, lo, hi, nodes):
    """(values, σ at them, S) on ``nodes`` values from lo to hi: S(v) = ∫_lo^v σ dv' by the trapezoid rule, the
    integral pre-integration's mean extinction (S(b) − S(f))/(b − f) reads."""
    values = np.linspace(lo, hi, nodes)
    sigma = tf.extinction(values, voxel_size)
    return values, sigma, cumulative_trapezoid(sigma, values)
