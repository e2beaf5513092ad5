"""Optical models of direct volume rendering: opacity/extinction conversion, phase functions, compositing steps.

One definition of each quantity lives here; the reference renderer, the node builders and the
compiled engine use (or are checked against) these functions.

Units: an opacity α is given *per reference length* Δ0 (``reference_length``); extinction σ is
per unit of length (``extinction_per_unit``), in whatever length unit the caller uses for Δ0
and the step Δ (``step``). All results are float64.
"""

import numpy as np

ALPHA_MAX = 1.0 - 1e-6
"""Opacities are clamped to [0, ALPHA_MAX] before converting to extinction (finite σ)."""


def extinction_from_opacity(alpha, reference_length):
    """Extinction per unit length σ = −ln(1−α)/Δ0 of opacity ``alpha`` given per ``reference_length`` Δ0.

    ``alpha`` is clamped to [0, 1 − 1e-6]. Accepts floats or arrays; returns float64.
    """
    alpha = np.clip(np.asarray(alpha, dtype=np.float64), 0.0, ALPHA_MAX)
    return -np.log1p(-alpha) / float(reference_length)


def opacity_for_step(alpha, step, reference_length):
    """Opacity α′ = 1 − (1−α)^(Δ/Δ0) of a step of length ``step`` Δ, for opacity ``alpha`` per ``reference_length`` Δ0.

    Computed as −expm1(log1p(−α)·Δ/Δ0); ``alpha`` is clamped to [0, 1 − 1e-6]. Returns float64.
    """
    alpha = np.clip(np.asarray(alpha, dtype=np.float64), 0.0, ALPHA_MAX)
    return -np.expm1(np.log1p(-alpha) * (float(step) / float(reference_length)))


def opacity_from_extinction(extinction_per_unit, step):
    """Opacity 1 − exp(−σΔ) of a step of length ``step`` Δ through extinction ``extinction_per_unit`` σ."""
    sigma = np.asarray(extinction_per_unit, dtype=np.float64)
    return -np.expm1(-sigma * step)


# --- Optical models -----------------------------------------------------------------------------

# The modes themselves are defined once, in core/modes.py.


def step_emission_absorption(color, extinction_per_unit, step):
    """Premultiplied colour and opacity of a step of length ``step`` with constant colour and extinction.

    The exact segment integral for constant c and σ: colour c·(1 − e^(−σΔ)), opacity 1 − e^(−σΔ).
    ``color`` may carry a trailing channel axis (…, 3) against ``extinction_per_unit`` shaped (…).
    Returns (premultiplied_color, opacity).
    """
    opacity = opacity_from_extinction(extinction_per_unit, step)
    color = np.asarray(color, dtype=np.float64)
    if color.ndim > np.ndim(opacity):
        return color * opacity[..., None], opacity
    return color * opacity, opacity


# --- Phase functions ----------------------------------------------------------------------------
#
# Convention for every phase function below: ``cos_theta`` is the cosine of the scattering angle
# θ between the direction the light was travelling *before* scattering (the incoming propagation
# direction) and the direction it travels *after* (the outgoing propagation direction, e.g.
# toward the viewer). θ = 0 (cos θ = 1) means no deflection: forward scattering. Asymmetry
# parameters g > 0 and k > 0 scatter forward. Every function is normalised over the sphere,
# ∫ p dω = 1, and has units of 1/steradian. Note that PBRT-style code measures θ between two
# directions both pointing *away* from the scattering point, which flips the sign of cos θ.

_INV_4PI = 1.0 / (4.0 * np.pi)


def phase_isotropic(cos_theta):
    """Isotropic phase function 1/(4π) (same shape as ``cos_theta``)."""
    return np.full(np.shape(cos_theta), _INV_4PI)


def phase_rayleigh(cos_theta):
    """Rayleigh phase function 3/(16π)·(1 + cos²θ) (small particles, air molecules)."""
    mu = np.asarray(cos_theta, dtype=np.float64)
    return 3.0 / (16.0 * np.pi) * (1.0 + mu * mu)


def phase_mie_hazy(cos_theta):
    """Hazy Mie approximation (Nishita et al.; Jensen 2001): (1/4π)·(1/2 + 9/2·((1 + cos θ)/2)^8)."""
    mu = np.asarray(cos_theta, dtype=np.float64)
    return _INV_4PI * (0.5 + 4.5 * (0.5 * (1.0 + mu)) ** 8)


def phase_mie_murky(cos_theta):
    """Murky Mie approximation of Nishita et al. (1987), as the seed chapter gives it, normalised:
    (1/4π)·(33/83)·(1 + 50·((1 + cos θ)/2)^32), forward/back ratio 51.

    Jensen (2001) prints the murky form as (1/4π)·(1/2 + 33/2·((1 + cos θ)/2)^32): normalised too, but a
    different lobe (forward/back ratio 34), not a normalisation of Nishita's. The hazy form needs no such
    choice: Nishita's 1 + 9·((1 + cos θ)/2)^8 normalised is Jensen's (1/2 + 9/2·…) exactly.
    """
    mu = np.asarray(cos_theta, dtype=np.float64)
    return _INV_4PI * (33.0 / 83.0) * (1.0 + 50.0 * (0.5 * (1.0 + mu)) ** 32)


def phase_henyey_greenstein(cos_theta, g):
    """Henyey–Greenstein phase function (1 − g²) / (4π·(1 + g² − 2g·cos θ)^(3/2)), −1 < g < 1.

    g is the mean cosine of the scattering angle: g > 0 forward, g = 0 isotropic.
    """
    mu = np.asarray(cos_theta, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    return _INV_4PI * (1.0 - g * g) / (1.0 + g * g - 2.0 * g * mu) ** 1.5


def schlick_k_from_g(g):
    """Schlick parameter k ≈ 1.55·g − 0.55·g³ that best mimics Henyey–Greenstein(g)."""
    g = np.asarray(g, dtype=np.float64)
    return 1.55 * g - 0.55 * g**3


def phase_schlick(cos_theta, k):
    """Schlick's phase function (1 − k²) / (4π·(1 − k·cos θ)²), −1 < k < 1; k > 0 forward.

    A cheap stand-in for Henyey–Greenstein with k = schlick_k_from_g(g).
    """
    mu = np.asarray(cos_theta, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    return _INV_4PI * (1.0 - k * k) / (1.0 - k * mu) ** 2


PHASE_FUNCTIONS = {
    "ISOTROPIC": phase_isotropic,
    "RAYLEIGH": phase_rayleigh,
    "MIE_HAZY": phase_mie_hazy,
    "MIE_MURKY": phase_mie_murky,
    "HENYEY_GREENSTEIN": phase_henyey_greenstein,
    "SCHLICK": phase_schlick,
}
"""Phase functions by name; HENYEY_GREENSTEIN takes g and SCHLICK takes k after cos θ."""


def phase_value(name, cos_theta, anisotropy=0.0):
    """p(cos θ) of the phase function ``name`` (PHASE_FUNCTIONS): ``anisotropy`` is Henyey–Greenstein's g and
    sets Schlick's k = schlick_k_from_g(g); the others have no parameter. cos θ is between the direction the
    light travels and the direction it scatters to."""
    if name not in PHASE_FUNCTIONS:
        raise ValueError(f"phase function must be one of {', '.join(PHASE_FUNCTIONS)}, found {name!r}")
    g = float(anisotropy)
    if not -1.0 < g < 1.0:
        raise ValueError(f"anisotropy must lie in (-1, 1), found {g}")
    if name == "HENYEY_GREENSTEIN":
        return phase_henyey_greenstein(cos_theta, g)
    if name == "SCHLICK":
        return phase_schlick(cos_theta, schlick_k_from_g(g))
    return PHASE_FUNCTIONS[name](cos_theta)
