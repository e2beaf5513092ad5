"""The Voxel Optics render kernel: a compiled (numba), multi-threaded direct volume ray caster for every optical mode.

It renders exactly what core.reference renders (same rays, clipping, segments, sampling,
classification and compositing; docs/CONVENTIONS.md), in float32 data / float64 accumulation,
with the accelerations that make it fast: per-step opacity-corrected lookup tables, empty-space
skipping over macrocells, early ray termination and in-kernel ray generation.

Use::

    scene = prepare(volume_data, index_to_world, tf)                 # once per volume + TF
    image, alpha, stats = render(scene, camera, "EMISSION_ABSORPTION")

Formulas (Δ = step_voxels × voxel_size scene units; σ = −ln(1 − α)/Δ0, Δ0 = tf.unit_distance_voxels
× voxel_size; a segment k has length Δ_k, Δ except the first (u·Δ, u the jitter phase) and the
last (truncated at the ray's exit); core.march):

- rays: pixel centres of core.camera.Camera (perspective or orthographic, shift, sensor fit,
  clip_start/clip_end as depths), computed in the kernel; clipped to the cell box −0.5 … n − 0.5
  in index space (inverse of ``index_to_world``), to [0, clip length] and to the cutting planes
  (kept side dot(x − p, n) ≥ 0) analytically, so a camera inside the volume works.
- sampling: trilinear interpolation of the stored grid (float64 arithmetic), clamp-to-edge; a NaN/inf
  in the stencil makes the sample void (empty).
- classification 'POST': the sample's value v at the segment midpoint is looked up in the
  transfer-function table (tf.lut, texel-centre convention, placed so that texel 0 and n − 1 sit
  on the TF's first and last control values; linear interpolation between texels). Full segments
  read a per-step table of α′_i = 1 − e^(−σ_i Δ) = 1 − (1 − α_i)^(Δ/Δ0) and premultiplied colour
  c_i·α′_i (rebuilt when the step changes); first/last segments use 1 − e^(−σ(v)Δ_k).
- 'PREINTEGRATED': values at both segment ends, the transfer function as
  core.preintegrate.sampled_tf samples it (the reference's nodes): optical depth Δ_k × its mean σ
  over [v_f, v_b]; colour by one Moreland–Angel piece when both ends lie in one cell of the nodes,
  else from its full table, first/last segments on 32 Moreland–Angel pieces (Ψ table).
- 'PARTIAL': one Moreland–Angel segment: C = c_f·(1 − Ψ) + c_b·(Ψ − ζ), α = 1 − ζ,
  ζ = e^(−(σ_f + σ_b)·Δ_k/2), Ψ = Ψ(σ_b Δ_k, σ_f Δ_k) from core.preintegrate.psi_table (kernel only;
  not in core.reference, which it approaches as Δ → 0).
- compositing (front to back, core.composite): over C ← C + T·C_k, T ← T·(1 − α′_k), P = C + T·B,
  alpha = 1 − T (EMISSION_ABSORPTION, SHADED, SHADOWS); XRAY P = e^(−Στ_k); EMISSION P = Σ c·σ·Δ_k + B;
  MIP/MINIP c(max/min v); AVERAGE c(Σ v Δ_k / Σ Δ_k); ISOSURFACE the first crossing (24 bisections,
  final linear step), two-sided Blinn–Phong in colour c(iso).
- shading: ∇f by interpolated central differences on the fly, scene space ∇f = A^(−T)∇_index f,
  n = −∇f/|∇f| where |∇f| > ε (ε = gradient_epsilon × TF span / voxel_size), else 0;
  C_k ← C_k·(k_a + k_d·max(0, n·l)) + k_s·max(0, n·h)^p·α′_k, h = normalize(l + v).
- SHADOWS: first a compiled light pass, T_light = exp(−∫σ) from every voxel centre toward the
  light (to the edge of the kept volume; stopped at the render's early-termination threshold),
  then C_k ← C_k·T_light(x_mid), T_light trilinear.

Storage: the grid is kept in 8³ bricks (a ray in any direction reads nearby memory), as int16
(value = stored + offset) when every value is a whole number within a span of 65 536 — scans of
uint8/int16/uint16, and Blender's float grids of them — else float32; both read exactly the
values given (:func:`store`, :func:`address_tables`).

Accelerations: ``early_termination`` (stop once alpha ≥ threshold: error ≤ (1 − threshold) × the
brightest colour behind; XRAY, EMISSION_ABSORPTION, SHADED, SHADOWS; SHADOWS' light rays stop at
the same threshold, so its bound is 2·(1 − threshold)); ``empty_space_skipping``: macrocells
(about 3 steps a side in space, so anisotropic grids get anisotropic cells: :func:`macrocell_shape`;
MIP/MINIP's three times that)
whose table opacity is zero over their [min, max] — checked on the table nodes actually
interpolated, so skipping never changes a sample's classification — are crossed in one jump to the
first segment beyond them, and a ray in empty space leaps over the whole box of empty cells around
it (a chessboard distance map, :func:`leap_distances`), and through the whole box of non-empty
cells around it without a look at each; cells are walked by a 3D DDA. MIP/MINIP take
a ray's cells brightest (darkest) first and stop once no cell left can beat the running max (min)
or it reaches the volume's max (min) — the same samples' extremum, so the same image, from fewer
samples; ISOSURFACE leaps over cells without a crossing. ``jitter`` (deterministic per-pixel phase
u ∈ (0, 1] from a hash of the pixel index and ``seed``).

JIT: the compiled functions are cached on disk (numba ``cache=True``) in ``__pycache__`` beside
engine/jit; when that folder is read-only numba falls back to its user-wide cache. Set the environment
variable ``NUMBA_CACHE_DIR``, or call :func:`configure_cache_dir` before engine.jit is first imported (the
Blender side does when the extension is enabled: its user folder, which survives updates), to choose it.
:func:`warm_up` compiles (or loads) everything and reports the seconds it took.
"""

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..core import modes, preintegrate
from ..core.camera import Camera
from ..core.composite import ShadingParams
from ..core.geometry import plane_point_normal, unit_vector
from ..core.labelled import MODES as LABELLED_MODES
from ..core.reference import (
    DEFAULT_TERMINATION_OPACITY,
    LIT_ONLY,
    check_lit,
    lit_from_shadows,
    termination_depth,
    termination_opacity,
    voxel_size_of,
)
from ..core.transfer2d import is_2d
from . import methods

MODES = modes.RENDERER_BY_NAME["VOXEL_OPTICS"].modes
CLASSIFICATIONS = modes.RENDERER_BY_NAME["VOXEL_OPTICS"].classifications
TERMINATING_MODES = modes.names(renderer="VOXEL_OPTICS", terminating=True)
DEFAULT_LUT_SIZE = 4096
DEFAULT_MACROCELL = 3
COARSE = 3
"""MIP/MINIP's cells: COARSE × DEFAULT_MACROCELL steps a side."""
PREINTEGRATION_PIECES = preintegrate.PREINTEGRATION_PIECES
PSI_TABLE_SIZE = 256
BAND_ROWS = 32
"""Rows per kernel call when a tile_callback is given (progress and cancellation between bands)."""
CHUNK_PIXELS = 256
"""Pixels per work item handed to a thread (dynamic scheduling balances the load)."""

_jit_module = None


_cache_dir = None
"""The folder configure_cache_dir chose (None: NUMBA_CACHE_DIR, else numba's default)."""


def configure_cache_dir(path=None):
    """Choose where numba caches the compiled kernel; returns the folder in force (None: numba's default).

    The kernel's functions take the folder as they are made, when engine.jit is first imported (by
    :func:`available`, :func:`prepare` or a render): call this before that, e.g. when the extension is enabled.
    The folder is numba's cache folder only while engine.jit is made, so other numba users in the process keep
    theirs. ``path`` None keeps the folder chosen before, else ``NUMBA_CACHE_DIR`` from the environment, else
    numba's default (``__pycache__`` beside engine/jit, or numba's user-wide cache when that is read-only).
    Once engine.jit exists the folder is fixed: the one in force is returned.
    """
    global _cache_dir
    if _jit_module is not None:
        return os.path.dirname(_jit_module.CACHE_DIR)
    if path is not None:
        os.makedirs(path, exist_ok=True)
        _cache_dir = str(path)
    return _cache_dir or os.environ.get("NUMBA_CACHE_DIR") or None


def _jit():
    """The compiled module (imports numba on first use, with a clear message when it is missing)."""
    global _jit_module
    if _jit_module is None:
        import numba.core.config as config

        previous = config.CACHE_DIR
        if _cache_dir:
            config.CACHE_DIR = _cache_dir  # engine.jit reads it as it makes its functions (and restores it)
        try:
            from . import jit
        finally:
            config.CACHE_DIR = previous
        _jit_module = jit
    return _jit_module


def available():
    """True when numba can be imported (the engine can render)."""
    try:
        _jit()
    except ImportError:
        return False
    return True


# -- prepared scene -----------------------------------------------------------------------------------


@dataclass(eq=False)
class KernelScene:
    """Everything the kernel reads, prepared once per volume and transfer function.

    data            the grid in bricks, 1D (:func:`store`): int16 where every value is a whole number within
                    a span of 65 536 (value = stored + value_offset), else float32 with non-finite values as NaN.
    grid_shape      (nx, ny, nz); addresses the three address tables of the bricks (:func:`address_tables`).
    index_to_world  4×4 float64 index → scene matrix; world_to_index its inverse.
    voxel_size      scene units per voxel (steps and the TF's reference length).
    step_voxels     default step Δ in voxels.
    tf              the TransferFunction; lut_* its tables (see :func:`prepare`).
    cell_min/max    float32 macrocell min/max (core.march.Macrocells); cell_size (sx, sy, sz) voxels per axis.
    cell_empty      uint8 per macrocell: 1 where the table opacity is 0 over [min, max] ('POST', 'PARTIAL').
    cell_leap       uint8 per macrocell (:func:`leap_codes`): the box of cells around it that are all empty, or all
                    not, which a ray crosses without looking at each.
    channels        a multichannel volume's visible channels (:func:`prepare_channels`): (C, n) float32, each row
                    laid out as ``data``; channel_offsets (C,); channel_tables (lo (C,), scale (C,), colour
                    (C, n, 3), σ (C, n)). None for one field.
    labels          an intensity coloured by its label map (:func:`prepare_labelled`): each voxel's label index,
                    float32 laid out as ``data``; label_tables (colour (L, 3), keep (L,), weight (L,)). None for none.
    """

    data: np.ndarray
    index_to_world: np.ndarray
    world_to_index: np.ndarray
    voxel_size: float
    step_voxels: float
    tf: object
    lut_lo: float
    lut_scale: float
    lut_color: np.ndarray
    lut_sigma: np.ndarray
    lut_alpha: np.ndarray
    cell_size: tuple
    cell_min: np.ndarray
    cell_max: np.ndarray
    cell_empty: np.ndarray
    value_range: tuple
    preintegration_table_size: int = 256
    cell_leap: np.ndarray = None
    grid_shape: tuple = None
    addresses: tuple = None
    value_offset: float = 0.0
    nearest: bool = False
    channels: np.ndarray = None
    channel_offsets: np.ndarray = None
    channel_tables: tuple = None
    labels: np.ndarray = None
    label_tables: tuple = None
    _step_tables: dict = field(default_factory=dict, repr=False)
    _preintegration: dict = field(default_factory=dict, repr=False)
    _psi: object = field(default=None, repr=False)
    _methods: dict = field(default_factory=dict, repr=False)
    """engine/methods.py's slices and spans, per orientation."""

    @property
    def shape(self):
        return self.grid_shape

    def unbrick(self, flat):
        """A bricked 1D array laid out as :attr:`data` (e.g. the light pass) as an (nx, ny, nz) array."""
        ax, ay, az = self.addresses
        nx, ny, nz = self.grid_shape
        index = ax[1 : nx + 1, None, None] + ay[None, 1 : ny + 1, None] + az[None, None, 1 : nz + 1]
        return flat[index]

    def step(self, step_voxels=None):
        """Δ in scene units."""
        return float(self.step_voxels if step_voxels is None else step_voxels) * self.voxel_size

    def with_transfer_function(self, tf, lut_size=None):
        """A scene sharing this one's grid and macrocells with another transfer function (fast TF edits)."""
        lut_size = self.lut_color.shape[0] if lut_size is None else int(lut_size)
        lut = _tf_tables(tf, self.voxel_size, lut_size)
        scene = KernelScene(
            self.data,
            self.index_to_world,
            self.world_to_index,
            self.voxel_size,
            self.step_voxels,
            tf,
            *lut,
            self.cell_size,
            self.cell_min,
            self.cell_max,
            None,
            self.value_range,
            self.preintegration_table_size,
            grid_shape=self.grid_shape,
            addresses=self.addresses,
            value_offset=self.value_offset,
            nearest=self.nearest,
        )
        scene.cell_empty = _empty_cells(scene)
        scene.cell_leap = leap_codes(scene.cell_empty)
        return scene

    def no_leap(self):
        """All-zero leap map (modes whose skipping test is per cell and dynamic: AVERAGE)."""
        found = getattr(self, "_no_leap", None)
        if found is None:
            found = self._no_leap = np.zeros(self.cell_min.shape, dtype=np.uint8)
        return found

    def coarse_cells(self):
        """(min, max, cell size, all-zero leap map) of cells COARSE times the macrocells' size a side, for MIP and
        MINIP.

        Their brightest-first walk pays per cell along a ray, and gains little from finer cells; a coarse cell's
        min/max are those of the COARSE³ macrocells it covers (their voxel aprons make up its own).
        """
        found = getattr(self, "_coarse", None)
        if found is None:
            f = COARSE
            counts = [-(-n // f) for n in self.cell_min.shape]
            pad = [(0, f * c - n) for c, n in zip(counts, self.cell_min.shape)]
            low = (
                np.pad(self.cell_min, pad, constant_values=np.inf)
                .reshape(counts[0], f, counts[1], f, counts[2], f)
                .min(axis=(1, 3, 5))
            )
            high = (
                np.pad(self.cell_max, pad, constant_values=-np.inf)
                .reshape(counts[0], f, counts[1], f, counts[2], f)
                .max(axis=(1, 3, 5))
            )
            found = self._coarse = (
                np.ascontiguousarray(low, dtype=np.float32),
                np.ascontiguousarray(high, dtype=np.float32),
                tuple(f * v for v in self.cell_size),
                np.zeros(counts, dtype=np.uint8),
            )
        return found

    def iso_leap(self, iso_value):
        """Leap map of the cells without a crossing of ``iso_value`` (ISOSURFACE's static skipping)."""
        iso = np.float32(iso_value)
        blank = (self.cell_max < iso) | (self.cell_min >= iso) | (self.cell_min > self.cell_max)
        return leap_codes(blank)

    # -- step-dependent tables (cached)

    def step_table(self, step):
        """(n, 4) float32: premultiplied colour c_i·α′_i and α′_i = 1 − e^(−σ_i·Δ) for segments of length ``step``."""
        key = float(step)
        table = self._step_tables.get(key)
        if table is None:
            opacity = -np.expm1(-self.lut_sigma.astype(np.float64) * key)
            table = np.empty((len(opacity), 4), dtype=np.float32)
            table[:, :3] = self.lut_color * opacity[:, None]
            table[:, 3] = opacity
            if len(self._step_tables) > 8:
                self._step_tables.clear()
            self._step_tables[key] = table
        return table

    def psi_table(self):
        if self._psi is None:
            self._psi = np.ascontiguousarray(preintegrate.psi_table(PSI_TABLE_SIZE), dtype=np.float64)
        return self._psi

    def preintegration(self, step):
        """core.reference's pre-integration for segments of length ``step`` (cached): the transfer function as
        core.preintegrate.SampledTransferFunction samples it, its full table, and the macrocells it leaves
        empty."""
        key = float(step)
        found = self._preintegration.get(key)
        if found is not None:
            return found
        nodes = preintegrate.sampled_tf(self.tf, self.voxel_size, self.value_range, self.preintegration_table_size)
        # a macrocell is empty for pre-integration when σ is 0 on every node any lookup in it can touch
        empty = ~nodes.touches_opacity(self.cell_min, self.cell_max)
        found = {
            "nodes": nodes,
            "table": np.ascontiguousarray(nodes.table(key), dtype=np.float32),
            "leap": leap_codes(empty),
        }
        if len(self._preintegration) > 4:
            self._preintegration.clear()
        self._preintegration[key] = found
        return found


BRICK = 8
"""Edge of the bricks the grid is stored in (voxels): a ray in any direction reads neighbouring memory."""
INT16_SPAN = 65535


def store(volume_data):
    """(stored (nx, ny, nz) array, value offset): the grid in the smallest form the kernel reads exactly.

    Whole numbers spanning at most 65 536 values (uint8/int16/uint16 scans, and float grids holding
    them, as Blender's grids of such scans do) become int16 with value = stored + offset; anything
    else float32, non-finite values as NaN (void).
    """
    data = np.asarray(volume_data)
    if data.ndim != 3:
        raise ValueError(f"the kernel renders 3D grids (nx, ny, nz), found shape {data.shape}")
    if data.dtype.kind not in "fiub":
        raise ValueError(f"the volume must hold numbers, found dtype {data.dtype}")
    if data.size and data.dtype.kind in "iub":
        lo, hi = int(data.min()), int(data.max())
    elif data.size and data.dtype.kind == "f" and np.isfinite(lo_hi := (data.min(), data.max())).all():
        lo, hi = lo_hi
        whole = float(lo) == math.floor(lo) and np.array_equal(data, np.floor(data))
        lo, hi = (int(lo), int(hi)) if whole else (None, None)
    else:
        lo = hi = None
    if lo is not None and hi - lo <= INT16_SPAN:
        offset = 0 if (lo >= -32768 and hi <= 32767) else lo + 32768
        return np.ascontiguousarray(data - offset, dtype=np.int16), float(offset)
    stored = np.ascontiguousarray(data, dtype=np.float32)
    if not np.isfinite(stored).all():
        stored = np.where(np.isfinite(stored), stored, np.float32(np.nan)).astype(np.float32)
    return stored, 0.0


def address_tables(shape, brick=BRICK):
    """(ax, ay, az) int64: voxel (i, j, k) of a grid stored in brick³ bricks sits at ax[i + 1] + ay[j + 1] + az[k + 1].

    Bricks are in C order, voxels within a brick too; each table has n + 3 entries for indices
    −1 … n + 1, the ends repeating the edge voxel (clamp-to-edge without a branch).
    """
    counts = [-(-n // brick) for n in shape]
    brick_volume = brick**3
    strides = (counts[1] * counts[2] * brick_volume, counts[2] * brick_volume, brick_volume)
    inner = (brick * brick, brick, 1)
    tables = []
    for n, stride, step in zip(shape, strides, inner):
        index = np.clip(np.arange(-1, n + 2), 0, n - 1)
        tables.append(np.ascontiguousarray((index // brick) * stride + (index % brick) * step, dtype=np.int64))
    return tuple(tables)


def to_bricks(stored, brick=BRICK):
    """``stored`` (nx, ny, nz) as one 1D array in the layout of :func:`address_tables` (edge-padded bricks)."""
    counts = [-(-n // brick) for n in stored.shape]
    padded = np.pad(stored, [(0, c * brick - n) for c, n in zip(counts, stored.shape)], mode="edge")
    bricks = padded.reshape(counts[0], brick, counts[1], brick, counts[2], brick).transpose(0, 2, 4, 1, 3, 5)
    return np.ascontiguousarray(bricks).reshape(-1)


def _tf_tables(tf, voxel_size, n):
    """(lo, scale, colour (n, 3), σ (n,), α (n,)): tf.lut with texel 0 on the first and texel n − 1 on the last TF
    value."""
    if n < 2:
        raise ValueError(f"lut_size must be >= 2, found {n}")
    if is_2d(tf):  # a 2D transfer function: its colours and, for skipping, its largest opacity at each value
        tf = tf.envelope()
    lo, hi = tf.value_range
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    spacing = (hi - lo) / (n - 1)
    _, _, rgba = tf.lut(n, value_range=(lo - 0.5 * spacing, hi + 0.5 * spacing), thickness=True)
    color = np.ascontiguousarray(rgba[:, :3], dtype=np.float32)
    thickness = rgba[:, 3].astype(np.float64)
    sigma = np.ascontiguousarray(thickness / tf.reference_length(voxel_size), dtype=np.float32)
    return float(lo), float(1.0 / spacing), color, sigma, np.ascontiguousarray(-np.expm1(-thickness), dtype=np.float32)


LEAP_CAP = 255


def leap_distances(empty):
    """uint8 per cell: 0 where ``empty`` is False, else the Chebyshev distance (in cells) to the nearest
    cell that is not empty, capped at LEAP_CAP (also where no cell is non-empty).

    A cell at distance d has only empty cells within d − 1 of it, so a ray may leave that (2d − 1)³ box
    of cells in one jump ("proximity clouds", Cohen & Sheffer 1994; chessboard distance, exact by
    dilating the non-empty cells one ring at a time).
    """
    empty = np.asarray(empty, dtype=bool)
    leap = np.where(empty, LEAP_CAP, 0).astype(np.uint8)
    covered = ~empty
    if not covered.any():
        return leap
    for ring in range(1, LEAP_CAP):
        grown = covered.copy()
        for axis in range(3):  # the cube dilation is separable: one cell along each axis in turn
            moved = np.zeros_like(grown)
            front = [slice(None)] * 3
            back = [slice(None)] * 3
            front[axis], back[axis] = slice(1, None), slice(None, -1)
            moved[tuple(front)] |= grown[tuple(back)]
            moved[tuple(back)] |= grown[tuple(front)]
            grown |= moved
        new = grown & ~covered
        if not new.any():
            break
        leap[new] = ring
        covered = grown
    return np.ascontiguousarray(leap)


LEAP_CODE_CAP = 127
DENSE = 128


def leap_codes(empty):
    """uint8 per cell for the kernel's walk: d = 1 … 127 where ``empty`` (the cells within d − 1 of it are all
    empty), 128 + d where not (the cells within d − 1 of it are all not empty); d is the chessboard distance to
    the nearest cell of the other kind (:func:`leap_distances`), at most 127."""
    empty = np.asarray(empty, dtype=bool)
    to_full = np.minimum(leap_distances(empty), LEAP_CODE_CAP)
    to_empty = np.minimum(leap_distances(~empty), LEAP_CODE_CAP)
    return np.ascontiguousarray(np.where(empty, to_full, DENSE + to_empty), dtype=np.uint8)


def macrocell_shape(index_to_world, voxel_size, macrocell=None):
    """(sx, sy, sz) voxels per macrocell axis.

    ``macrocell`` an int: that many voxels on every axis; a 3-sequence: per axis; None: about
    DEFAULT_MACROCELL voxel sizes (steps) along each axis in scene units, so that cells of an
    anisotropic grid (the chest CT: 0.57 × 0.57 × 5 mm) are near cubes in space, which a ray crosses
    in as many steps whatever its direction.
    """
    if macrocell is None:
        spacing = np.linalg.norm(np.asarray(index_to_world, dtype=np.float64)[:3, :3], axis=0)
        spacing = np.where(spacing > 0, spacing, voxel_size)
        sizes = np.maximum(1, np.rint(DEFAULT_MACROCELL * voxel_size / spacing)).astype(int)
        return tuple(int(v) for v in sizes)
    sizes = np.broadcast_to(np.asarray(macrocell), (3,))
    if not np.all(np.asarray(sizes) == np.round(sizes)) or np.any(sizes < 1):
        raise ValueError(f"macrocell must be a whole number of voxels >= 1 (or three of them), found {macrocell}")
    return tuple(int(v) for v in sizes)


def _empty_cells(scene):
    touched = preintegrate.touches_nonzero(
        scene.lut_alpha > 0, scene.lut_lo, scene.lut_scale, scene.cell_min, scene.cell_max
    )
    return np.ascontiguousarray(~touched, dtype=np.uint8)


def prepare(
    volume_data,
    index_to_world,
    tf,
    voxel_size=None,
    step_voxels=1.0,
    *,
    macrocell=None,
    lut_size=DEFAULT_LUT_SIZE,
    preintegration_table_size=256,
    sampling="LINEAR",
):
    """A :class:`KernelScene` for ``volume_data`` (nx, ny, nz) seen through ``index_to_world`` with ``tf``.

    volume_data     3D array of any numeric dtype (converted to float32; NaN/inf are void).
    index_to_world  4×4 index → scene matrix (Blender's object matrix, diag(s, s, s, 1) @ affine).
    tf              core.transfer.TransferFunction.
    voxel_size      scene units per voxel (default: mean spacing of index_to_world).
    step_voxels     default step in voxels (render may override it).
    macrocell       macrocell edge in voxels for empty-space skipping: an int, three ints, or None (about
                    DEFAULT_MACROCELL steps a side in scene units; :func:`macrocell_shape`).
    lut_size        texels of the transfer-function table (4096: table error ≪ 1e-4 for usual TFs).
    preintegration_table_size  n of the n × n full pre-integration table (core.reference's default 256).
    sampling        "LINEAR" (trilinear) or "NEAREST" (the nearest voxel's value: label maps, core.labels; then
                    classified per sample only, as pre-integration would pass through the labels between two).
    """
    if sampling not in ("LINEAR", "NEAREST"):
        raise ValueError(f"sampling must be 'LINEAR' or 'NEAREST', found {sampling!r}")
    stored, value_offset = store(volume_data)
    index_to_world = np.asarray(index_to_world, dtype=np.float64)
    if index_to_world.shape != (4, 4):
        raise ValueError(f"index_to_world must be 4×4, found {index_to_world.shape}")
    voxel_size = voxel_size_of(index_to_world) if voxel_size is None else float(voxel_size)
    if not step_voxels > 0:
        raise ValueError(f"step_voxels must be > 0, found {step_voxels}")
    cell_size = macrocell_shape(index_to_world, voxel_size, macrocell)
    jit = _jit()
    counts = tuple(-(-n // s) for n, s in zip(stored.shape, cell_size))
    cell_min = np.empty(counts, dtype=np.float32)
    cell_max = np.empty(counts, dtype=np.float32)
    jit.macrocells(stored, *cell_size, cell_min, cell_max)
    if value_offset:
        cell_min += np.float32(value_offset)
        cell_max += np.float32(value_offset)
    finite = cell_min <= cell_max
    value_range = (float(cell_min[finite].min()), float(cell_max[finite].max())) if finite.any() else (0.0, 0.0)
    scene = KernelScene(
        to_bricks(stored),
        index_to_world,
        np.linalg.inv(index_to_world),
        voxel_size,
        float(step_voxels),
        tf,
        *_tf_tables(tf, voxel_size, int(lut_size)),
        cell_size,
        cell_min,
        cell_max,
        None,
        value_range,
        int(preintegration_table_size),
        grid_shape=stored.shape,
        addresses=address_tables(stored.shape),
        value_offset=value_offset,
        nearest=sampling == "NEAREST",
    )
    scene.cell_empty = _empty_cells(scene)
    scene.cell_leap = leap_codes(scene.cell_empty)
    return scene


def prepare_labelled(volume_data, index_to_world, labelled, voxel_size=None, step_voxels=1.0, **options):
    """A :class:`KernelScene` of an intensity volume coloured by its label map (core.labelled.
    LabelledTransferFunction ``labelled``, whose indices lie on ``volume_data``'s voxels): post-classified in
    core.labelled.MODES; skipping by the intensity's transfer function (a label cut away only removes opacity)."""
    data = np.asarray(volume_data)
    if labelled.indices.shape != data.shape[:3]:
        raise ValueError(f"the labels must be shaped as the volume {data.shape[:3]}, found {labelled.indices.shape}")
    scene = prepare(data, index_to_world, labelled.tf, voxel_size, step_voxels, **options)
    scene.tf = labelled  # (what the engine classifies with; the tables are the intensity's)
    scene.labels = to_bricks(np.ascontiguousarray(labelled.indices, dtype=np.float32))
    weight = labelled.strength * labelled.labelled.astype(np.float64)
    scene.label_tables = tuple(
        np.ascontiguousarray(a, dtype=np.float64) for a in (labelled.colours, labelled.keep, weight)
    )
    return scene


CHANNEL_MODES = ("EMISSION_ABSORPTION", "EMISSION", "XRAY")
"""The modes the kernel marches a multichannel volume's channels together in (post-classified, no skipping: the
macrocells hold one field's range); the projections are each channel's own render (engine/blender.py)."""


def prepare_channels(
    volume_data, index_to_world, channels, voxel_size=None, step_voxels=1.0, *, lut_size=DEFAULT_LUT_SIZE
):
    """A :class:`KernelScene` of a multichannel volume: ``volume_data`` (nx, ny, nz, C) under ``channels``
    (core.channels.Channels), its visible channels marched together in :data:`CHANNEL_MODES` (the additive model,
    core.reference_channels). The first channel is also the scene's one field (its box, its voids)."""
    data = np.asarray(volume_data)
    if data.ndim != 4 or data.shape[3] != channels.count:
        raise ValueError(
            f"{channels.count} channels need values shaped (nx, ny, nz, {channels.count}), found {data.shape}"
        )
    shown = channels.shown
    if not shown:
        raise ValueError("no channel is shown: nothing to march (show one, or render the background)")
    scene = prepare(
        np.ascontiguousarray(data[..., 0]), index_to_world, channels.tfs[0], voxel_size, step_voxels, lut_size=lut_size
    )
    rows = [to_bricks(np.ascontiguousarray(data[..., c], dtype=np.float32)) for c in shown]
    scene.channels = np.ascontiguousarray(np.stack(rows))
    scene.channel_offsets = np.zeros(len(shown))
    tables = [_tf_tables(channels.tfs[c], scene.voxel_size, int(lut_size)) for c in shown]
    scene.channel_tables = (
        np.array([t[0] for t in tables], dtype=np.float64),
        np.array([t[1] for t in tables], dtype=np.float64),
        np.ascontiguousarray(np.stack([t[2] for t in tables])),
        np.ascontiguousarray(np.stack([t[3] for t in tables])),
    )
    return scene


def with_transfer_function(scene, tf, lut_size=DEFAULT_LUT_SIZE):
    """``scene`` classified by another ``tf``: new tables and empty-cell codes, the bricks and macrocells shared
    (a stop edit in the UI redraws the preview from this, without reading or storing the grid again)."""
    tables = _tf_tables(tf, scene.voxel_size, int(lut_size))
    fields = dict(zip(("lut_lo", "lut_scale", "lut_color", "lut_sigma", "lut_alpha"), tables))
    changed = dataclasses.replace(
        scene, tf=tf, **fields, cell_empty=None, cell_leap=None, _step_tables={}, _preintegration={}, _psi=None
    )
    changed.cell_empty = _empty_cells(changed)
    changed.cell_leap = leap_codes(changed.cell_empty)
    return changed


# -- render ---------------------------------------------------------------------------------------------


def _plane_rows(cutting_planes):
    """(k, 6) float64 rows (point, unit normal) of cutting planes given as core.reference accepts them."""
    rows = [
        np.concatenate([point.reshape(3), normal.reshape(3)])
        for point, normal in map(plane_point_normal, cutting_planes)
    ]
    if len(rows) > 8:
        raise ValueError(f"at most 8 cutting planes, found {len(rows)}")
    return np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, 6))


def _view(scene, camera=None):
    """The kernel's View record: the scene's transforms and, where given, the camera."""
    jit = _jit()
    values = {}
    if camera is not None:
        values = {name: getattr(camera, name) for name in ("shift_x", "shift_y", "clip_start", "clip_end")}
        values.update(rotation=camera.rotation.reshape(-1), location=camera.location, pixel_size=camera.pixel_size())
        values.update(fit_px=camera.resolution_x if camera.fit_is_horizontal() else camera.resolution_y)
        values.update(width=camera.resolution_x, height=camera.resolution_y, perspective=camera.type == "PERSP")
    if scene is not None:
        values["world_to_index"] = scene.world_to_index[:3, :].reshape(-1)
        values["index_to_world"] = scene.index_to_world[:3, :].reshape(-1)
    return jit.make(jit.View, **values)


def _settings(scene, step, mode, classification, skip, threshold, **values):
    """The kernel's Settings record: the mode's and classification's codes, skipping, early termination at
    opacity ``threshold`` (None: off), the scene's value range; ``values`` the rest (jitter, seed,
    background, light_pass)."""
    jit = _jit()
    return jit.make(
        jit.Settings,
        mode=jit.MODE_CODES[mode],
        classification=jit.CLASSIFICATION_CODES[classification],
        skip=skip,
        stop_at_extremum=skip,
        chunk=CHUNK_PIXELS,
        step=step,
        t_stop=-1.0 if threshold is None else 1.0 - threshold,
        depth_stop=math.inf if threshold is None else termination_depth(threshold, mode),
        value_min=scene.value_range[0],
        value_max=scene.value_range[1],
        tf2d=is_2d(scene.tf),
        **values,
    )


def _shading(scene, shading=ShadingParams(), to_light=None, iso_value=None):
    """The kernel's Shading record: Blinn–Phong, the light (None: a headlight), the iso-surface."""
    jit = _jit()
    shininess = float(shading.shininess)
    return jit.make(
        jit.Shading,
        epsilon=shading.gradient_threshold(scene.tf.value_range, scene.voxel_size),
        ambient=shading.ambient,
        diffuse=shading.diffuse,
        specular=shading.specular,
        shininess=shininess,
        shininess_int=int(shininess) if shininess.is_integer() and 0 <= shininess <= 4096 else -1,
        headlight=to_light is None,
        to_light=(0.0, 0.0, 0.0) if to_light is None else to_light,
        gradient_to_world=np.linalg.inv(scene.index_to_world[:3, :3]).reshape(-1),
        iso_value=0.0 if iso_value is None else float(iso_value),
        iso_color=(0.0, 0.0, 0.0) if iso_value is None else scene.tf.color(np.array([float(iso_value)]))[0],
    )


def _grid(scene):
    jit = _jit()
    channels, offsets = scene.channels, scene.channel_offsets
    if channels is None:
        channels, offsets = _dummies()["channels"], _dummies()["channel_offsets"]
    labels = _dummies()["labels"] if scene.labels is None else scene.labels
    return jit.Grid(
        scene.data, *scene.addresses, float(scene.value_offset), int(scene.nearest), channels, offsets, labels
    )


_DUMMY = {}


def _dummies():
    if not _DUMMY:
        _DUMMY["table"] = np.zeros((2, 2, 4), dtype=np.float32)
        _DUMMY["nodes"] = (np.zeros((2, 3)), np.zeros(2), np.zeros(2))
        _DUMMY["psi"] = np.zeros((2, 2), dtype=np.float64)
        _DUMMY["light"] = np.ones(1, dtype=np.float32)
        _DUMMY["channels"] = np.zeros((0, 1), dtype=np.float32)
        _DUMMY["channel_offsets"] = np.zeros(0)
        _DUMMY["table2d"] = (np.zeros((2, 2), dtype=np.float32), 0.0, 1.0, 1.0)
        _DUMMY["labels"] = np.zeros(1, dtype=np.float32)
        _DUMMY["label_tables"] = (np.zeros((1, 3)), np.ones(1), np.zeros(1))
        _DUMMY["channel_tables"] = (
            np.zeros(0),
            np.zeros(0),
            np.zeros((0, 2, 3), np.float32),
            np.zeros((0, 2), np.float32),
        )
    return _DUMMY


def _tables(scene, step, classification):
    """(the kernel's Tables record, the leap codes of the cells empty) for ``classification``."""
    jit = _jit()
    dummies = _dummies()
    values = dict(
        color=scene.lut_color,
        sigma=scene.lut_sigma,
        step_rgba=scene.step_table(step),
        lo=scene.lut_lo,
        scale=scene.lut_scale,
        preint=dummies["table"],
        node_color=dummies["nodes"][0],
        node_sigma=dummies["nodes"][1],
        node_lo=0.0,
        node_scale=1.0,
        s=dummies["nodes"][2],
        psi=scene.psi_table() if classification in ("PARTIAL", "PREINTEGRATED") else dummies["psi"],
        pieces=PREINTEGRATION_PIECES,
    )
    lo, scale, color, sigma = dummies["channel_tables"] if scene.channels is None else scene.channel_tables
    values.update(channel_lo=lo, channel_scale=scale, channel_color=color, channel_sigma=sigma)
    table2d, lo2d, scale2d, gscale2d = scene.tf.table(scene.voxel_size) if is_2d(scene.tf) else dummies["table2d"]
    values.update(opacity2d=table2d, lo2d=lo2d, scale2d=scale2d, gscale2d=gscale2d, voxel_size=scene.voxel_size)
    colours, keep, weight = dummies["label_tables"] if scene.labels is None else scene.label_tables
    values.update(label_color=colours, label_keep=keep, label_weight=weight)
    leap = scene.cell_leap
    if classification == "PREINTEGRATED":
        pre = scene.preintegration(step)
        nodes = pre["nodes"]
        values.update(
            preint=pre["table"],
            node_color=nodes.colors,
            node_sigma=nodes.sigma,
            node_lo=nodes.lo,
            node_scale=1.0 / nodes.spacing,
            s=nodes.sigma_integral,
        )
        leap = pre["leap"]
    return jit.make(jit.Tables, **values), leap


def _cells(scene, mode, leap, iso_value):
    """The kernel's Cells record the mode skips space with: MIP/MINIP's coarse cells, none for AVERAGE, the
    iso value's for ISOSURFACE, else the classification's (``leap``)."""
    jit = _jit()
    cell_min, cell_max, cell_size = scene.cell_min, scene.cell_max, scene.cell_size
    if mode in ("MIP", "MINIP"):
        cell_min, cell_max, cell_size, leap = scene.coarse_cells()
    elif mode == "AVERAGE":
        leap = scene.no_leap()
    elif mode == "ISOSURFACE":
        leap = scene.iso_leap(iso_value)
    return jit.Cells(cell_min, cell_max, leap, *(int(n) for n in cell_size))


def _light_pass(
    scene,
    to_light,
    *,
    step_voxels=None,
    cutting_planes=(),
    classification="POST",
    empty_space_skipping=True,
    early_termination=None,
    threads=None,
):
    """The light pass into a bricked array laid out as scene.data: (T_light, samples)."""
    jit = _jit()
    step = scene.step(step_voxels)
    threshold = termination_opacity(early_termination)
    settings = _settings(scene, step, "XRAY", classification, empty_space_skipping, threshold, light_pass=True)
    settings = settings._replace(stop_at_extremum=0)
    shading = jit.make(jit.Shading, to_light=unit_vector(to_light, "to_light"))
    tables, leap = _tables(scene, step, classification)
    cells = jit.Cells(scene.cell_min, scene.cell_max, leap, *(int(n) for n in scene.cell_size))
    nx, ny, nz = scene.shape
    out = np.ones(scene.data.shape, dtype=np.float32)  # bricked, as the grid
    counts = np.zeros((nx, ny * nz), dtype=np.int32)
    image = np.empty((1, 1, 3), dtype=np.float32)
    alpha = np.empty((1, 1), dtype=np.float32)
    stopped = np.empty((1, 1), dtype=np.uint8)
    view = _view(scene)
    records = (settings, shading, view, _grid(scene), cells, tables, out, _plane_rows(cutting_planes))
    with _chunks(CHUNK_PIXELS, threads):
        jit.run(*records, 0, nx * ny * nz, image, alpha, counts, stopped)
    return out, int(counts.sum(dtype=np.int64))


def light_volume(scene, to_light, **options):
    """SHADOWS' light pass: (T_light float32 (nx, ny, nz), samples). ``to_light`` points toward the light.

    ``early_termination`` (an opacity threshold, True for 0.99, None: off as in core.reference) stops a
    light ray once 1 − T_light reaches it and T_light < 2⁻¹² (core.reference.XRAY_TRANSMITTANCE_FLOOR, the rule of
    X-ray rays): T_light is then off by at most min(1 − threshold, 2⁻¹²). Other
    options as :func:`render` (step_voxels, cutting_planes, classification, empty_space_skipping, threads).
    """
    bricked, samples = _light_pass(scene, to_light, **options)
    return scene.unbrick(bricked), samples


class _chunks:
    """Context: numba's parallel chunk size (dynamic scheduling of prange iterations) and thread count."""

    def __init__(self, size, threads=None):
        self.size, self.threads = size, threads

    def __enter__(self):
        import numba

        self.previous = numba.get_parallel_chunksize()
        numba.set_parallel_chunksize(1)  # (run() hands out work items of settings.chunk pixels itself)
        self.previous_threads = numba.get_num_threads()
        if self.threads is not None:
            numba.set_num_threads(max(1, min(int(self.threads), numba.config.NUMBA_NUM_THREADS)))

    def __exit__(self, *exc):
        import numba

        numba.set_parallel_chunksize(self.previous)
        numba.set_num_threads(self.previous_threads)
        return False


def render(
    scene,
    camera,
    mode,
    *,
    step_voxels=None,
    cutting_planes=(),
    background=(0.0, 0.0, 0.0),
    jitter=False,
    seed=0,
    early_termination=DEFAULT_TERMINATION_OPACITY,
    empty_space_skipping=True,
    classification="POST",
    shading=ShadingParams(),
    light_direction=None,
    iso_value=None,
    tile_callback=None,
    band_rows=BAND_ROWS,
    threads=None,
    phase="HENYEY_GREENSTEIN",
    anisotropy=0.0,
    light_irradiance=1.0,
    method="AUTO",
):
    """Render ``scene`` as ``camera`` sees it in ``mode``: (image (H, W, 3) float32, alpha (H, W) float32, stats).

    camera          core.camera.Camera (its resolution is the image size); row 0 of the image is the top.
    mode            one of MODES.
    step_voxels     step in voxels (default: the scene's).
    cutting_planes  up to 8 (point, normal[, inverted]) tuples, dicts or objects, scene space; the
                    side the normal points to is kept.
    background      RGB behind the volume (XRAY always has a white back-light).
    jitter, seed    deterministic per-pixel phase of the step grid (off for comparisons).
    early_termination  opacity threshold (default 0.99), True (0.99) or None/False (off).
    empty_space_skipping  macrocell skipping (and MIP/MINIP's stop at the volume max/min).
    classification  'POST', 'PREINTEGRATED' or 'PARTIAL' (optical modes; others classify one value).
    shading         core.composite.ShadingParams (SHADED, ISOSURFACE).
    light_direction direction the light travels (scene space); None: headlight (SHADOWS: along the view axis).
    iso_value       ISOSURFACE's data value.
    tile_callback   called as tile_callback(row_start, row_stop, image, alpha) after each band of
                    ``band_rows`` rows; a True return cancels the render (stats['cancelled']).
    threads         worker threads (default: numba's, i.e. all cores; at most NUMBA_NUM_THREADS).
    phase, anisotropy, light_irradiance  LIT: SHADOWS' image with single scattering of the light, E·p(cos θ)
                    per ray (core.reference.lit_from_shadows; core.optics.phase_value's phase functions).

    method          'AUTO' or 'RAY_CASTING' (this function), 'SHEAR_WARP' or 'SPLATTING' (engine/methods.py, which
                    takes cutting_planes, background, early_termination, empty_space_skipping, threads and
                    tile_callback; core.modes.METHODS says which modes).

    stats: samples, light_samples, rays (that reach the volume), rays_total, rays_stopped
    (terminated early / hit), seconds, light_seconds, step, step_voxels, voxel_size, mode,
    classification, threads, cancelled.
    """
    modes.check_method("VOXEL_OPTICS", mode, method)
    if modes.method_used("VOXEL_OPTICS", method) != "RAY_CASTING":
        options = dict(cutting_planes=cutting_planes, background=background, early_termination=early_termination)
        options.update(empty_space_skipping=empty_space_skipping, tile_callback=tile_callback)
        with _chunks(1, threads):
            return methods.render(_jit().methods, scene, camera, mode, method, **options)
    if mode == "LIT":
        check_lit(phase, anisotropy, light_irradiance)
        arguments = {key: value for key, value in locals().items() if key not in LIT_ONLY}
        image, alpha, stats = render(**dict(arguments, mode="SHADOWS", background=(0.0, 0.0, 0.0)))
        lit = lit_from_shadows(image, alpha, camera, light_direction, phase, anisotropy, light_irradiance, background)
        return lit.astype(np.float32), alpha, dict(stats, mode="LIT")
    started = time.perf_counter()
    _jit()  # loads numba first: a clear ImportError when it is missing
    classification_used = _checked(mode, classification, camera, iso_value)
    if scene.channels is not None:
        if mode not in CHANNEL_MODES or classification_used != "POST":
            raise ValueError(
                f"the kernel marches a multichannel volume's channels together in {', '.join(CHANNEL_MODES)}, "
                f"post-classified; found {mode!r}, {classification!r}"
            )
        empty_space_skipping = False  # (the macrocells hold the first channel's range)
    if is_2d(scene.tf) and classification_used != "POST":
        raise ValueError(
            f"a 2D transfer function (value × gradient magnitude) is post-classified: 'POST', found {classification!r}"
        )
    if scene.labels is not None and (mode not in LABELLED_MODES or classification_used != "POST"):
        raise ValueError(
            f"labels colour a volume post-classified in {', '.join(LABELLED_MODES)}; found {mode!r}, {classification!r}"
        )
    if scene.nearest and classification_used != "POST":
        raise ValueError(
            f"a grid sampled nearest (a label map) is classified per sample: classification 'POST', found "
            f"{classification!r} (pre-integration would pass through the labels between two)"
        )
    step_voxels = scene.step_voxels if step_voxels is None else float(step_voxels)
    if not step_voxels > 0:
        raise ValueError(f"step_voxels must be > 0, found {step_voxels}")
    step = scene.step(step_voxels)
    threshold = termination_opacity(early_termination) if mode in TERMINATING_MODES else None
    travel = None if light_direction is None else unit_vector(light_direction, "light_direction")
    settings = _settings(
        scene,
        step,
        mode,
        classification_used,
        empty_space_skipping,
        threshold,
        jitter=jitter,
        seed=int(seed) & 0x7FFFFFFF,
        background=background,
    )
    tables, leap = _tables(scene, step, classification_used)

    light = _dummies()["light"]
    light_samples, light_seconds = 0, 0.0
    if mode == "SHADOWS":
        light_started = time.perf_counter()
        to_light = -(camera.forward if travel is None else travel)
        light_options = dict(threads=threads, step_voxels=step_voxels, cutting_planes=cutting_planes)
        light_options.update(classification=classification_used, empty_space_skipping=empty_space_skipping)
        light, light_samples = _light_pass(scene, to_light, early_termination=threshold, **light_options)
        light_seconds = time.perf_counter() - light_started

    height, width = camera.resolution_y, camera.resolution_x
    shading_record = _shading(scene, shading, None if travel is None else -travel, iso_value)
    cells = _cells(scene, mode, leap, iso_value)
    inputs = (settings, shading_record, _view(scene, camera), _grid(scene), cells, tables, light)
    inputs += (_plane_rows(cutting_planes),)
    image, alpha, samples, stopped, cancelled, threads_used = _march_bands(
        inputs, width, height, tile_callback, band_rows, threads
    )
    stats = {
        "samples": int(samples.sum(dtype=np.int64)),
        "light_samples": int(light_samples),
        "rays": int(np.count_nonzero(stopped)),
        "rays_total": int(height * width),
        "rays_stopped": int(np.count_nonzero(stopped == 1)),
        "seconds": time.perf_counter() - started,
        "light_seconds": light_seconds,
        "step": step,
        "step_voxels": step_voxels,
        "voxel_size": scene.voxel_size,
        "mode": mode,
        "classification": classification_used,
        "threads": threads_used,
        "cancelled": cancelled,
        "empty_space_skipping": bool(empty_space_skipping),
        "early_termination": threshold,
        "jitter": bool(jitter),
    }
    return image, alpha, stats


def _march_bands(inputs, width, height, tile_callback, band_rows, threads):
    """Run the view pass over the image, in bands of ``band_rows`` rows when a ``tile_callback`` watches
    (which may cancel between bands); (image, alpha, samples, stopped, cancelled, threads used)."""
    image = np.empty((height, width, 3), dtype=np.float32)
    alpha = np.empty((height, width), dtype=np.float32)
    samples = np.zeros((height, width), dtype=np.int32)
    stopped = np.zeros((height, width), dtype=np.uint8)
    rows = max(1, int(band_rows))
    bands = [(0, height)] if tile_callback is None else [(r, min(r + rows, height)) for r in range(0, height, rows)]
    cancelled = False
    with _chunks(CHUNK_PIXELS, threads):
        threads_used = kernel_threads()
        for row_start, row_stop in bands:
            _jit().run(*inputs, row_start * width, row_stop * width, image, alpha, samples, stopped)
            if tile_callback is not None and tile_callback(row_start, row_stop, image, alpha):
                cancelled = True
                break
    return image, alpha, samples, stopped, cancelled, threads_used


def _checked(mode, classification, camera, iso_value):
    """The classification the render uses (POST for the modes that classify one value); a ValueError or
    TypeError for a request the kernel cannot render."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: expected one of {MODES}")
    if classification not in CLASSIFICATIONS:
        raise ValueError(f"unknown classification {classification!r}: expected one of {CLASSIFICATIONS}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a core.camera.Camera, found {type(camera).__name__}")
    if mode == "ISOSURFACE" and iso_value is None:
        raise ValueError("mode 'ISOSURFACE' needs iso_value (a data value)")
    if mode == "EMISSION" and classification == "PREINTEGRATED":
        raise ValueError("EMISSION has no pre-integrated form: use classification='POST' or 'PARTIAL'")
    return classification if modes.mode(mode).optical else "POST"


def kernel_threads():
    """Worker threads the kernel uses now (numba.get_num_threads())."""
    import numba

    return int(numba.get_num_threads())


def kernel_rays(camera):
    """The kernel's (origins, directions, clip lengths) for every pixel of ``camera`` (tests: equal to
    Camera.rays())."""
    shape = (camera.resolution_y, camera.resolution_x)
    origins, directions = np.empty(shape + (3,)), np.empty(shape + (3,))
    t_max = np.empty(shape)
    _jit().camera_rays(_view(None, camera), origins, directions, t_max)
    return origins, directions, t_max


STORAGE = ("int16", "float32")
"""The grid types the kernel is compiled for (:func:`store`): one specialisation each, compiled on first use."""


def warm_up(storage=STORAGE):
    """Compile (or load from the disk cache) every kernel function for the grid types ``storage`` (names in
    STORAGE) on a tiny volume; returns seconds. A cold compile takes tens of seconds per type; cached, well
    under one."""
    started = time.perf_counter()
    from ..core.transfer import TransferFunction

    for kind in storage:
        if kind not in STORAGE:
            raise ValueError(f"unknown grid storage {kind!r}: expected some of {STORAGE}")
        data = np.zeros((6, 5, 4), dtype=np.float32)
        data[2:4, 1:4, 1:3] = 1.0 if kind == "int16" else 0.75  # whole numbers are stored as int16
        tf = TransferFunction("warm_up", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0.0, 0.0], [1.0, 0.5]])
        scene = prepare(data, np.eye(4), tf, preintegration_table_size=8)
        assert scene.data.dtype.name == kind
        camera = Camera.look_at((10.0, 8.0, 6.0), (2.5, 2.0, 1.5), resolution_x=4, resolution_y=4)
        for mode in MODES:
            render(scene, camera, mode, iso_value=0.5)
        render(scene, camera, "EMISSION_ABSORPTION", classification="PREINTEGRATED")
        for method in modes.methods_of("VOXEL_OPTICS"):
            if modes.method_used("VOXEL_OPTICS", method) != "RAY_CASTING":  # shear-warp, splatting
                for mode in ("EMISSION_ABSORPTION", "MIP"):
                    render(scene, camera, mode, method=method)
    kernel_rays(camera)
    return time.perf_counter() - started
