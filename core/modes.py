"""The one definition of the optical modes, the classifications and the renderers that offer them.

Every list of modes elsewhere is derived from here: the reference renderer's and the kernel's mode codes, the
OSL shader's ``MODE_*``/``CLASSIFY_*`` defines (:func:`osl_defines`), the node builders' native modes, the
RenderSpec's validation and the UI's enums. docs/CONVENTIONS.md, "Optical models", says what each computes.

A mode's *kind*:

  PROJECTION  a statistic of the values along the ray (MIP, MinIP, average): no colour integral.
  OPTICAL     an optical model, colour and opacity integrated front to back (X-ray … shadows, lit).
  SURFACE     the first crossing of an iso value, shaded (isosurface).

Classifications are spelled one way, upper case (as Blender's enums and the RenderSpec spell them).
"""

from dataclasses import dataclass
from typing import Optional, Tuple

from . import march, preintegrate

PROJECTION, OPTICAL, SURFACE = "PROJECTION", "OPTICAL", "SURFACE"


@dataclass(frozen=True)
class Mode:
    name: str
    label: str
    description: str
    kind: str
    code: Optional[int]
    """The kernel's and the OSL shader's code; None for LIT, which Blender's volumes render, and the engine and
    the reference as SHADOWS with single scattering (core.reference.lit_from_shadows)."""
    terminates_early: bool = False
    """Opacity accumulates, so a ray may stop once it is (nearly) opaque."""
    needs_gradient: bool = False
    needs_light: bool = False
    """Reads a light: a light grid (SHADOWS) or Blender's lights (LIT)."""

    @property
    def optical(self):
        return self.kind == OPTICAL


@dataclass(frozen=True)
class Classification:
    name: str
    label: str
    description: str
    code: Optional[int]
    """The kernel's and the OSL shader's code; None where classification happens before the render (PRE)."""


MODES = (
    Mode(
        "EMISSION_ABSORPTION",
        "Emission–Absorption",
        "Standard DVR: emission = colour × extinction, absorption, no scattering",
        OPTICAL,
        5,
        terminates_early=True,
    ),
    Mode("XRAY", "X-Ray", "Absorption only against a white back-light, like film", OPTICAL, 3, terminates_early=True),
    Mode("EMISSION", "Emission", "Emission only, additive", OPTICAL, 4),
    Mode(
        "LIT",
        "Lit",
        "Light scattered by the volume (albedo = colour) with a phase function: Cycles and EEVEE scatter the "
        "scene's lights many times, the engine a sun (or a headlight) once",
        OPTICAL,
        None,
        needs_light=True,
    ),
    Mode("MIP", "Maximum Intensity", "Maximum intensity projection", PROJECTION, 0),
    Mode("MINIP", "Minimum Intensity", "Minimum intensity projection", PROJECTION, 1),
    Mode("AVERAGE", "Average Intensity", "Average intensity projection", PROJECTION, 2),
    Mode(
        "SHADED",
        "Shaded",
        "Emission–absorption with gradient shading",
        OPTICAL,
        6,
        terminates_early=True,
        needs_gradient=True,
    ),
    Mode("ISOSURFACE", "Isosurface", "First hit of an iso value, gradient shaded", SURFACE, 8, needs_gradient=True),
    Mode(
        "SHADOWS",
        "Shadows",
        "Emission–absorption lit through a light volume (two passes; Voxel Optics engine)",
        OPTICAL,
        7,
        terminates_early=True,
        needs_light=True,
    ),
)
"""In the UI's order."""
BY_NAME = {mode.name: mode for mode in MODES}

CLASSIFICATIONS = (
    Classification("POST", "Post-classification", "Interpolate the value, then classify (default)", 0),
    Classification("PRE", "Pre-classification", "Classify voxels, then interpolate colour and opacity", None),
    Classification(
        "PREINTEGRATED", "Pre-integrated", "Exact segment integrals from a full table (OSL, Voxel Optics engine)", 1
    ),
    Classification(
        "PARTIAL",
        "Partial Pre-integration",
        "Moreland–Angel Ψ table, independent of the TF (OSL, Voxel Optics engine)",
        2,
    ),
)
CLASSIFICATION_BY_NAME = {c.name: c for c in CLASSIFICATIONS}


@dataclass(frozen=True)
class Renderer:
    """What one renderer offers (the Blender side registers how it applies them: adapter/backends.py)."""

    name: str
    label: str
    description: str
    modes: Tuple[str, ...]
    classifications: Tuple[str, ...]
    phases: Tuple[str, ...] = ()
    """The phase functions LIT scatters with (Blender's Volume Scatter; the engine's core.optics ones)."""


BLENDER_PHASES = ("HENYEY_GREENSTEIN", "FOURNIER_FORAND", "DRAINE", "RAYLEIGH", "MIE")
"""Volume Scatter's phase functions (4.3+; 4.2 has Henyey–Greenstein only: compat.set_scatter_phase)."""

RENDERERS = (
    Renderer(
        "CYCLES",
        "Cycles",
        "Cycles' own volume ray marching",
        ("EMISSION_ABSORPTION", "XRAY", "EMISSION", "LIT"),
        ("POST", "PRE"),
        BLENDER_PHASES,
    ),
    Renderer(
        "EEVEE",
        "EEVEE",
        "EEVEE's view-aligned volume slicing",
        ("EMISSION_ABSORPTION", "XRAY", "EMISSION", "LIT"),
        ("POST", "PRE"),
        BLENDER_PHASES,
    ),
    Renderer(
        "OSL",
        "Cycles OSL Ray-Marcher",
        "A shader that marches the ray itself: exact MIP, pre-integration (CPU/OptiX)",
        ("EMISSION_ABSORPTION", "XRAY", "EMISSION", "MIP", "MINIP", "AVERAGE", "SHADED", "ISOSURFACE"),
        ("POST", "PREINTEGRATED", "PARTIAL"),
    ),
    Renderer(
        "VOXEL_OPTICS",
        "Voxel Optics Engine",
        "The extension's own compiled ray caster: every mode, fastest",
        (
            "EMISSION_ABSORPTION",
            "XRAY",
            "EMISSION",
            "MIP",
            "MINIP",
            "AVERAGE",
            "SHADED",
            "ISOSURFACE",
            "SHADOWS",
            "LIT",
        ),
        ("POST", "PREINTEGRATED", "PARTIAL"),
        ("HENYEY_GREENSTEIN", "RAYLEIGH", "SCHLICK", "MIE_HAZY", "MIE_MURKY"),
    ),
)
RENDERER_BY_NAME = {renderer.name: renderer for renderer in RENDERERS}
PHASES = tuple(dict.fromkeys(p for renderer in RENDERERS for p in renderer.phases))
"""Every phase function some renderer scatters with, Blender's first: the UI's and the spec's choices."""


@dataclass(frozen=True)
class Method:
    """One way through the grid (the classic DVR chapter's): which renderers take it, and for which modes."""

    name: str
    label: str
    description: str
    renderers: Tuple[str, ...]
    modes: Optional[Tuple[str, ...]] = None
    """The modes it renders (None: every mode of its renderers)."""
    classifications: Optional[Tuple[str, ...]] = None
    """The classifications it takes (None: every one of its renderers)."""
    one_intensity: bool = False
    """Renders one intensity with a 1D transfer function only (no channels, labels or 2D functions)."""


METHOD_MODES = ("EMISSION_ABSORPTION", "XRAY", "EMISSION", "MIP", "MINIP")
METHODS = (
    Method("AUTO", "Automatic", "The renderer's own method: ray casting, EEVEE's froxel volumes", ()),
    Method(
        "RAY_CASTING",
        "Ray Casting",
        "Sample along each pixel's ray (every mode)",
        ("VOXEL_OPTICS", "OSL", "CYCLES"),
    ),
    Method(
        "SHEAR_WARP",
        "Shear-Warp",
        "Composite the slices across the axis nearest the view into a sheared image, then warp it to the pixels "
        "(Lacroute & Levoy)",
        ("VOXEL_OPTICS",),
        METHOD_MODES,
        ("POST",),
        True,
    ),
    Method(
        "SPLATTING",
        "Splatting",
        "Throw each visible voxel as a Gaussian footprint, one sheet buffer per slice (Westover)",
        ("VOXEL_OPTICS",),
        METHOD_MODES,
        ("POST",),
        True,
    ),
    Method("VOLUME", "Volume", "EEVEE's own view-aligned froxel volumes", ("EEVEE",)),
)
METHOD_BY_NAME = {m.name: m for m in METHODS}
DEFAULT_METHOD = {"VOXEL_OPTICS": "RAY_CASTING", "OSL": "RAY_CASTING", "CYCLES": "RAY_CASTING", "EEVEE": "VOLUME"}
"""What AUTO means for each renderer (today's behaviour)."""


def method(name):
    """The Method called ``name``, or a ValueError naming the methods there are."""
    try:
        return METHOD_BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}: expected one of {', '.join(METHOD_BY_NAME)}") from None


def method_used(renderer, name):
    """The method a renderer uses for ``name`` (AUTO: its default)."""
    return DEFAULT_METHOD[renderer] if name == "AUTO" else name


def methods_of(renderer, mode=None):
    """The method names a renderer takes (for ``mode``, when given), AUTO first."""
    return tuple(
        m.name
        for m in METHODS
        if m.name == "AUTO" or (renderer in m.renderers and (mode is None or m.modes is None or mode in m.modes))
    )


def check_method(renderer, mode, name):
    """A ValueError saying what is offered when ``renderer`` cannot render ``mode`` by method ``name``."""
    chosen = method(name)
    if name == "AUTO":
        return
    label = RENDERER_BY_NAME[renderer].label
    if renderer not in chosen.renderers:
        offered = ", ".join(methods_of(renderer))
        raise ValueError(f"{label} does not render by {chosen.label}: its methods are {offered}")
    if chosen.modes is not None and mode not in chosen.modes:
        raise ValueError(f"{chosen.label} renders {', '.join(chosen.modes)}, not {mode}: use Ray Casting for {mode}")


def check_method_classification(renderer, name, classification):
    """A ValueError when the method ``renderer`` uses for ``name`` does not take ``classification``."""
    chosen = method(method_used(renderer, name))
    if chosen.classifications is not None and classification not in chosen.classifications:
        raise ValueError(
            f"{chosen.label} classifies as it goes (post-classified slices, pre-classified splats): classification "
            f"must be Post, found {classification.title()}"
        )


def names(kind=None, renderer=None, marched=None, terminating=None):
    """Mode names in the registry's order, filtered: by kind, by a renderer's modes, by whether our own
    marchers (kernel, OSL, reference) render them (``marched``: code is not None), by early termination."""
    offered = RENDERER_BY_NAME[renderer].modes if renderer else None
    return tuple(
        m.name
        for m in MODES
        if (kind is None or m.kind == kind)
        and (offered is None or m.name in offered)
        and (marched is None or (m.code is not None) == marched)
        and (terminating is None or m.terminates_early == terminating)
    )


def codes(renderer=None):
    """{mode name: code} of the modes our marchers render (a renderer's only, when given)."""
    return {name: BY_NAME[name].code for name in names(renderer=renderer, marched=True)}


def mode(name):
    """The Mode called ``name``, or a ValueError naming the modes there are."""
    try:
        return BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown mode {name!r}: expected one of {', '.join(BY_NAME)}") from None


def classification(name):
    """The Classification called ``name``, or a ValueError naming the ones there are."""
    try:
        return CLASSIFICATION_BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown classification {name!r}: expected one of {', '.join(CLASSIFICATION_BY_NAME)}"
        ) from None


def enum_items(records):
    """Blender EnumProperty items (identifier, label, description) of modes, classifications or renderers."""
    return [(r.name, r.label, r.description) for r in records]


def osl_defines():
    """The OSL shader's ``#define MODE_<NAME> <code>`` and ``CLASSIFY_<NAME> <code>`` lines, and the numbers it
    shares with the other marchers (STEP_TOLERANCE, PREINTEGRATION_PIECES)."""
    lines = [f"#define MODE_{name} {code}" for name, code in codes().items()]
    lines += [f"#define CLASSIFY_{c.name} {c.code}" for c in CLASSIFICATIONS if c.code is not None]
    lines += [f"#define STEP_TOLERANCE {march.STEP_TOLERANCE!r}"]
    lines += [f"#define PREINTEGRATION_PIECES {preintegrate.PREINTEGRATION_PIECES}"]
    return "\n".join(lines) + "\n"
