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

PREINTEGRATION_PIECES = 32
"""Sub-pieces of a pre-integrated segment whose length is not the table's (first jittered, last truncated),
in every marcher."""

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


def cumulative_trapezoid(values, grid):
    """∫ from grid[0] to each grid point of ``values`` (trapezoid rule), starting at 0."""
    return np.concatenate(([0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(grid))))


def _product_integral(length, p_a, p_b, q_a, q_b):
    """∫ p·q over an interval of ``length`` where p and q are linear from (p_a, q_a) to (p_b, q_b): exact."""
    return length * (p_a * (q_a / 3.0 + q_b / 6.0) + p_b * (q_a / 6.0 + q_b / 3.0))


class SampledTransferFunction:
    """A transfer function as pre-integration sees it: colour and extinction at ``n`` values from lo to hi,
    linear in between, constant beyond.

    One sampling serves everything pre-integration reads — the full table's colours and opacities, a
    segment's optical depth and emission, the pieces of a short segment, and whether a value interval is
    empty — so colour and opacity never come from two different samplings of the transfer function (a
    feature narrower than the node spacing h = (hi − lo)/(n − 1) is seen as the nodes see it, in colour and
    opacity alike). With σ linear between nodes, S(v) = ∫ σ and E(v) = ∫ c·σ are exact at the nodes
    (trapezoid and product rule), and the mean over a value interval is computed cell by cell without
    differencing two nearly equal numbers (:meth:`mean_extinction`).
    """

    def __init__(self, tf, voxel_size, lo, hi, n=256):
        self.lo, self.hi, self.n = float(lo), float(hi), int(n)
        self.values = np.linspace(self.lo, self.hi, self.n)
        self.spacing = (self.hi - self.lo) / (self.n - 1)
        self.colors = np.ascontiguousarray(tf.color(self.values), dtype=np.float64)
        self.sigma = np.ascontiguousarray(tf.extinction(self.values, voxel_size), dtype=np.float64)
        self.sigma_integral = cumulative_trapezoid(self.sigma, self.values)
        cell_emission = _product_integral(
            self.spacing, self.colors[:-1], self.colors[1:], self.sigma[:-1, None], self.sigma[1:, None]
        )
        self.emission_integral = np.concatenate((np.zeros((1, 3)), np.cumsum(cell_emission, axis=0)))

    def _position(self, v):
        """(cell index i ≤ n − 2, fraction f ∈ [0, 1]) of values v (clamped to [lo, hi])."""
        inside = np.clip(np.asarray(v, dtype=np.float64), self.lo, self.hi)
        u = np.clip((inside - self.lo) / self.spacing, 0.0, self.n - 1.0)
        i = np.minimum(u.astype(np.int64), self.n - 2)
        return i, u - i

    @staticmethod
    def _lerp(nodes, i, f):
        if nodes.ndim > 1:
            f = f[..., None]
        return nodes[i] + f * (nodes[i + 1] - nodes[i])

    def same_cell(self, front, back):
        """True where both values lie in one cell between nodes (clamped): c and σ are linear between them."""
        return self._position(front)[0] == self._position(back)[0]

    def color(self, v):
        return self._lerp(self.colors, *self._position(v))

    def extinction(self, v):
        return self._lerp(self.sigma, *self._position(v))

    def _mean(self, front, back, nodes, integral, other=None):
        """Mean over values from ``front`` to ``back`` of the node function ``nodes`` (times the node function
        ``other``; ``integral`` their product's integral at the nodes).

        The mean is a length-weighted average of the pieces — the parts of the two end cells by the exact
        product rule, the whole cells between from ``integral``, the end values outside [lo, hi] — divided
        by the sum of those same lengths, so it stays between the function's extremes however close the
        two values are (no cutoff, no difference of nearly equal numbers).
        """
        a, b = np.minimum(front, back), np.maximum(front, back)
        inner_a, inner_b = np.clip(a, self.lo, self.hi), np.clip(b, self.lo, self.hi)
        ia, fa = self._position(a)
        ib, fb = self._position(b)
        q_nodes = np.ones(self.n) if other is None else other
        colour = nodes.ndim > 1

        def at(table, i, f):
            value = self._lerp(table, i, f)
            return value[..., None] if colour and table.ndim == 1 else value

        def column(x):
            return x[..., None] if colour else x

        p_a, p_b, q_a, q_b = at(nodes, ia, fa), at(nodes, ib, fb), at(q_nodes, ia, fa), at(q_nodes, ib, fb)
        p_1, q_1 = nodes[ia + 1], column(q_nodes[ia + 1])
        p_2, q_2 = nodes[ib], column(q_nodes[ib])
        x_1, x_2 = self.lo + (ia + 1) * self.spacing, self.lo + ib * self.spacing
        tail, head = np.maximum(x_1 - inner_a, 0.0), np.maximum(inner_b - x_2, 0.0)
        whole = np.maximum(x_2 - x_1, 0.0)
        same = ia == ib
        inside_length = np.where(same, inner_b - inner_a, tail + whole + head)
        spread = (
            column(tail) * _product_integral(1.0, p_a, p_1, q_a, q_1)
            + (integral[ib] - integral[np.minimum(ia + 1, self.n - 1)])
            + column(head) * _product_integral(1.0, p_2, p_b, q_2, q_b)
        )
        inside = np.where(column(same), column(inside_length) * _product_integral(1.0, p_a, p_b, q_a, q_b), spread)
        below = np.maximum(np.minimum(b, self.lo) - a, 0.0)
        above = np.maximum(b - np.maximum(a, self.hi), 0.0)
        total = inside + column(below) * (nodes[0] * q_nodes[0]) + column(above) * (nodes[-1] * q_nodes[-1])
        length = column(inside_length + below + above)
        return np.where(length > 0.0, total / np.where(length > 0.0, length, 1.0), p_a * q_a)

    def mean_extinction(self, front, back):
        """Mean σ over values linear from ``front`` to ``back`` (σ(front) where they are equal)."""
        return self._mean(np.asarray(front, np.float64), np.asarray(back, np.float64), self.sigma, self.sigma_integral)

    def mean_emission(self, front, back):
        """Mean c·σ (…, 3) over values linear from ``front`` to ``back`` (EMISSION's pre-integrated segment)."""
        return self._mean(
            np.asarray(front, np.float64), np.asarray(back, np.float64), self.colors, self.emission_integral, self.sigma
        )

    def table(self, segment_length):
        """:func:`full_table` of these nodes for segments of ``segment_length``: exact for this function."""
        return full_table(self.values, self.colors, self.sigma, segment_length, self.n)

    def touches_opacity(self, low, high):
        """Per value interval [low, high] (arrays): can a segment whose values stay inside it have opacity,
        i.e. is σ > 0 at a node of a cell it reaches? False where low > high (no finite value)."""
        return touches_nonzero(self.sigma > 0.0, self.lo, 1.0 / self.spacing, low, high)


def touches_nonzero(nonzero, lo, scale, low, high):
    """Per value interval [low, high] (arrays): does a table lookup of any value in it read a node where
    ``nonzero``? Nodes sit at lo + i/scale; a lookup at v reads nodes floor(u) and floor(u) + 1 (clamped).
    False where low > high (no finite value). The emptiness test of every table (the kernel's LUT too)."""
    n = len(nonzero)
    prefix = np.concatenate(([0], np.cumsum(np.asarray(nonzero, dtype=np.int64))))
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    valid = low <= high
    u0 = np.clip((np.where(valid, low, lo) - lo) * scale, 0.0, n - 1.0)
    u1 = np.clip((np.where(valid, high, lo) - lo) * scale, 0.0, n - 1.0)
    i0 = np.minimum(np.floor(u0).astype(np.int64), n - 2)
    i1 = np.minimum(np.floor(u1).astype(np.int64), n - 2) + 1
    return valid & (prefix[i1 + 1] - prefix[i0] > 0)


def sampled_tf(tf, voxel_size, data_range, n=256):
    """The :class:`SampledTransferFunction` of ``tf`` on the pre-integration range of the data's ``data_range``."""
    lo, hi = table_range(tf.value_range, data_range)
    return SampledTransferFunction(tf, voxel_size, lo, hi, n)
