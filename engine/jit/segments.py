"""Classification of one segment: the mean extinction, Moreland–Angel's Ψ, partial and full pre-integration."""

import math

from numba import njit

from .layout import *  # noqa: F403  (the kernel's constants and records)
from .sampling import _lut1, _lut_pos, _lut_rgb, _tf_pos

# -- classification of one segment ------------------------------------------------------------------


@njit(inline="always", **_JIT)
def _mean_sigma(tables, vf, vb):
    """Mean extinction over values linear from vf to vb: (S(vb) − S(vf))/(vb − vf), σ(mid) when close."""
    span = vb - vf
    if abs(span) <= tables.close:
        return math.nan  # caller uses σ(mid)
    s_table = tables.s
    n = s_table.shape[0]
    total = 0.0
    sign = 1.0
    for q in range(2):
        v = vb if q == 0 else vf
        lo = tables.s_lo
        hi = tables.s_hi
        if v < lo:
            s = (v - lo) * tables.sigma_lo
        elif v > hi:
            s = s_table[n - 1] + (v - hi) * tables.sigma_hi
        else:
            i, f = _lut_pos(v, lo, tables.s_scale, n)
            s = _lut1(s_table, i, f)
        total += sign * s
        sign = -1.0
    return total / span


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
def _partial_piece(tables, vf, vb, length):
    """Moreland–Angel segment with linear c and σ between the end values: (C rgb, opacity, optical depth)."""
    sf, rf, gf, bf = _tf_at(tables, vf)
    sb, rb, gb, bb = _tf_at(tables, vb)
    depth = 0.5 * (sf + sb) * length
    zeta = math.exp(-depth)
    psi = _psi(tables.psi, sb * length, sf * length)
    wf = 1.0 - psi
    wb = psi - zeta
    return rf * wf + rb * wb, gf * wf + gb * wb, bf * wf + bb * wb, -math.expm1(-depth), depth


@njit(inline="always", **_JIT)
def _preint_segment(tables, step, vf, vb, length):
    """Pre-integrated segment (core.reference._PreintegratedClassifier): (C rgb, opacity, optical depth); a
    segment of one step reads the full table, a shorter one (the last) sums pieces of the partial form."""
    ms = _mean_sigma(tables, vf, vb)
    if ms != ms:
        i, f = _tf_pos(tables, 0.5 * (vf + vb))
        ms = _lut1(tables.sigma, i, f)
    depth = ms * length
    opacity = -math.expm1(-depth)
    if abs(length - step) <= 1e-9 * step:
        table = tables.preint
        n = table.shape[0]
        scale = tables.preint_scale
        u = min(max((vf - tables.preint_lo) * scale, 0.0), n - 1.0)
        w = min(max((vb - tables.preint_lo) * scale, 0.0), n - 1.0)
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
        pr, pg, pb, pa, _ = _partial_piece(tables, va, vz, piece)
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
    if abs(length - step) <= 1e-9 * step:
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
