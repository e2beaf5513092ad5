"""The reference renderer: a numpy float64 ray caster giving the ground-truth image of a scene (shear-warp and
splatting are the engine's: engine/methods.py).

``render`` takes what a Blender render sees — the value grid, its index→scene matrix
(``diag(s, s, s, 1) @ affine``), a TransferFunction, a core.camera.Camera, cutting planes and
an optical mode — and returns the image every Blender path is checked against. Rays are walked
by core.march and composited by core.composite; this module classifies samples and wires the
two together.

Conventions (docs/CONVENTIONS.md): the volume is its box of voxel cells (index −0.5 … n − 0.5),
values are trilinearly interpolated in index space with clamp-to-edge, a ray starts at
max(box entry, the camera's near plane, cutting planes) — so a camera inside the volume works —
and ends at min(box exit, far plane, cutting planes).

Lengths. ``voxel_size`` is the mean voxel spacing in scene units (mean length of the columns of
``index_to_world[:3, :3]``) unless given. The step is Δ = ``step_voxels`` × voxel_size scene
units along every ray whatever its direction; the transfer function's opacity α is per
Δ0 = ``tf.unit_distance_voxels`` × voxel_size, so σ = −ln(1 − α)/Δ0 per scene unit.

Classification of a segment (see core.march for the segments):

- ``'POST'``: sample the value v at the segment midpoint, then c = tf.color(v),
  σ = tf.extinction(v); the segment brings C_k = c·(1 − e^(−σΔ_k)) and τ_k = σΔ_k.
- ``'PRE'``: classify the voxels first — grids σ_voxel and e_voxel = c·σ (emission) —
  interpolate both at the midpoint, c = e/σ (0 where σ = 0). A non-finite voxel is empty (σ = 0).
- ``'PREINTEGRATED'``: sample v at both segment ends, value assumed linear in between, and the
  transfer function as core.preintegrate.sampled_tf samples it (``preintegration_table_size``
  nodes over the TF's and the data's range, c and σ linear between nodes) for everything: τ_k =
  Δ_k × the mean σ over [v_f, v_b] (exact for that function, no cutoff as v_b → v_f); C_k by
  Moreland–Angel (exact) when v_f and v_b lie in one cell of the nodes, else from its full table
  (segments of length Δ) or, for the first, jittered, and the last, truncated, segments, on 32
  sub-pieces with Ψ; EMISSION takes ∫ c σ ds = Δ_k × the mean of c·σ. Empty-space skipping asks
  the same function whether a macrocell's [min, max] can have opacity.

Void samples (a NaN or infinite voxel in the trilinear stencil) are empty: no colour, no
opacity, not counted by MIP/MINIP/AVERAGE. MIP, MINIP, AVERAGE and ISOSURFACE classify a
single value per ray and ignore ``classification``.

Shading (SHADED, ISOSURFACE): the index-space gradient (central differences on the grid,
trilinearly interpolated) is mapped to scene space by ∇f = A^(−T)·∇_index f (A =
``index_to_world[:3, :3]``); n = −∇f/|∇f| where |∇f| > ε, else n = 0 (core.composite.ShadingParams).
SHADED shades every segment: C_k ← C_k·(k_a + k_d·max(0, n·l)) + k_s·max(0, n·h)^p·α′_k, with
one-sided lighting. ISOSURFACE uses two-sided lighting (n flipped toward the viewer) and colour
tf.color(iso_value): P = c·(k_a + k_d·max(0, n·l)) + k_s·max(0, n·h)^p.

Light. ``light_direction`` is the direction the light *travels* in scene space (a Blender Sun's
local −Z); l = −light_direction. None means a headlight: l = v = −(ray direction) for SHADED and
ISOSURFACE, and light travelling along the camera's view axis for SHADOWS.

SHADOWS (two passes): first T_light at every voxel centre, exp(−∫σ) from the voxel toward the
light to the edge of the kept volume (same step, same classification; pre-integration uses
the exact τ_k above); then the view pass as EMISSION_ABSORPTION with C_k ← C_k·T_light(x_mid),
T_light trilinearly interpolated.

ISOSURFACE: segment ends are sampled; the first segment whose end values lie on different
sides of ``iso_value`` (v < iso versus v ≥ iso, both valid) holds the hit, refined by 24
bisections of the trilinear field and a final linear interpolation. No capping: a ray that
starts inside the surface (cut by a plane or the box) shows the next crossing.

Accelerations (off by default; their effect shows in ``RenderResult.stats``):
- ``early_termination``: stop a ray once its opacity 1 − e^(−τ) reaches the threshold (True →
  0.99); the error is at most (1 − threshold) × the brightest colour behind. XRAY, EMISSION_ABSORPTION,
  SHADED, SHADOWS only.
- ``empty_space_skipping``: macrocells of ``macrocell`` voxels are skipped where the transfer
  function's opacity is 0 over their whole [min, max] (pre-classification: σ = 0 on all their
  voxels); MIP skips macrocells whose max is ≤ the ray's running max, MINIP those whose min is
  ≥ its running min. Sample positions do not move, so images are unchanged. Not for AVERAGE
  or ISOSURFACE. SHADOWS' light pass then also skips, and computes T_light only at voxels that
  are corners of cells with some opacity (post/pre-classification): elsewhere C_k = 0.
"""

import inspect
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import cancel, composite, march, modes, optics, preintegrate, sparsity
from .camera import Camera
from .channels import Channels
from .composite import ShadingParams
from .geometry import plane_point_normal, unit_vector
from .labelled import MODES as LABELLED_MODES
from .labelled import is_labelled
from .transfer import max_opacity_over
from .transfer2d import is_2d

MODES = modes.names(marched=True) + ("LIT",)
"""Every mode (core/modes.py defines them); LIT as SHADOWS with single scattering (:func:`lit_from_shadows`)."""
CLASSIFICATIONS = ("POST", "PRE", "PREINTEGRATED")
OPTICAL_MODES = modes.names(kind=modes.OPTICAL, marched=True)
TERMINATING_MODES = modes.names(marched=True, terminating=True)
DEFAULT_TERMINATION_OPACITY = 0.99
ISO_BISECTIONS = 24
PREINTEGRATION_PIECES = preintegrate.PREINTEGRATION_PIECES
CHUNK_RAYS = 32768
"""Rays processed together: bounds memory to a few tens of MB whatever the image size."""


@dataclass
class RenderResult:
    """image (H, W, 3) float64 linear RGB, row 0 at the top; alpha (H, W); stats (samples, rays, seconds, …)."""

    image: np.ndarray
    alpha: np.ndarray
    stats: dict = field(default_factory=dict)


def voxel_size_of(index_to_world):
    """Mean voxel spacing in scene units: the mean length of the columns of index_to_world[:3, :3]."""
    return float(np.mean(np.linalg.norm(np.asarray(index_to_world, dtype=np.float64)[:3, :3], axis=0)))


# -- classification -------------------------------------------------------------------------------


class _PostClassifier:
    """Classify the interpolated value at the segment midpoint."""

    placement = march.MIDPOINT

    def __init__(self, tf, voxel_size, value_field):
        self.tf, self.voxel_size, self.field = tf, voxel_size, value_field
        self.light_field = value_field

    def light_depth(self, batch):
        """τ_k of a segment of ``light_field`` (SHADOWS' light pass needs no colour)."""
        return self.tf.extinction(batch.values, self.voxel_size) * batch.lengths

    def lit_voxels(self, data):
        """Voxels whose T_light a visible sample can read (corners of cells with some opacity)."""
        low, high = _cell_ranges(march.finite_or_nan(data))
        return _cell_corners(max_opacity_over(self.tf, low, high) > 0.0, data.shape)

    def segment(self, batch):
        """(premultiplied colour C_k (n, 3), optical depth τ_k (n,), opacity α′_k (n,))."""
        color = self.tf.color(batch.values)
        depth = self.tf.extinction(batch.values, self.voxel_size) * batch.lengths
        opacity = composite.opacity_of_depth(depth)
        return color * opacity[:, None], depth, opacity

    def emission(self, batch):
        """(emitted colour ∫ c σ ds (n, 3), optical depth τ_k (n,)) of each segment, for EMISSION."""
        depth = self.tf.extinction(batch.values, self.voxel_size) * batch.lengths
        return self.tf.color(batch.values) * depth[:, None], depth

    def empty_macrocells(self, data, size):
        cells = march.Macrocells(data, size)
        return cells, max_opacity_over(self.tf, cells.minimum, cells.maximum) <= 0.0


class _Post2DClassifier(_PostClassifier):
    """Post-classification by a 2D transfer function (core.transfer2d): σ at the sample's value and gradient
    magnitude (central differences, as shading's, in value units per voxel), colour at its value."""

    def __init__(self, tf, voxel_size, value_field, gradient_to_world):
        super().__init__(tf, voxel_size, value_field)
        self.gradient_to_world = gradient_to_world
        self.envelope = tf.envelope()

    def _gradients(self, batch):
        gradient = self.field.gradient(batch.points) @ self.gradient_to_world
        return np.linalg.norm(gradient, axis=-1) * self.voxel_size

    def _sigma(self, batch):
        return self.tf.extinction(batch.values, self.voxel_size, self._gradients(batch))

    def light_depth(self, batch):
        return self._sigma(batch) * batch.lengths

    def lit_voxels(self, data):
        low, high = _cell_ranges(march.finite_or_nan(data))
        return _cell_corners(max_opacity_over(self.envelope, low, high) > 0.0, data.shape)

    def segment(self, batch):
        color = self.tf.color(batch.values)
        depth = self._sigma(batch) * batch.lengths
        opacity = composite.opacity_of_depth(depth)
        return color * opacity[:, None], depth, opacity

    def emission(self, batch):
        depth = self._sigma(batch) * batch.lengths
        return self.tf.color(batch.values) * depth[:, None], depth

    def empty_macrocells(self, data, size):
        cells = march.Macrocells(data, size)
        return cells, max_opacity_over(self.envelope, cells.minimum, cells.maximum) <= 0.0


class _LabelledClassifier(_PostClassifier):
    """Post-classification of an intensity coloured by its label map (core.labelled): σ and colour at the sample's
    value, the nearest voxel's label recolouring it or cutting it away."""

    def light_depth(self, batch):
        return self.tf.classify(batch.values, batch.points, self.voxel_size)[0] * batch.lengths

    def segment(self, batch):
        sigma, color = self.tf.classify(batch.values, batch.points, self.voxel_size)
        depth = sigma * batch.lengths
        opacity = composite.opacity_of_depth(depth)
        return color * opacity[:, None], depth, opacity

    def emission(self, batch):
        sigma, color = self.tf.classify(batch.values, batch.points, self.voxel_size)
        depth = sigma * batch.lengths
        return color * depth[:, None], depth


class _PreClassifier:
    """Classify the voxels (σ and emission c·σ grids), interpolate the classified grids."""

    placement = march.MIDPOINT

    def __init__(self, tf, voxel_size, data):
        values = march.finite_or_nan(data)
        sigma = tf.extinction(values, voxel_size)
        grid = np.empty(values.shape + (4,))
        grid[..., :3] = tf.color(values) * sigma[..., None]
        grid[..., 3] = sigma
        self.field = march.GridField(grid)
        self.sigma = sigma
        self.light_field = march.GridField(sigma)

    @staticmethod
    def light_depth(batch):
        return batch.values * batch.lengths

    def lit_voxels(self, data):
        return _cell_corners(_cell_ranges(self.sigma)[1] > 0.0, self.sigma.shape)

    @staticmethod
    def _color_sigma(values):
        sigma = values[:, 3]
        color = values[:, :3] / np.where(sigma > 0, sigma, 1.0)[:, None]
        return np.where((sigma > 0)[:, None], color, 0.0), sigma

    def segment(self, batch):
        color, sigma = self._color_sigma(batch.values)
        depth = sigma * batch.lengths
        opacity = composite.opacity_of_depth(depth)
        return color * opacity[:, None], depth, opacity

    def emission(self, batch):
        return batch.values[:, :3] * batch.lengths[:, None], batch.values[:, 3] * batch.lengths

    def empty_macrocells(self, data, size):
        cells = march.Macrocells(self.sigma, size)
        return cells, cells.maximum <= 0.0


class _PreintegratedClassifier:
    """Classify each segment from its end values, with the transfer function as core.preintegrate's
    SampledTransferFunction sees it (its full table, its value integrals, its emptiness)."""

    placement = march.ENDS

    def __init__(self, tf, voxel_size, value_field, step, value_range, table_size):
        self.field, self.step = value_field, step
        self.light_field = value_field
        self.nodes = preintegrate.sampled_tf(tf, voxel_size, value_range, table_size)
        self.lo, self.hi = self.nodes.lo, self.nodes.hi
        self.table = self.nodes.table(step)
        self.psi_table = preintegrate.psi_table(256)

    @staticmethod
    def _ends(batch):
        """(valid, front, back): the segments with two finite end values, and those values (lo elsewhere)."""
        front, back = batch.values_front, batch.values
        valid = np.isfinite(front) & np.isfinite(back)
        return valid, np.where(valid, front, 0.0), np.where(valid, back, 0.0)

    def light_depth(self, batch):
        valid, front, back = self._ends(batch)
        return np.where(valid, self.nodes.mean_extinction(front, back) * batch.lengths, 0.0)

    @staticmethod
    def lit_voxels(data):
        """Every voxel: a segment takes the values between its ends, which neither end's cell need hold."""
        return np.ones(data.shape, dtype=bool)

    def _pieces(self, front, back, lengths):
        """Premultiplied colour of segments of any length: composite of PREINTEGRATION_PIECES linear pieces."""
        u = np.linspace(0.0, 1.0, PREINTEGRATION_PIECES + 1)
        values = front[:, None] + (back - front)[:, None] * u
        color = self.nodes.color(values)
        sigma = self.nodes.extinction(values)
        piece = (lengths / PREINTEGRATION_PIECES)[:, None]
        piece_color, piece_opacity = preintegrate.partial_segment(
            color[:, :-1], color[:, 1:], sigma[:, :-1], sigma[:, 1:], piece, table=self.psi_table
        )
        before = np.cumprod(np.concatenate([np.ones((len(front), 1)), 1.0 - piece_opacity[:, :-1]], axis=1), axis=1)
        return np.sum(before[..., None] * piece_color, axis=1)

    def segment(self, batch):
        valid, front, back = self._ends(batch)
        lengths = batch.lengths
        depth = np.where(valid, self.nodes.mean_extinction(front, back) * lengths, 0.0)
        opacity = composite.opacity_of_depth(depth)
        regular = np.abs(lengths - self.step) <= march.STEP_TOLERANCE * self.step
        color = np.zeros((len(front), 3))
        # end values in one cell of the nodes: c and σ linear along the segment, Moreland–Angel is exact
        linear = valid & self.nodes.same_cell(front, back)
        if np.any(linear):
            f, b = front[linear], back[linear]
            color[linear] = preintegrate.partial_segment(
                self.nodes.color(f),
                self.nodes.color(b),
                self.nodes.extinction(f),
                self.nodes.extinction(b),
                lengths[linear],
                table=self.psi_table,
            )[0]
        whole = regular & valid & ~linear
        if np.any(whole):
            color[whole] = preintegrate.full_from_table(self.table, self.lo, self.hi, front[whole], back[whole])[:, :3]
        odd = ~regular & valid & ~linear
        if np.any(odd):
            color[odd] = self._pieces(front[odd], back[odd], lengths[odd])
        return color, depth, opacity

    def emission(self, batch):
        """∫ c σ ds = Δ_k × the mean of c·σ over the values from v_f to v_b; and τ_k."""
        valid, front, back = self._ends(batch)
        emitted = self.nodes.mean_emission(front, back) * batch.lengths[:, None]
        depth = self.nodes.mean_extinction(front, back) * batch.lengths
        return np.where(valid[:, None], emitted, 0.0), np.where(valid, depth, 0.0)

    def empty_macrocells(self, data, size):
        cells = march.Macrocells(data, size)
        return cells, ~self.nodes.touches_opacity(cells.minimum, cells.maximum)


def _cell_ranges(values):
    """Finite min and max over the 8 corners of every trilinear cell (core.sparsity.CellRanges)."""
    ranges = sparsity.CellRanges(values)
    return ranges.low, ranges.high


def _cell_corners(active_cells, shape):
    """Voxels of a grid of ``shape`` that are a corner of an active cell (core.sparsity.voxels_of_cells)."""
    return sparsity.voxels_of_cells(active_cells, shape, dilate=0)


# -- render -----------------------------------------------------------------------------------------


def _field_of(volume_data, channels=False):
    if isinstance(volume_data, np.ndarray):
        if channels and volume_data.ndim == 4:  # (core.reference_channels: the channels sampled together)
            return march.GridField(volume_data)
        if volume_data.ndim != 3:
            raise ValueError(
                f"volume_data must be 3D (nx, ny, nz), found shape {volume_data.shape}; "
                "render one frame of a 4D series at a time"
            )
        return march.GridField(volume_data)
    if all(hasattr(volume_data, name) for name in ("shape", "sample", "gradient")):
        return volume_data
    raise TypeError(
        "volume_data must be a 3D numpy array or a field with shape, sample() and gradient() "
        f"(core.march.AnalyticField); found {type(volume_data).__name__}"
    )


def termination_opacity(early_termination):
    """The opacity at which a ray stops: ``early_termination`` as given (in (0, 1)), True for the default,
    None/False for never (None). The kernel reads the same argument."""
    if early_termination is None or early_termination is False:
        return None
    threshold = DEFAULT_TERMINATION_OPACITY if early_termination is True else float(early_termination)
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"early_termination must be an opacity in (0, 1), True or None, found {early_termination}")
    return threshold


XRAY_TRANSMITTANCE_FLOOR = 2.0**-12
"""An X-ray ray (and SHADOWS' light ray) stops only where its transmittance T falls below this, whatever the
opacity threshold: the image's darkest tones then stay within 2⁻¹² ≈ 2.4e-4 of the exact ones (under one level
of a 12-bit image). The default threshold alone (0.99) would floor T at 0.01, which a radiograph shows."""


def termination_depth(early_termination, mode=None):
    """Optical depth −ln(1 − threshold) at which a ray stops (None: never), from ``early_termination`` as
    :func:`termination_opacity` reads it; for XRAY at least −ln(XRAY_TRANSMITTANCE_FLOOR). Every renderer stops
    there (reference, kernel, OSL)."""
    threshold = termination_opacity(early_termination)
    if threshold is None:
        return None
    depth = -math.log1p(-threshold)
    return max(depth, -math.log(XRAY_TRANSMITTANCE_FLOOR)) if mode == "XRAY" else depth


class _Renderer:
    """One render's prepared state: field, classifier, gradients, macrocells, light volume."""

    def __init__(self, volume_data, index_to_world, tf, mode, planes, **options):
        """``planes`` as plane_point_normal gives them; ``options`` those of :func:`render` that shape the state
        (step_voxels, classification, shading, light_direction, iso_value, voxel_size, empty_space_skipping,
        macrocell, early_termination, preintegration_table_size), the rest at render's defaults."""
        o = {**_RENDERER_DEFAULTS, **options}
        step_voxels, classification, shading = o["step_voxels"], o["classification"], o["shading"]
        light_direction, iso_value, voxel_size = o["light_direction"], o["iso_value"], o["voxel_size"]
        empty_space_skipping, macrocell = o["empty_space_skipping"], o["macrocell"]
        early_termination, preintegration_table_size = o["early_termination"], o["preintegration_table_size"]
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}: expected one of {MODES}")
        if classification not in CLASSIFICATIONS:
            raise ValueError(f"unknown classification {classification!r}: expected one of {CLASSIFICATIONS}")
        if mode == "ISOSURFACE" and iso_value is None:
            raise ValueError("mode 'ISOSURFACE' needs iso_value (a data value)")
        if not step_voxels > 0:
            raise ValueError(f"step_voxels must be > 0, found {step_voxels}")
        if is_labelled(tf) and (classification != "POST" or mode not in LABELLED_MODES):
            raise ValueError(
                f"labels colour a volume post-classified in {', '.join(LABELLED_MODES)}; found {mode} "
                f"({classification})"
            )
        if is_2d(tf) and classification != "POST" and mode in OPTICAL_MODES:
            raise ValueError(f"a 2D transfer function is post-classified, found classification {classification!r}")
        self.mode, self.tf, self.shading, self.iso_value = mode, tf, shading, iso_value
        self.index_to_world = np.asarray(index_to_world, dtype=np.float64)
        self.voxel_size = voxel_size_of(self.index_to_world) if voxel_size is None else float(voxel_size)
        self.step = float(step_voxels) * self.voxel_size
        self.planes = planes
        self.value_field = _field_of(volume_data, channels=getattr(tf, "joint_channels", False))
        self.shape = self.value_field.shape
        self.gradient_to_world = np.linalg.inv(self.index_to_world[:3, :3])
        self.gradient_epsilon = shading.gradient_threshold(tf.value_range, self.voxel_size)
        self.light_travel = None if light_direction is None else unit_vector(light_direction, "light_direction")
        self.light_samples = 0

        grid = volume_data if isinstance(volume_data, np.ndarray) else None
        self.grid = grid
        if mode in OPTICAL_MODES:
            if classification == "PRE":
                self.classifier = _PreClassifier(tf, self.voxel_size, self._need_grid(grid, "pre-classification"))
            elif classification == "PREINTEGRATED":
                value_range = _finite_range(grid) if grid is not None else tf.value_range
                self.classifier = _PreintegratedClassifier(
                    tf, self.voxel_size, self.value_field, self.step, value_range, preintegration_table_size
                )
            elif is_labelled(tf):
                self.classifier = _LabelledClassifier(tf, self.voxel_size, self.value_field)
            elif is_2d(tf):
                self.classifier = _Post2DClassifier(tf, self.voxel_size, self.value_field, self.gradient_to_world)
            else:
                self.classifier = _PostClassifier(tf, self.voxel_size, self.value_field)
        else:
            self.classifier = None
        self.termination_depth = termination_depth(early_termination, mode) if mode in TERMINATING_MODES else None

        self.macrocells = self.empty = None
        self.use_skipping = bool(empty_space_skipping) and mode not in ("AVERAGE", "ISOSURFACE")
        if self.use_skipping:
            grid = self._need_grid(grid, "empty-space skipping")
            if self.classifier is not None:
                self.macrocells, self.empty = self.classifier.empty_macrocells(grid, macrocell)
            else:
                self.macrocells = march.Macrocells(grid, macrocell)
        self.light_volume = None

    @staticmethod
    def _need_grid(grid, what):
        if grid is None:
            raise ValueError(f"{what} needs the volume as a numpy array, not an analytic field")
        return grid

    # -- light pass

    def prepare_light(self, camera_forward):
        """SHADOWS' first pass: T_light at every voxel centre (a GridField)."""
        travel = camera_forward if self.light_travel is None else self.light_travel
        to_light = -travel
        # with skipping on, only voxels a visible sample reads (T_light elsewhere never counts: C_k = 0 there)
        lit = np.ones(self.shape, dtype=bool)
        if self.use_skipping:
            lit = self.classifier.lit_voxels(self.grid)
        index = np.argwhere(lit).astype(np.float64)
        centres = index @ self.index_to_world[:3, :3].T + self.index_to_world[:3, 3]
        depth = np.zeros(len(centres))
        for start in range(0, len(centres), CHUNK_RAYS):
            chunk = slice(start, start + CHUNK_RAYS)
            origins = centres[chunk]
            directions = np.broadcast_to(to_light, origins.shape)
            rays = march.clip_rays(origins, directions, np.inf, self.index_to_world, self.shape, self.planes)
            absorption = composite.Absorption(len(rays))

            def visit(batch, absorption=absorption):
                absorption.add(batch.rows, self.classifier.light_depth(batch))

            self.light_samples += march.walk(
                rays,
                self.classifier.light_field,
                self.step,
                visit,
                placement=self.classifier.placement,
                macrocells=self.macrocells,
                skip=self._opacity_skip(),
            )
            depth[start + rays.ids] = absorption.depth
        transmittance = np.ones(self.shape)
        transmittance[lit] = np.exp(-depth)
        self.light_volume = march.GridField(transmittance)

    # -- skipping policies

    def _opacity_skip(self):
        if not self.use_skipping:
            return None
        return lambda rows, ids: self.empty[ids]

    # -- shading helpers

    def normals(self, points):
        gradient = self.value_field.gradient(points) @ self.gradient_to_world
        return composite.unit_normals(gradient, self.gradient_epsilon)

    def to_light(self, view_directions):
        if self.light_travel is None:
            return -view_directions
        return np.broadcast_to(-self.light_travel, view_directions.shape)

    # -- one chunk of rays

    def render_rays(self, rays, phase, background):
        """(rgb (n, 3), alpha (n,), samples) of the clipped ``rays``."""
        mode, count = self.mode, len(rays)
        placement = self.classifier.placement if self.classifier is not None else march.MIDPOINT
        skip = self._opacity_skip()
        if mode in ("EMISSION_ABSORPTION", "SHADED", "SHADOWS"):
            accumulator = composite.Over(count)

            def visit(batch):
                color, depth, opacity = self.classifier.segment(batch)
                if mode != "EMISSION_ABSORPTION":
                    mid = rays.points(batch.rows, 0.5 * (batch.t_front + batch.t_back))
                    if mode == "SHADED":
                        view = rays.directions_world[batch.rows]
                        factor, highlight = composite.lighting(
                            self.normals(mid), self.to_light(view), -view, self.shading
                        )
                        color = composite.shade_premultiplied(color, opacity, factor, highlight)
                    else:
                        color = color * self.light_volume.sample(mid)[:, None]
                accumulator.add(batch.rows, color, depth)
                return self._terminated(accumulator.depth, batch.rows)
        elif mode == "XRAY":
            accumulator = composite.Absorption(count)

            def visit(batch):
                accumulator.add(batch.rows, self.classifier.segment(batch)[1])
                return self._terminated(accumulator.depth, batch.rows)
        elif mode == "EMISSION":
            accumulator = composite.Emission(count)

            def visit(batch):
                accumulator.add(batch.rows, *self.classifier.emission(batch))
        elif mode in ("MIP", "MINIP"):
            accumulator = composite.Extremum(count, largest=mode == "MIP")

            def visit(batch):
                accumulator.add(batch.rows, batch.values)

            if self.use_skipping:
                if mode == "MIP":

                    def skip(rows, ids):
                        return self.macrocells.maximum[ids] <= accumulator.value[rows]
                else:

                    def skip(rows, ids):
                        return self.macrocells.minimum[ids] >= accumulator.value[rows]
        elif mode == "AVERAGE":
            accumulator = composite.Average(count)

            def visit(batch):
                accumulator.add(batch.rows, batch.values, batch.lengths)
        else:
            return self._render_isosurface(rays, phase, background)

        samples = march.walk(
            rays,
            self.classifier.field if self.classifier is not None else self.value_field,
            self.step,
            visit,
            placement=placement,
            phase=phase,
            macrocells=self.macrocells,
            skip=skip,
        )
        if mode in ("MIP", "MINIP", "AVERAGE"):
            rgb, alpha = accumulator.finish(background, self.tf.color)
        else:
            rgb, alpha = accumulator.finish(background)
        return rgb, alpha, samples

    def _terminated(self, depth, rows):
        if self.termination_depth is None:
            return None
        return depth[rows] >= self.termination_depth

    def _render_isosurface(self, rays, phase, background):
        iso = float(self.iso_value)
        count = len(rays)
        t_hit = np.full(count, np.nan)
        refine_samples = [0]

        def visit(batch):
            front, back = batch.values_front, batch.values
            crossing = np.isfinite(front) & np.isfinite(back) & ((front < iso) != (back < iso))
            if not np.any(crossing):
                return crossing
            rows = batch.rows[crossing]
            t_lo, t_hi = batch.t_front[crossing], batch.t_back[crossing]
            v_lo, v_hi = front[crossing], back[crossing]
            below_at_lo = v_lo < iso
            for _ in range(ISO_BISECTIONS):
                t_mid = 0.5 * (t_lo + t_hi)
                v_mid = self.value_field.sample(rays.points(rows, t_mid))
                refine_samples[0] += len(rows)
                # keep the half whose ends still straddle iso (a void midpoint keeps the front half)
                go_back = np.isfinite(v_mid) & ((v_mid < iso) == below_at_lo)
                t_lo, v_lo = np.where(go_back, t_mid, t_lo), np.where(go_back, v_mid, v_lo)
                t_hi, v_hi = np.where(go_back, t_hi, t_mid), np.where(go_back, v_hi, v_mid)
            span = v_hi - v_lo
            with np.errstate(invalid="ignore", divide="ignore"):
                fraction = np.where(np.isfinite(span) & (span != 0), (iso - v_lo) / span, 0.5)
            t_hit[rows] = t_lo + np.clip(fraction, 0.0, 1.0) * (t_hi - t_lo)
            return crossing

        samples = march.walk(rays, self.value_field, self.step, visit, placement=march.ENDS, phase=phase)
        hit = np.isfinite(t_hit)
        rgb = np.broadcast_to(background, (count, 3)).copy()
        if np.any(hit):
            rows = np.nonzero(hit)[0]
            normals = self.normals(rays.points(rows, t_hit[rows]))
            view = rays.directions_world[rows]
            facing = np.sum(normals * -view, axis=-1) < 0
            normals = np.where(facing[:, None], -normals, normals)
            factor, highlight = composite.lighting(normals, self.to_light(view), -view, self.shading)
            color = np.broadcast_to(self.tf.color(np.array([iso]))[0], (len(rows), 3))
            rgb[rows] = color * factor[:, None] + highlight[:, None]
        return rgb, hit.astype(np.float64), samples + refine_samples[0]


def _finite_range(data):
    values = np.asarray(data)
    if values.dtype.kind == "f":
        values = values[np.isfinite(values)]
    if values.size == 0:
        return (0.0, 0.0)
    return float(values.min()), float(values.max())


def light_volume(
    volume_data,
    index_to_world,
    tf,
    light_travel,
    cutting_planes=(),
    classification="POST",
    step_voxels=0.5,
    empty_space_skipping=True,
    macrocell=8,
    view_direction=None,
):
    """T_light at every voxel centre (float64, the grid's shape): the first pass of SHADOWS, light travelling
    along ``light_travel`` (None: along ``view_direction``, a headlight)."""
    planes = [plane_point_normal(plane) for plane in cutting_planes]
    options = dict(step_voxels=step_voxels, classification=classification, light_direction=light_travel)
    options.update(empty_space_skipping=empty_space_skipping, macrocell=macrocell)
    renderer = _Renderer(volume_data, index_to_world, tf, "SHADOWS", planes, **options)
    renderer.prepare_light(np.asarray(light_travel if view_direction is None else view_direction, dtype=np.float64))
    return renderer.light_volume.data


BLEND_REACH = (1, 1)
"""(low, high) voxels past the first and last voxel centres where a Blender volume ends under the boundary rule's
first form: where the blend toward the background does (what EEVEE is compared under)."""

CYCLES_REACH = (1, 2)
"""Where Cycles' volume ends: one voxel before the first voxel centre, *two* past the last, on every axis.
Cycles renders a volume inside a mesh it builds from the grid's active voxels (VolumeMeshBuilder): each voxel
a box from its index to index + 1 (OpenVDB's voxel centres taken as the boxes' corners), the boxes dilated by
one voxel, so the mesh spans index −1 … n + 1 for n voxels: past the high side's blend (n − 1 … n) it reads
one more voxel of background. Measured (5.3, tests/blender/test_modes_analytic.py): under a constant-opacity TF the
emission of a 12-voxel-deep grid is 14 voxels' worth, not 13, and its footprint reaches index 17 on a
16-voxel axis. It shows only where the background itself has opacity (a Gaussian blob whose outside value is
not empty: the largest pixel error against the reference fell from 2.8× to 0.83× Cycles' noise floor at 64
samples, bench/cases/cycles_noise_floor.py)."""


def render(
    volume_data,
    index_to_world,
    tf,
    camera,
    mode,
    step_voxels=0.5,
    cutting_planes=(),
    background=(0.0, 0.0, 0.0),
    jitter=False,
    seed=0,
    early_termination=None,
    empty_space_skipping=False,
    macrocell=8,
    classification="POST",
    shading=ShadingParams(),
    light_direction=None,
    iso_value=None,
    voxel_size=None,
    preintegration_table_size=256,
    phase="HENYEY_GREENSTEIN",
    anisotropy=0.0,
    light_irradiance=1.0,
    outside=None,
    reach=BLEND_REACH,
):
    """Render ``volume_data`` as ``camera`` sees it in ``mode``; returns a :class:`RenderResult`.

    volume_data     (nx, ny, nz) array (any numeric dtype; int16 HU is fine), or a field with
                    shape/sample()/gradient() in index space (core.march.AnalyticField).
    index_to_world  4×4 index → scene matrix (Blender's object matrix: diag(s, s, s, 1) @ affine).
    tf              core.transfer.TransferFunction (a multichannel volume's core.channels.Channels:
                    core.reference_channels.render_channels; an intensity coloured by its label map:
                    core.labelled.LabelledTransferFunction, post-classified in its MODES).
    camera          core.camera.Camera (its resolution is the image size).
    mode            one of MODES.
    step_voxels     step Δ in voxels (× voxel_size scene units).
    cutting_planes  (point, normal[, inverted]) tuples, dicts or objects with .point/.normal[/.inverted],
                    in scene space; the side the normal points to is kept.
    background      RGB behind the volume (XRAY always has a white back-light).
    jitter, seed    random per-ray phase of the step grid (first segment u·Δ, u ∈ (0, 1]).
    early_termination  None, True (0.99) or an opacity threshold.
    empty_space_skipping, macrocell  skip macrocells of ``macrocell`` voxels (see the module docstring).
    classification  'POST', 'PRE' or 'PREINTEGRATED'.
    shading         ShadingParams for SHADED and ISOSURFACE.
    light_direction direction the light travels, scene space; None: headlight.
    iso_value       ISOSURFACE's value, in data units.
    voxel_size      scene units per voxel for steps and the TF's reference length (default: mean spacing).
    preintegration_table_size  n of the n × n full pre-integration table.
    phase, anisotropy, light_irradiance  LIT's phase function (core.optics.phase_value), its g, and the
                    irradiance E of the light (see :func:`lit_from_shadows`).
    outside         the boundary rule (docs/CONVENTIONS.md): None, the marchers' (the kernel's, the OSL
                    shader's): values clamp to the edge voxels within the box of cells; or a value v, Blender's
                    (Cycles', EEVEE's): past the last voxel centres the values blend toward v, the grid's
                    background (the import's value offset), over one voxel (:func:`blended_boundary`).
    reach           with ``outside``: (low, high) voxels past the first and last voxel centres where the
                    volume ends; :data:`CYCLES_REACH` for Cycles, :data:`BLEND_REACH` (the default) for EEVEE.

    stats: samples (field evaluations of the view pass, bisections included), light_samples
    (SHADOWS' light pass), rays (rays that reach the volume), rays_total, seconds, step (scene
    units), step_voxels, voxel_size.
    """
    if isinstance(tf, Channels):
        raise TypeError("a multichannel volume's reference image: core.reference_channels.render_channels")
    if outside is not None:
        voxel_size = voxel_size_of(index_to_world) if voxel_size is None else voxel_size
        volume_data, index_to_world, box = blended_boundary(volume_data, index_to_world, outside, reach)
        cutting_planes = list(cutting_planes) + box
    if mode == "LIT":
        check_lit(phase, anisotropy, light_irradiance)
        arguments = {key: value for key, value in locals().items() if key not in LIT_ONLY}
        shadows = render(**dict(arguments, mode="SHADOWS", background=(0.0, 0.0, 0.0)))
        image = lit_from_shadows(
            shadows.image, shadows.alpha, camera, light_direction, phase, anisotropy, light_irradiance, background
        )
        return RenderResult(image, shadows.alpha, dict(shadows.stats, mode="LIT"))
    started = time.perf_counter()
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a core.camera.Camera, found {type(camera).__name__}")
    planes = [plane_point_normal(plane) for plane in cutting_planes]
    options = dict(step_voxels=step_voxels, classification=classification, shading=shading, iso_value=iso_value)
    options.update(light_direction=light_direction, voxel_size=voxel_size, macrocell=macrocell)
    options.update(empty_space_skipping=empty_space_skipping, early_termination=early_termination)
    options.update(preintegration_table_size=preintegration_table_size)
    renderer = _Renderer(volume_data, index_to_world, tf, mode, planes, **options)
    if mode == "SHADOWS":
        renderer.prepare_light(camera.forward)
    background = np.asarray(background, dtype=np.float64).reshape(3)
    origins, directions = camera.rays()
    height, width = origins.shape[:2]
    origins, directions = origins.reshape(-1, 3), directions.reshape(-1, 3)
    t_max = camera.clip_lengths().reshape(-1)
    phase = 1.0 - np.random.default_rng(seed).random(len(origins)) if jitter else None

    rgb = np.empty((len(origins), 3))
    alpha = np.empty(len(origins))
    samples = rays_hit = 0
    miss_rgb, miss_alpha = _miss_pixel(mode, background)
    for start in range(0, len(origins), CHUNK_RAYS):
        cancel.checkpoint()  # (the reference estimates Apply Mode's level-of-detail error: a cancel stops it here)
        chunk = slice(start, start + CHUNK_RAYS)
        rays = march.clip_rays(
            origins[chunk], directions[chunk], t_max[chunk], renderer.index_to_world, renderer.shape, planes
        )
        rgb[chunk], alpha[chunk] = miss_rgb, miss_alpha
        if len(rays):
            chunk_phase = None if phase is None else phase[chunk][rays.ids]
            hit_rgb, hit_alpha, chunk_samples = renderer.render_rays(rays, chunk_phase, background)
            rgb[start + rays.ids], alpha[start + rays.ids] = hit_rgb, hit_alpha
            samples += chunk_samples
            rays_hit += len(rays)
    stats = {
        "samples": int(samples),
        "light_samples": int(renderer.light_samples),
        "rays": int(rays_hit),
        "rays_total": int(len(origins)),
        "seconds": time.perf_counter() - started,
        "step": renderer.step,
        "step_voxels": float(step_voxels),
        "voxel_size": renderer.voxel_size,
        "mode": mode,
        "classification": classification,
    }
    return RenderResult(rgb.reshape(height, width, 3), alpha.reshape(height, width), stats)


LIT_ONLY = ("mode", "background", "phase", "anisotropy", "light_irradiance", "outside")


def blended_boundary(volume_data, index_to_world, outside, reach=BLEND_REACH):
    """(data, index→scene, planes) of Blender's boundary rule in the marchers' terms: the grid with layers of
    ``outside`` around it and the matrix moved to match, so that trilinear interpolation blends the edge voxels
    toward ``outside`` over one voxel, as OpenVDB's sampler does with the grid's background value; and the six
    planes (point, normal) ``reach`` = (low, high) voxels past the first and last voxel centres, where Blender's
    volume ends (:data:`BLEND_REACH`, :data:`CYCLES_REACH`, compat.cycles_volume_reach); low and high are each
    a whole number of voxels ≥ 1, or three of them (x, y, z)."""
    if not isinstance(volume_data, np.ndarray):
        raise TypeError("outside= needs a voxel grid (an array), not a field")
    low_reach, high_reach = (np.broadcast_to(np.asarray(r), (3,)).astype(int) for r in reach)
    if np.any(low_reach < 1) or np.any(high_reach < 1):
        raise ValueError(f"reach must be at least one voxel on each side (the blend), found {reach!r}")
    data = np.asarray(volume_data, dtype=np.float64)
    padded = np.pad(data, list(zip(low_reach, high_reach)), constant_values=float(outside))
    matrix = np.asarray(index_to_world, dtype=np.float64)
    shift = np.eye(4)
    shift[:3, 3] = -low_reach
    to_normal = np.linalg.inv(matrix[:3, :3]).T
    low = matrix[:3, :3] @ -low_reach.astype(np.float64) + matrix[:3, 3]
    high = matrix[:3, :3] @ (np.array(data.shape, dtype=np.float64) - 1.0 + high_reach) + matrix[:3, 3]
    planes = [(low, to_normal[:, a]) for a in range(3)] + [(high, -to_normal[:, a]) for a in range(3)]
    return padded, matrix @ shift, planes


def check_lit(phase, anisotropy, light_irradiance):
    """A ValueError, before any work, for LIT settings that cannot be rendered."""
    optics.phase_value(phase, 1.0, anisotropy)
    if not (np.isfinite(light_irradiance) and light_irradiance >= 0.0):
        raise ValueError(f"light_irradiance must be a finite number >= 0, found {light_irradiance}")


def lit_from_shadows(image, alpha, camera, light_direction, phase, anisotropy, light_irradiance, background):
    """LIT's image (H, W, 3) from SHADOWS' (rendered on black) with the same light: single scattering.

    With albedo = the TF colour c (σ_s = c·σ, σ_a = (1 − c)·σ, as nodes.modes builds Blender's LIT), the light
    scattered toward the camera by a segment is E·p(cos θ)·c·(1 − e^(−σΔ_k))·T_light: SHADOWS' C_k times
    E·p(cos θ), with θ between the direction the light travels (the camera's view axis for a headlight) and the
    direction toward the camera, constant along each ray. P = E·p·C + T·B. Multiple scattering is left out.
    """
    travel = camera.forward if light_direction is None else light_direction
    travel = np.asarray(travel, dtype=np.float64) / np.linalg.norm(travel)
    _, directions = camera.rays()
    factor = light_irradiance * optics.phase_value(phase, -(directions @ travel), anisotropy)
    transmitted = (1.0 - np.asarray(alpha, dtype=np.float64))[..., None]
    return image * factor[..., None] + transmitted * np.asarray(background, dtype=np.float64).reshape(3)


_RENDERER_OPTIONS = (
    "step_voxels classification shading light_direction iso_value voxel_size empty_space_skipping macrocell "
    "early_termination preintegration_table_size"
).split()
_RENDERER_DEFAULTS = {
    name: p.default for name, p in inspect.signature(render).parameters.items() if name in _RENDERER_OPTIONS
}
"""The options of render() that shape a _Renderer, at their defaults there."""


def _miss_pixel(mode, background):
    """Colour and alpha of a ray that never reaches the volume."""
    if mode == "XRAY":
        return np.ones(3), 0.0
    return background, 0.0


# -- converged ground truth -------------------------------------------------------------------------


def rmse(image_a, image_b):
    """Root-mean-square difference of two images (all pixels and channels)."""
    return float(np.sqrt(np.mean((np.asarray(image_a) - np.asarray(image_b)) ** 2)))


def converged(
    volume_data,
    index_to_world,
    tf,
    camera,
    mode,
    tol=1e-4,
    step_voxels=1.0,
    min_step_voxels=1.0 / 64.0,
    **render_options,
):
    """A ground-truth image: halve the step from ``step_voxels`` until successive images differ by RMSE < ``tol``.

    Returns (RenderResult of the finest render, the step_voxels it used). The result's stats add
    ``rmse_change`` (the last RMSE between successive steps) and ``converged`` (False when
    ``min_step_voxels`` was reached first). ``render_options`` are passed on to :func:`render`.
    """
    previous = render(volume_data, index_to_world, tf, camera, mode, step_voxels=step_voxels, **render_options)
    step = float(step_voxels)
    while True:
        step *= 0.5
        current = render(volume_data, index_to_world, tf, camera, mode, step_voxels=step, **render_options)
        change = rmse(current.image, previous.image)
        if change < tol or step <= min_step_voxels:
            break
        previous = current
    current.stats["rmse_change"] = change
    current.stats["converged"] = bool(change < tol)
    return current, step
