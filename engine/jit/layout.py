"""The kernel's layout: numba options, the mode and classification codes (from core/modes.py), and the named
records every compiled function reads (numba passes a namedtuple as a struct: a field is a register or a load,
no index arithmetic and no aliasing with the images the kernel writes).

    Settings  what to compute: mode, classification, skipping, termination, jitter, background, the pass
    Shading   Blinn–Phong, the light, the gradient's scene transform, the iso-surface
    View      the camera (pixel → scene ray) and the scene ↔ index transforms
    Grid      the bricked grid and its address tables
    Cells     the macrocells (min, max, leap codes) and their size in voxels
    Tables    the transfer function's tables and the pre-integration tables
    Ray       one clipped ray in index space (origin, direction, 1/direction), its scene direction, [t0, t1],
              the jitter u
    Dda       the state of a 3D DDA walk over the macrocells (rays.dda_start / dda_next)
    Lights    SHADED's and ISOSURFACE's vectors, constant along a ray (to the light, half vector, to the viewer)

:func:`make` builds a record from keyword values, casting every field to its one type, so that every render
uses the same compiled specialisation.
"""

from collections import namedtuple

import numpy as np

from ...core import march, modes

# fastmath without 'nnan'/'ninf': NaN marks void samples and must survive comparisons.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
_JIT = dict(fastmath=FASTMATH, cache=True, nogil=True, error_model="numpy")

# -- modes and classifications ---------------------------------------------------------------------

MODE_CODES = modes.codes("VOXEL_OPTICS")  # core/modes.py: the codes the OSL shader uses too
M_MIP, M_MINIP, M_AVERAGE, M_XRAY, M_EMISSION, M_EA, M_SHADED, M_SHADOWS, M_ISO = (
    MODE_CODES[name]
    for name in (
        "MIP",
        "MINIP",
        "AVERAGE",
        "XRAY",
        "EMISSION",
        "EMISSION_ABSORPTION",
        "SHADED",
        "SHADOWS",
        "ISOSURFACE",
    )
)
CLASSIFICATION_CODES = {
    name: modes.classification(name).code for name in modes.RENDERER_BY_NAME["VOXEL_OPTICS"].classifications
}
C_POST, C_PREINT, C_PARTIAL = (CLASSIFICATION_CODES[name] for name in ("POST", "PREINTEGRATED", "PARTIAL"))

# -- records ---------------------------------------------------------------------------------------------
# a field is "name" (float64), "name:i" (int64), "name:3" (3 float64, as an array) or "name:a" (an array)


def _record(name, fields, doc):
    names = [field.split(":")[0] for field in fields]
    cls = namedtuple(name, names, module=__name__)
    cls.__doc__ = doc
    cls.KINDS = {field.split(":")[0]: (field.split(":") + ["f"])[1] for field in fields}
    return cls


Settings = _record(
    "Settings",
    [
        "mode:i",
        "classification:i",
        "skip:i",
        "stop_at_extremum:i",
        "jitter:i",
        "seed:i",
        "light_pass:i",
        "chunk:i",
        "step",
        "t_stop",
        "depth_stop",
        "background:3",
        "value_min",
        "value_max",
        "tf2d:i",
    ],
    "What to compute. skip: empty-space skipping; stop_at_extremum: MIP/MINIP end at the volume's max/min "
    "(value_max/value_min); t_stop: over modes end where T <= t_stop; depth_stop: XRAY ends where τ reaches it; "
    "light_pass: 1 for SHADOWS' light pass (items are voxels); chunk: pixels per work item; tf2d: 1 when σ comes "
    "from the 2D table over value × gradient magnitude (core.transfer2d; Tables.opacity2d).",
)
Shading = _record(
    "Shading",
    [
        "epsilon",
        "ambient",
        "diffuse",
        "specular",
        "shininess",
        "shininess_int:i",
        "headlight:i",
        "to_light:3",
        "gradient_to_world:9",
        "iso_value",
        "iso_color:3",
    ],
    "Blinn–Phong k_a, k_d, k_s and the exponent (shininess_int ≥ 0: a whole exponent, −1: use shininess); "
    "epsilon: |∇f| below it has no normal; headlight 1: the light sits at the eye, else to_light (scene "
    "space, unit; the light pass's direction too); gradient_to_world: inv(A) row-major, ∇_world[j] = "
    "Σ_i ∇_index[i]·inv(A)[i, j].",
)
View = _record(
    "View",
    [
        "rotation:9",
        "location:3",
        "pixel_size",
        "fit_px",
        "shift_x",
        "shift_y",
        "clip_start",
        "clip_end",
        "width:i",
        "height:i",
        "perspective:i",
        "world_to_index:12",
        "index_to_world:12",
    ],
    "The camera as core.camera.Camera (rotation row-major, world = R @ camera) and rows 0..2 of the scene → "
    "index and index → scene 4×4 matrices, row-major.",
)
Grid = _record(
    "Grid",
    ["values:a", "ax:a", "ay:a", "az:a", "offset", "nearest:i", "channels:a", "channel_offsets:a", "labels:a"],
    "The stored grid in bricks (kernel.to_bricks) and its address tables (kernel.address_tables): voxel "
    "(i, j, k) is values[ax[i + 1] + ay[j + 1] + az[k + 1]]; value = stored + offset; nearest 1: sampled at the "
    "nearest voxel (label maps), else trilinearly. A multichannel volume (core.channels): channels (C, n) float32, "
    "each row a visible channel laid out as values, value = channels[c, …] + channel_offsets[c]; (0, 1) for one "
    "field. An intensity coloured by its label map (core.labelled): labels float32 (n,), each voxel's label index "
    "laid out as values, sampled nearest; (1,) for none.",
)
Cells = _record(
    "Cells",
    ["minimum:a", "maximum:a", "leap:a", "sx:i", "sy:i", "sz:i"],
    "Macrocells: min/max of the values each can see, leap codes (kernel.leap_codes), size in voxels.",
)
Tables = _record(
    "Tables",
    [
        "color:a",
        "sigma:a",
        "step_rgba:a",
        "lo",
        "scale",
        "preint:a",
        "node_color:a",
        "node_sigma:a",
        "node_lo",
        "node_scale",
        "s:a",
        "psi:a",
        "pieces:i",
        "channel_color:a",
        "channel_sigma:a",
        "channel_lo:a",
        "channel_scale:a",
        "opacity2d:a",
        "lo2d",
        "scale2d",
        "gscale2d",
        "voxel_size",
        "label_color:a",
        "label_keep:a",
        "label_weight:a",
    ],
    "The transfer function's tables (colour, σ, one step's premultiplied RGBA; node i at lo + i/scale); what "
    "full pre-integration reads, all on one sampling of the transfer function (core.preintegrate."
    "SampledTransferFunction): its table (preint), its nodes (node_color, node_sigma at node_lo + i/node_scale) "
    "and the integral S of σ at them (s); Ψ's table; the pieces of a pre-integrated segment "
    "shorter than a step; a multichannel volume's tables per channel (colour (C, n, 3), σ (C, n), node i of "
    "channel c at channel_lo[c] + i/channel_scale[c]); a 2D transfer function's σ (nv, ng) per scene unit, node "
    "(i, j) at value lo2d + i/scale2d and gradient magnitude j/gscale2d (value units per voxel: |∇f| in scene "
    "units × voxel_size); a label map's colour (L, 3), keep (L,: 1 drawn, 0 cut away) and colour weight (L,: the "
    "strength k where the label recolours, 0 where the intensity's colour stays) per label index (core.labelled).",
)
Ray = namedtuple("Ray", "ox oy oz dx dy dz rx ry rz wx wy wz t0 t1 u", module=__name__)
Ray.__doc__ = (
    "A clipped ray: index-space origin o and direction d, r = 1/d per axis (0 where d = 0), the scene-space "
    "direction w, the kept interval [t0, t1] and the jitter u of the step grid."
)
Dda = namedtuple("Dda", "cx cy cz tx ty tz step_x step_y step_z dt_x dt_y dt_z", module=__name__)
Dda.__doc__ = (
    "A 3D DDA over the macrocells (Amanatides & Woo; pbrt's DDAMajorantIterator): the cell (cx, cy, cz), the "
    "t at which the ray crosses into the next cell along each axis, the cell step and the t between two "
    "boundaries along each axis."
)
Lights = namedtuple("Lights", "lx ly lz hx hy hz vx vy vz", module=__name__)
Lights.__doc__ = "Scene-space unit vectors constant along a ray: to the light l, the half vector h, to the viewer v."


def make(cls, **values):
    """A ``cls`` record from keyword values (missing ones 0), each cast to its field's type."""
    fields = {}
    for name, kind in cls.KINDS.items():
        value = values.pop(name, 0)
        if kind == "a":
            fields[name] = value
        elif kind == "i":
            fields[name] = int(value)
        elif kind == "f":
            fields[name] = float(value)
        else:  # (an array, not a tuple: numba's parallel loops take no tuple inside a record)
            flat = np.broadcast_to(np.asarray(value, dtype=np.float64), (int(kind),))
            fields[name] = np.array(flat, dtype=np.float64)
    if values:
        raise TypeError(f"{cls.__name__} has no field(s) {sorted(values)}")
    return cls(**fields)


_STEP_TOL = march.STEP_TOLERANCE
DENSE = 128
"""Leap codes at or above it mark non-empty cells (kernel.leap_codes)."""

__all__ = [
    name
    for name in list(globals())
    if name.isupper() or name in ("_JIT", "_STEP_TOL", "Settings", "Shading", "View", "Grid", "Cells", "Tables")
] + ["Ray", "Dda", "Lights", "make"]
"""Every constant, _JIT, _STEP_TOL and the records: what the kernel's modules import with *."""
