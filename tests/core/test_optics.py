"""Tests of core.optics: opacity/extinction conversion, compositing steps and phase-function normalisation."""

import math

import numpy as np
import pytest

from voxel_optics.core import composite, optics


def sphere_quadrature(intervals=400, order=20):
    """Nodes μ = cos θ and weights (including 2π) for ∫ f dω of an axially symmetric f."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(-1.0, 1.0, intervals + 1)
    lo, hi = edges[:-1, None], edges[1:, None]
    mu = (0.5 * (hi - lo) * (x + 1.0) + lo).ravel()
    weights = (0.5 * (hi - lo) * w).ravel() * 2.0 * np.pi
    return mu, weights


MU, WEIGHTS = sphere_quadrature()

PHASES = [
    ("isotropic", optics.phase_isotropic),
    ("rayleigh", optics.phase_rayleigh),
    ("mie_hazy", optics.phase_mie_hazy),
    ("mie_murky", optics.phase_mie_murky),
    ("hg_0", lambda mu: optics.phase_henyey_greenstein(mu, 0.0)),
    ("hg_0.5", lambda mu: optics.phase_henyey_greenstein(mu, 0.5)),
    ("hg_0.9", lambda mu: optics.phase_henyey_greenstein(mu, 0.9)),
    ("hg_-0.7", lambda mu: optics.phase_henyey_greenstein(mu, -0.7)),
    ("schlick_0.8", lambda mu: optics.phase_schlick(mu, 0.8)),
    ("schlick_-0.4", lambda mu: optics.phase_schlick(mu, -0.4)),
]


# --- conversions ---------------------------------------------------------------------------


def test_extinction_from_opacity_values():
    assert optics.extinction_from_opacity(0.5, 1.0) == pytest.approx(math.log(2.0), rel=1e-15)
    assert optics.extinction_from_opacity(0.5, 2.0) == pytest.approx(math.log(2.0) / 2.0, rel=1e-15)
    assert optics.extinction_from_opacity(0.0, 1.0) == 0.0
    sigma = optics.extinction_from_opacity(np.array([0.0, 0.3, 1.0, 1.5, -0.2]), 0.5)
    assert sigma.dtype == np.float64
    assert np.all(np.isfinite(sigma))
    assert sigma[2] == pytest.approx(-math.log(1e-6) / 0.5)
    assert sigma[3] == sigma[2] and sigma[4] == 0.0


def test_small_opacity_keeps_precision():
    alpha = 1e-12
    assert optics.extinction_from_opacity(alpha, 1.0) == pytest.approx(alpha, rel=1e-11)
    assert optics.opacity_for_step(alpha, 0.25, 1.0) == pytest.approx(0.25 * alpha, rel=1e-11)
    assert optics.opacity_from_extinction(1e-14, 3.0) == pytest.approx(3e-14, rel=1e-12)


def test_round_trip():
    alpha = np.linspace(0.0, 0.999, 101)
    for reference_length in (0.1, 1.0, 7.0):
        sigma = optics.extinction_from_opacity(alpha, reference_length)
        np.testing.assert_allclose(
            optics.opacity_from_extinction(sigma, reference_length), alpha, rtol=1e-12, atol=1e-15
        )
        np.testing.assert_allclose(
            optics.opacity_for_step(alpha, reference_length, reference_length), alpha, rtol=1e-12, atol=1e-15
        )


def test_opacity_for_step_matches_power_law_and_extinction():
    alpha, step, reference_length = 0.37, 0.3, 0.8
    expected = 1.0 - (1.0 - alpha) ** (step / reference_length)
    assert optics.opacity_for_step(alpha, step, reference_length) == pytest.approx(expected, rel=1e-14)
    sigma = optics.extinction_from_opacity(alpha, reference_length)
    assert optics.opacity_from_extinction(sigma, step) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("substeps", [1, 2, 7, 100])
def test_step_invariance_of_compositing(substeps):
    """N sub-steps of α′(Δ/N), composited front to back by core.composite.Over, give the opacity (and colour)
    of one step Δ."""
    alpha = np.array([0.05, 0.4, 0.9, 0.999])
    reference_length, step = 0.5, 2.0
    color = np.array([[0.2, 0.5, 1.0]] * alpha.size)
    sub_alpha = optics.opacity_for_step(alpha, step / substeps, reference_length)
    sub_depth = optics.extinction_from_opacity(alpha, reference_length) * (step / substeps)
    rows = np.arange(alpha.size)
    over = composite.Over(alpha.size)
    for _ in range(substeps):
        over.add(rows, color * sub_alpha[:, None], sub_depth)
    radiance, opacity = over.finish(np.zeros(3))
    one_step = optics.opacity_for_step(alpha, step, reference_length)
    np.testing.assert_allclose(opacity, one_step, rtol=1e-12)
    premultiplied, step_opacity = optics.step_emission_absorption(
        color, optics.extinction_from_opacity(alpha, reference_length), step
    )
    np.testing.assert_allclose(step_opacity, one_step, rtol=1e-12)
    np.testing.assert_allclose(radiance, premultiplied, rtol=1e-12)


def test_xray_and_emission_steps():
    sigma, length, n = 0.8, 3.0, 50
    rows = np.arange(1)
    absorption, emission = composite.Absorption(1), composite.Emission(1)
    color = np.array([[1.0, 0.5, 0.0]])
    for _ in range(n):
        absorption.add(rows, np.array([sigma * length / n]))
        emission.add(rows, color * (sigma * length / n), np.array([sigma * length / n]))
    transmittance, _ = absorption.finish(np.zeros(3))
    radiance, _ = emission.finish(np.zeros(3))
    assert transmittance[0, 0] == pytest.approx(math.exp(-sigma * length), rel=1e-13)
    np.testing.assert_allclose(radiance[0], np.array([1.0, 0.5, 0.0]) * sigma * length, rtol=1e-13)


def test_max_and_min_steps():
    values = np.array([[0.1, 0.7, 0.3], [0.5, 0.2, np.nan]])
    rows = np.arange(2)
    largest, smallest = composite.Extremum(2, largest=True), composite.Extremum(2, largest=False)
    for k in range(3):
        largest.add(rows, values[:, k])
        smallest.add(rows, values[:, k])
    np.testing.assert_array_equal(largest.value, [0.7, 0.5])  # (NaN is void)
    np.testing.assert_array_equal(smallest.value, [0.1, 0.2])


# --- phase functions ----------------------------------------------------------------------


@pytest.mark.parametrize("name, phase", PHASES, ids=[name for name, _ in PHASES])
def test_phase_normalised(name, phase):
    assert np.sum(WEIGHTS * phase(MU)) == pytest.approx(1.0, abs=1e-12)
    assert np.all(phase(MU) >= 0.0)


@pytest.mark.parametrize("g", [-0.8, -0.3, 0.0, 0.4, 0.9])
def test_henyey_greenstein_mean_cosine_is_g(g):
    assert np.sum(WEIGHTS * MU * optics.phase_henyey_greenstein(MU, g)) == pytest.approx(g, abs=1e-12)


def test_mie_lobes_have_nishitas_forward_to_back_ratios():
    """Nishita et al.'s hazy 1 + 9·x⁸ and murky 1 + 50·x³² (x = (1 + cos θ)/2), normalised: forward/back 10 and 51
    (the murky form once followed Jensen's 1/2 + 33/2·x³², a different lobe with ratio 34)."""
    assert optics.phase_mie_hazy(1.0) / optics.phase_mie_hazy(-1.0) == pytest.approx(10.0, rel=1e-14)
    assert optics.phase_mie_murky(1.0) / optics.phase_mie_murky(-1.0) == pytest.approx(51.0, rel=1e-14)


def test_sign_convention_forward():
    forward, backward = 1.0, -1.0
    assert optics.phase_henyey_greenstein(forward, 0.6) > optics.phase_henyey_greenstein(backward, 0.6)
    assert optics.phase_schlick(forward, 0.6) > optics.phase_schlick(backward, 0.6)
    assert optics.phase_mie_hazy(forward) > optics.phase_mie_hazy(backward)
    assert optics.phase_mie_murky(forward) > optics.phase_mie_hazy(forward)
    assert optics.phase_rayleigh(forward) == optics.phase_rayleigh(backward)
    assert optics.phase_rayleigh(0.0) == pytest.approx(3.0 / (16.0 * math.pi))
    np.testing.assert_allclose(optics.phase_henyey_greenstein(MU, 0.0), optics.phase_isotropic(MU), rtol=1e-15)


@pytest.mark.parametrize("g", [-0.5, 0.3, 0.6, 0.9])
def test_schlick_mapping_approximates_henyey_greenstein(g):
    k = optics.schlick_k_from_g(g)
    assert k == pytest.approx(1.55 * g - 0.55 * g**3)
    mean_cosine = np.sum(WEIGHTS * MU * optics.phase_schlick(MU, k))
    assert abs(mean_cosine - g) < 0.1 and np.sign(mean_cosine) == np.sign(g)


def test_phase_registry():
    assert set(optics.PHASE_FUNCTIONS) == {
        "ISOTROPIC",
        "RAYLEIGH",
        "MIE_HAZY",
        "MIE_MURKY",
        "HENYEY_GREENSTEIN",
        "SCHLICK",
    }
    assert optics.PHASE_FUNCTIONS["HENYEY_GREENSTEIN"](0.2, 0.5) == optics.phase_henyey_greenstein(0.2, 0.5)
