"""Classification of one segment: the mean extinction, Moreland–Angel's Ψ, partial and full pre-integration."""

import math

from numba import njit

from .layout import *  # noqa: F403  (the kernel's constants and records)
from .sampling import (
    _gradient_magnitude,
    _interpolate_row,
    _label_at,
    _lut1,
    _lut_pos,
    _lut_rgb,
    _sigma_2d,
    _tf_pos,
)

# -- classification of one segment ------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _node_at(tables, v):
    """(σ, r, g, b) at value v of the transfer function as pre-integration samples it (its nodes, linear between;
    core.preintegrate.SampledTransferFunction)."""
    i, f = _lut_pos(v, tables.node_lo, tables.node_scale, tables.node_sigma.shape[0])
    r, g, b = _lut_rgb(tables.node_color, i, f)
    return _lut1(tables.node_sigma, i, f), r, g, b


@njit(inline="always", **_JIT)
def _mean_sigma(tables, vf, vb):
    """Mean σ over values linear from vf to vb (core.preintegrate.SampledTransferFunction.mean_extinction): the
    parts of the two end cells exactly, the whole cells between from the node integral S, the end values beyond
    the nodes; divided by the sum of the same lengths, so no cutoff is needed however close vf and vb are."""
    a = min(vf, vb)
    b = max(vf, vb)
    sig = tables.node_sigma
    n = sig.shape[0]
    lo = tables.node_lo
    h = 1.0 / tables.node_scale
    hi = lo + (n - 1) * h
    ia = _lut_pos(a, lo, tables.node_scale, n)[0]
    ib = _lut_pos(b, lo, tables.node_scale, n)[0]
    sa = _node_at(tables, a)[0]
    sb = _node_at(tables, b)[0]
    inner_a = min(max(a, lo), hi)
    inner_b = min(max(b, lo), hi)
    if ia == ib:
        length = inner_b - inner_a
        total = length * 0.5 * (sa + sb)
    else:
        j = ia + 1
        tail = max(lo + j * h - inner_a, 0.0)
        head = max(inner_b - (lo + ib * h), 0.0)
        length = tail + max((ib - j) * h, 0.0) + head
        total = tail * 0.5 * (sa + sig[j]) + (tables.s[ib] - tables.s[j]) + head * 0.5 * (sig[ib] + sb)
    below = max(min(b, lo) - a, 0.0)
    above = max(b - max(a, hi), 0.0)
    total += below * sig[0] + above * sig[n - 1]
    length += below + above
    return total / length if length > 0.0 else sa


@njit(inline="always", **_JIT)
def _psi(psi_table, tau_back_d, tau_front_d):
    """Ψ by bilinear lookup in core.preintegrate.psi_table (psi_from_table)."""
    n = psi_table.shape[0]
    tf = max(tau_front_d, 0.0)
    tb = max(tau_back_d, 0.0)
    u = tf / (1.0 + tf) * (n - 1)
    w = tb / (1.0 + tb) * (n - 1)
    i = min(int(u), n - 2)
    j = min(int(w), n - 2)
    fu = u - i
    fw = w - j
    return (1.0 - fu) * ((1.0 - fw) * psi_table[i, j] + fw * psi_table[i, j + 1]) + fu * (
        (1.0 - fw) * psi_table[i + 1, j] + fw * psi_table[i + 1, j + 1]
    )


@njit(inline="always", **_JIT)
def _tf_at(tables, v):
    """(σ, r, g, b) of the transfer function at value v (its tables, interpolated)."""
    i, f = _tf_pos(tables, v)
    r, g, b = _lut_rgb(tables.color, i, f)
    return _lut1(tables.sigma, i, f), r, g, b


@njit(inline="always", **_JIT)
def _moreland_angel(psi_table, front, back, length):
    """Moreland–Angel segment with c and σ linear between ``front`` and ``back`` ((σ, r, g, b) each):
    (C rgb, opacity, optical depth)."""
    sf, rf, gf, bf = front
    sb, rb, gb, bb = back
    depth = 0.5 * (sf + sb) * length
    zeta = math.exp(-depth)
    psi = _psi(psi_table, sb * length, sf * length)
    wf = 1.0 - psi
    wb = psi - zeta
    return rf * wf + rb * wb, gf * wf + gb * wb, bf * wf + bb * wb, -math.expm1(-depth), depth


@njit(inline="always", **_JIT)
def _partial_piece(tables, vf, vb, length):
    """PARTIAL's segment: Moreland–Angel with the transfer function's tables at the end values."""
    return _moreland_angel(tables.psi, _tf_at(tables, vf), _tf_at(tables, vb), length)


@njit(inline="always", **_JIT)
def _preint_segment(tables, step, vf, vb, length):
    """Pre-integrated segment (core.reference._PreintegratedClassifier): (C rgb, opacity, optical depth). A
    segment whose end values lie in one cell of the nodes has c and σ linear along it: Moreland–Angel, exact. Else
    a segment of one step reads the full table, a shorter one (the first or last) sums pieces of the partial form."""
    n_nodes = tables.node_sigma.shape[0]
    if (
        _lut_pos(vf, tables.node_lo, tables.node_scale, n_nodes)[0]
        == _lut_pos(vb, tables.node_lo, tables.node_scale, n_nodes)[0]
    ):
        return _moreland_angel(tables.psi, _node_at(tables, vf), _node_at(tables, vb), length)
    depth = _mean_sigma(tables, vf, vb) * length
    opacity = -math.expm1(-depth)
    if abs(length - step) <= _STEP_TOL * step:
        table = tables.preint
        n = table.shape[0]
        scale = tables.node_scale
        u = min(max((vf - tables.node_lo) * scale, 0.0), n - 1.0)
        w = min(max((vb - tables.node_lo) * scale, 0.0), n - 1.0)
        i = min(int(u), n - 2)
        j = min(int(w), n - 2)
        fu = u - i
        fw = w - j
        w00 = (1.0 - fu) * (1.0 - fw)
        w01 = (1.0 - fu) * fw
        w10 = fu * (1.0 - fw)
        w11 = fu * fw
        r = w00 * table[i, j, 0] + w01 * table[i, j + 1, 0] + w10 * table[i + 1, j, 0] + w11 * table[i + 1, j + 1, 0]
        g = w00 * table[i, j, 1] + w01 * table[i, j + 1, 1] + w10 * table[i + 1, j, 1] + w11 * table[i + 1, j + 1, 1]
        b = w00 * table[i, j, 2] + w01 * table[i, j + 1, 2] + w10 * table[i + 1, j, 2] + w11 * table[i + 1, j + 1, 2]
        return r, g, b, opacity, depth
    pieces = tables.pieces
    piece = length / pieces
    r = 0.0
    g = 0.0
    b = 0.0
    t = 1.0
    for q in range(pieces):
        va = vf + (vb - vf) * (q / pieces)
        vz = vf + (vb - vf) * ((q + 1) / pieces)
        pr, pg, pb, pa, _ = _moreland_angel(tables.psi, _node_at(tables, va), _node_at(tables, vz), piece)
        r += t * pr
        g += t * pg
        b += t * pb
        t *= 1.0 - pa
    return r, g, b, opacity, depth


@njit(inline="always", **_JIT)
def _post_segment(tables, mode, step, v, length):
    """Post-classified segment of one sample v: (C rgb premultiplied, opacity, optical depth).

    XRAY needs only τ = σ(v)·Δ; EMISSION its emitted colour C = c·τ and τ; the over modes the opacity
    α = 1 − e^(−σΔ) and C = c·α (from the one-step table when the segment is one step; their τ is not needed,
    T being kept as a product)."""
    i, f = _tf_pos(tables, v)
    if mode == M_XRAY:
        return 0.0, 0.0, 0.0, 0.0, _lut1(tables.sigma, i, f) * length
    if mode == M_EMISSION:
        r, g, b = _lut_rgb(tables.color, i, f)
        tau = _lut1(tables.sigma, i, f) * length
        return r * tau, g * tau, b * tau, 0.0, tau
    if abs(length - step) <= _STEP_TOL * step:
        t = tables.step_rgba
        a = t[i, 3] + f * (t[i + 1, 3] - t[i, 3])
        r = t[i, 0] + f * (t[i + 1, 0] - t[i, 0])
        g = t[i, 1] + f * (t[i + 1, 1] - t[i, 1])
        b = t[i, 2] + f * (t[i + 1, 2] - t[i, 2])
        return r, g, b, a, 0.0
    a = -math.expm1(-_lut1(tables.sigma, i, f) * length)
    r, g, b = _lut_rgb(tables.color, i, f)
    return r * a, g * a, b * a, a, 0.0


@njit(inline="always", **_JIT)
def _partial_emission(tables, vf, vb, length):
    """EMISSION's segment with c and σ linear between the end values, nothing absorbed: (C rgb, 0, τ) with
    C = ∫₀ᴰ c·σ = D·(c_f·(σ_f/3 + σ_b/6) + c_b·(σ_f/6 + σ_b/3)) exactly, τ = D·(σ_f + σ_b)/2."""
    sf, rf, gf, bf = _tf_at(tables, vf)
    sb, rb, gb, bb = _tf_at(tables, vb)
    wf = length * (sf / 3.0 + sb / 6.0)
    wb = length * (sf / 6.0 + sb / 3.0)
    return rf * wf + rb * wb, gf * wf + gb * wb, bf * wf + bb * wb, 0.0, 0.5 * (sf + sb) * length


@njit(inline="always", **_JIT)
def _segment_2d(settings, shading, grid, tables, st, v, length):
    """A post-classified segment of a 2D transfer function (core.transfer2d): σ at the sample's value and gradient
    magnitude, colour at its value; (C rgb, opacity, optical depth) as :func:`_post_segment` gives them."""
    g = _gradient_magnitude(shading, grid, st) * tables.voxel_size
    tau = _sigma_2d(tables, v, g) * length
    if settings.mode == M_XRAY:
        return 0.0, 0.0, 0.0, 0.0, tau
    i, f = _tf_pos(tables, v)
    r, gr, b = _lut_rgb(tables.color, i, f)
    if settings.mode == M_EMISSION:
        return r * tau, gr * tau, b * tau, 0.0, tau
    a = -math.expm1(-tau)
    return r * a, gr * a, b * a, a, 0.0


@njit(inline="always", **_JIT)
def _labelled_segment(settings, grid, tables, st, v, length):
    """A post-classified segment of an intensity coloured by its label map (core.labelled): σ and colour at the
    sample's value v, σ times the nearest voxel's label's keep, the colour mixed toward the label's by its weight;
    (C rgb, opacity, optical depth) as :func:`_post_segment` gives them."""
    label = _label_at(grid, st)
    i, f = _tf_pos(tables, v)
    tau = _lut1(tables.sigma, i, f) * length * tables.label_keep[label]
    if settings.mode == M_XRAY:
        return 0.0, 0.0, 0.0, 0.0, tau
    r0, g0, b0 = _lut_rgb(tables.color, i, f)
    w = tables.label_weight[label]
    r = r0 + w * (tables.label_color[label, 0] - r0)
    g = g0 + w * (tables.label_color[label, 1] - g0)
    b = b0 + w * (tables.label_color[label, 2] - b0)
    if settings.mode == M_EMISSION:
        return r * tau, g * tau, b * tau, 0.0, tau
    a = -math.expm1(-tau)
    return r * a, g * a, b * a, a, 0.0


@njit(inline="always", **_JIT)
def _channels_segment(settings, grid, tables, st, length):
    """A multichannel volume's post-classified segment at stencil ``st`` (core.channels' additive model): each
    channel's value through its own tables, σ = Σ σ_c and the emission Σ σ_c·c_c; (C rgb, opacity, optical depth)
    as :func:`_post_segment` gives them (XRAY τ only; EMISSION what it emits; the over modes C = (ε/σ)·α)."""
    sigma = 0.0
    er = 0.0
    eg = 0.0
    eb = 0.0
    n = tables.channel_sigma.shape[1]
    for c in range(grid.channels.shape[0]):
        v = grid.channel_offsets[c] + _interpolate_row(grid.channels, c, grid, st)
        if v != v:
            continue
        i, f = _lut_pos(v, tables.channel_lo[c], tables.channel_scale[c], n)
        s = tables.channel_sigma[c, i] + f * (tables.channel_sigma[c, i + 1] - tables.channel_sigma[c, i])
        col = tables.channel_color
        sigma += s
        er += s * (col[c, i, 0] + f * (col[c, i + 1, 0] - col[c, i, 0]))
        eg += s * (col[c, i, 1] + f * (col[c, i + 1, 1] - col[c, i, 1]))
        eb += s * (col[c, i, 2] + f * (col[c, i + 1, 2] - col[c, i, 2]))
    tau = sigma * length
    if settings.mode == M_XRAY:
        return 0.0, 0.0, 0.0, 0.0, tau
    if settings.mode == M_EMISSION:
        return er * length, eg * length, eb * length, 0.0, tau
    a = -math.expm1(-tau)
    k = a / sigma if sigma > 0.0 else 0.0
    return er * k, eg * k, eb * k, a, 0.0


@njit(inline="always", **_JIT)
def _segment(settings, tables, vf, vb, length):
    """One segment's (C rgb, opacity, optical depth) in the settings' classification: post (of vb, the sample),
    pre-integrated or partially pre-integrated (between the end values vf and vb). EMISSION's C is what the
    segment emits (nothing absorbs); the other modes' is premultiplied by the segment's opacity."""
    if settings.classification == C_POST:
        return _post_segment(tables, settings.mode, settings.step, vb, length)
    if settings.mode == M_EMISSION:
        return _partial_emission(tables, vf, vb, length)  # (EMISSION has no full pre-integration)
    if settings.classification == C_PREINT:
        return _preint_segment(tables, settings.step, vf, vb, length)
    return _partial_piece(tables, vf, vb, length)
