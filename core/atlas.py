"""2D texture atlases of 3D grids, and the lookup tables the OSL ray-marcher reads, as OpenEXR files.

Blender's OpenImageIO cannot read 3D textures, so the OSL ray-marcher (nodes/osl) reads a grid
from a 2D *atlas*: the z slices tiled left to right, then top to bottom, in one image.

Layout (what the shader's ``grid_value`` assumes). A grid shaped (nx, ny, nz) or (nx, ny, nz, C)
becomes ``tiles_x × tiles_y`` tiles of ``(nx + 2·border) × (ny + 2·border)`` texels; slice k sits in
tile (k mod tiles_x, k div tiles_x); voxel (i, j, k) is texel column ``tx·tile_w + border + i`` and
row ``ty·tile_h + border + j`` (row 0 is the top of the image, which is texture t = 0 in OSL).
The border repeats the slice's edge voxels (clamp-to-edge), so a bilinear lookup of slice k at any
index position clamped to 0 … n − 1 never reads a neighbouring slice: the shader does trilinear
interpolation as two bilinear ``texture(…, "interp", "linear")`` reads (slices k and k + 1) and a
lerp in z. Tiles beyond nz are zero. Grids read with "closest" (the macrocells) use border 0.

Stored values. ``value = value_offset + value_scale · stored``: raw values (offset 0, scale 1)
unless ``value_range`` (lo, hi) is given, which stores (v − lo)/(hi − lo); half-float atlases are
always normalised that way (to the data's finite range when no range is given), so their 11-bit
mantissa is spent on the data's own span. A non-finite voxel (void) of a scalar grid is stored as the
finite sentinel ``VOID_TEXEL`` and found by ``stored < void_below``: Cycles 5.2+ turns NaN and ±inf
texels into 0 when it loads an image, which would make a void voxel a value. (Multi-channel atlases,
the macrocells', keep ±inf: a 0 there only costs a skip.)

Tables (1D tables are one-row images read at t = 0.5):

- ``write_lut``: the transfer function sampled at n texels, RGBA = linear colour and optical
  thickness per reference length −ln(1 − α) = σ·Δ0 (linear between texels, as in every renderer).
  Texel i holds the TF at lo + i·h (h = (hi − lo)/(n − 1)): the LUT range is
  widened by h/2 at both ends so that texel *centres* fall on lo and hi and clamp-to-edge gives the
  TF's end values beyond its range exactly.
- ``write_emptiness_table``: bins × bins, ``[i_lo, i_hi]`` = the largest TF opacity over the values
  of bins i_lo … i_hi (the end bins reach to ∓∞); 0 means a macrocell with min in bin i_lo and max
  in bin i_hi cannot contribute (empty-space skipping; cheap to rebuild when the TF changes).
- ``write_macrocell_atlas``: per macrocell (min, max, 0) of every voxel a sample inside it can
  read (core.march.Macrocells; +inf/−inf where it holds no finite voxel), border 0.
- ``write_full_table``: core.preintegrate.full_table of the TF as pre-integration samples it
  (core.preintegrate.sampled_tf) for segments of one step length, RGBA = premultiplied colour and
  opacity, ``[i_front, i_back]`` on the value nodes linspace(lo, hi, n) (row = front, column = back).
- ``write_preintegration_nodes``: the same nodes' colours, σ and S(v) = ∫ σ dv (two float32 words), so a
  segment's mean extinction (as core.reference's pre-integrated classifier computes it) survives
  float32 arithmetic, and pieces of short segments read the same sampling as the table.
- ``write_psi_table``: core.preintegrate.psi_table, ``[i_front, i_back]`` on γ = τD/(1 + τD); it
  does not depend on the TF, so partial pre-integration needs no table rebuild when the TF changes.

Files are tiled 64 × 64 EXRs (zip) written to a temporary name and moved into place.
"""

import os
from dataclasses import asdict, dataclass

import numpy as np

from . import _deps, atomic, march, preintegrate
from .transfer import max_opacity_over

BORDER_TEXELS = 1
"""Texels of clamp-to-edge border around every slice of an atlas read with linear interpolation."""
EXR_TILE_TEXELS = 64
LUT_TEXELS = 4096
"""Default transfer-function LUT length. Linear filtering reproduces a piecewise-linear TF exactly
except within one texel of a control point, where the error is at most |slope change| × texel / 4."""
EMPTINESS_BINS = 256
FULL_TABLE_SIZE = 256
"""n of the n × n full pre-integration table (core.reference's default)."""
PSI_TABLE_SIZE = 256
"""n of the n × n Ψ table (core.reference's default for odd-length segments)."""
HALF_MAX = 65504.0
VOID_TEXEL = {"float": -3.0e38, "half": -HALF_MAX}
"""The stored value of a void (non-finite) voxel in a scalar atlas, per pixel type."""
VOID_BELOW = {"float": -1.0e38, "half": -1.0e4}
"""A stored value (interpolated) below it is void: a sample whose stencil holds a void voxel with weight above
~1e-4 (half) or ~1e-38 (float); finite data never come near it (half atlases hold [0, 1])."""


@dataclass(frozen=True)
class AtlasInfo:
    """Where a grid lies in its atlas image (see the module docstring); all sizes in texels.

    path           absolute path of the EXR.
    nx, ny, nz     the grid's shape; channels C (1 for a scalar grid).
    tiles_x/_y     tiles per row and per column; border texels around each tile.
    width, height  the image size: tiles_x·(nx + 2·border) × tiles_y·(ny + 2·border).
    value_offset, value_scale   value = offset + scale · stored.
    pixel_type     "float" or "half".
    void_below     a stored value below it is void (VOID_BELOW; −inf for multi-channel atlases).
    """

    path: str
    nx: int
    ny: int
    nz: int
    tiles_x: int
    tiles_y: int
    border: int
    width: int
    height: int
    channels: int
    value_offset: float
    value_scale: float
    pixel_type: str
    void_below: float = -float("inf")

    @property
    def tile_width(self):
        return self.nx + 2 * self.border

    @property
    def tile_height(self):
        return self.ny + 2 * self.border

    def to_dict(self):
        return asdict(self)


@dataclass(frozen=True)
class TableInfo:
    """A lookup table image: its path, the value range its first axis spans and its size in texels.

    For a LUT or S(v): texel centres sit on ``low`` … ``high`` (``size`` of them) — for the LUT the
    range is the widened one, see the module docstring. For the full table both axes span low … high;
    for the emptiness table ``size`` bins split low … high; the Ψ table spans γ ∈ [0, 1].
    """

    path: str
    low: float
    high: float
    size: int

    def to_dict(self):
        return asdict(self)


# -- files ----------------------------------------------------------------------------------------


def _write_exr(path, pixels, half=False):
    """Write ``pixels`` (height, width, channels) as a tiled zip EXR, atomically; returns the absolute path.

    Without OpenImageIO's Python module (the bpy 4.2 wheel) the same texels go to a float TIFF beside it
    (``.tif``, deflate, written by tifffile): Cycles' OSL reads both through its own OpenImageIO."""
    try:
        oiio = _deps.oiio()
    except ImportError:
        return _write_tiff(path, pixels, half)
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    height, width, channels = pixels.shape
    spec = oiio.ImageSpec(width, height, channels, oiio.HALF if half else oiio.FLOAT)
    spec.tile_width = spec.tile_height = EXR_TILE_TEXELS
    spec.attribute("compression", "zip")

    def write(temporary):
        output = oiio.ImageOutput.create(temporary)
        if output is None or not output.open(temporary, spec):
            raise OSError(f"OpenImageIO cannot write {temporary!r}: {oiio.geterror()}")
        ok = output.write_image(pixels)
        error = output.geterror()
        output.close()
        if not ok:
            raise OSError(f"OpenImageIO failed writing {temporary!r}: {error}")

    return atomic.write_whole(os.path.abspath(os.fspath(path)), write)


def _write_tiff(path, pixels, half=False):
    import tifffile

    pixels = np.ascontiguousarray(pixels, dtype=np.float16 if half else np.float32)
    channels = pixels.shape[2]
    options = {"photometric": "rgb" if channels >= 3 else "minisblack", "planarconfig": "contig", "compression": "zlib"}
    extra = channels - (3 if channels >= 3 else 1)
    if extra:
        options["extrasamples"] = [0] * extra  # unspecified, not alpha: OpenImageIO must not premultiply them
    path = os.path.splitext(os.path.abspath(os.fspath(path)))[0] + ".tif"
    return atomic.write_whole(
        path, lambda temporary: tifffile.imwrite(temporary, pixels if channels > 1 else pixels[..., 0], **options)
    )


def read_exr(path):
    """The pixels of an EXR (or the fallback's TIFF) as float32 (height, width, channels), row 0 at the top."""
    if os.fspath(path).endswith(".tif"):
        import tifffile

        pixels = np.asarray(tifffile.imread(os.fspath(path)), dtype=np.float32)
        return pixels[:, :, None] if pixels.ndim == 2 else pixels
    oiio = _deps.oiio()
    image = oiio.ImageBuf(os.fspath(path))
    pixels = image.get_pixels(oiio.FLOAT)
    if pixels is None:
        raise OSError(f"OpenImageIO cannot read {os.fspath(path)!r}: {image.geterror()}")
    return np.asarray(pixels, dtype=np.float32).reshape(image.spec().height, image.spec().width, -1)


# -- atlases --------------------------------------------------------------------------------------


def atlas_tiles(nx, ny, nz, border=BORDER_TEXELS):
    """(tiles_x, tiles_y) for nz slices of (nx + 2·border) × (ny + 2·border) texels: the most nearly square image."""
    tile_w, tile_h = nx + 2 * border, ny + 2 * border
    best = None
    for tiles_x in range(1, nz + 1):
        tiles_y = -(-nz // tiles_x)
        if tiles_x > 1 and (tiles_y - 1) * tiles_x >= nz:
            continue
        side = max(tiles_x * tile_w, tiles_y * tile_h)
        if best is None or side < best[0]:
            best = (side, tiles_x, tiles_y)
    return best[1], best[2]


def atlas_pixels(data, border=BORDER_TEXELS, tiles=None):
    """The atlas image of ``data`` (nx, ny, nz[, C]) as float32 (height, width, C), and (tiles_x, tiles_y)."""
    data = np.asarray(data)
    if data.ndim == 3:
        data = data[..., None]
    if data.ndim != 4 or min(data.shape[:3]) < 1:
        raise ValueError(f"an atlas needs a grid shaped (nx, ny, nz) or (nx, ny, nz, C), found {data.shape}")
    nx, ny, nz, channels = data.shape
    tiles_x, tiles_y = atlas_tiles(nx, ny, nz, border) if tiles is None else tiles
    padded = np.pad(
        data.astype(np.float32, copy=False), ((border, border), (border, border), (0, 0), (0, 0)), mode="edge"
    )
    spare = tiles_x * tiles_y - nz
    if spare:
        padded = np.concatenate([padded, np.zeros(padded.shape[:2] + (spare, channels), np.float32)], axis=2)
    tile_w, tile_h = nx + 2 * border, ny + 2 * border
    # (tile_w, tile_h, tiles_y, tiles_x, C) → (tiles_y, tile_h, tiles_x, tile_w, C): rows are y, columns x.
    image = padded.reshape(tile_w, tile_h, tiles_y, tiles_x, channels).transpose(2, 1, 3, 0, 4)
    return np.ascontiguousarray(image.reshape(tiles_y * tile_h, tiles_x * tile_w, channels)), (tiles_x, tiles_y)


def write_atlas(data, path, value_range=None, half=False, border=BORDER_TEXELS):
    """Write ``data`` (nx, ny, nz) or (nx, ny, nz, C) as an atlas EXR; returns its :class:`AtlasInfo`.

    ``value_range`` (lo, hi) stores (v − lo)/(hi − lo) instead of raw values; ``half`` writes
    16-bit floats (normalised to ``value_range``, or to the data's finite range when it is None).
    """
    data = np.asarray(data)
    if data.dtype.kind not in "fiub":
        raise ValueError(f"an atlas holds numbers, found dtype {data.dtype}")
    if half and value_range is None:
        finite = data[np.isfinite(data)] if data.dtype.kind == "f" else data
        value_range = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    offset, scale = 0.0, 1.0
    stored = data
    if value_range is not None:
        lo, hi = float(value_range[0]), float(value_range[1])
        if not hi > lo:
            hi = lo + 1.0
        offset, scale = lo, hi - lo
        stored = (np.asarray(data, dtype=np.float64) - lo) / scale
    elif data.dtype.kind == "f" and np.any(np.abs(data[np.isfinite(data)]) >= -VOID_BELOW["float"]):
        raise ValueError("values beyond ±1e38 (void marks there): give value_range so they are stored normalised")
    pixels, (tiles_x, tiles_y) = atlas_pixels(stored, border)
    if half and np.any(np.abs(pixels[np.isfinite(pixels)]) > HALF_MAX):
        raise ValueError(f"values beyond half-float's range ±{HALF_MAX} after normalising to {value_range}")
    pixel_type = "half" if half else "float"
    scalar = pixels.shape[2] == 1
    if scalar:
        pixels = np.where(np.isfinite(pixels), pixels, np.float32(VOID_TEXEL[pixel_type]))
    nx, ny, nz = data.shape[:3]
    written = _write_exr(path, pixels, half)
    return AtlasInfo(
        written,
        nx,
        ny,
        nz,
        tiles_x,
        tiles_y,
        border,
        pixels.shape[1],
        pixels.shape[0],
        pixels.shape[2],
        offset,
        scale,
        pixel_type,
        VOID_BELOW[pixel_type] if scalar else -float("inf"),
    )


def write_macrocell_atlas(data, path, size=8):
    """Write per-macrocell (min, max, 0) of ``data`` as a border-0 atlas; returns (AtlasInfo, macrocell size)."""
    cells = march.Macrocells(data, size)
    low, high = np.reshape(cells.minimum, cells.counts), np.reshape(cells.maximum, cells.counts)
    grid = np.stack([low, high, np.zeros_like(low)], axis=-1)
    return write_atlas(grid, path, border=0), cells.size


# -- transfer-function tables ---------------------------------------------------------------------


def lut_range(tf, n=LUT_TEXELS):
    """The LUT's (low, high): the TF's value range widened by half a texel each side (see the module docstring)."""
    lo, hi = tf.value_range
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    half_texel = 0.5 * (hi - lo) / (n - 1)
    return lo - half_texel, hi + half_texel


def write_lut(tf, path, n=LUT_TEXELS):
    """Write the TF as an n × 1 RGBA EXR (linear colour, opacity α per reference length); returns TableInfo."""
    if n < 2:
        raise ValueError(f"a LUT needs at least 2 texels, found {n}")
    low, high = lut_range(tf, n)
    _, _, rgba = tf.lut(n, (low, high), thickness=True)
    return TableInfo(_write_exr(path, rgba[None, :, :]), low, high, n)


def emptiness_table(tf, low, high, bins=EMPTINESS_BINS, nodes=None):
    """bins × bins float32: [i_lo, i_hi] = the largest TF opacity over bins i_lo … i_hi of low … high (see above).

    With ``nodes`` (a core.preintegrate.SampledTransferFunction) the table is pre-integration's: 1 where a
    segment with values in those bins can have opacity, as the sampled function sees it, else 0.
    """
    edges = low + (high - low) * np.arange(bins + 1) / bins
    lower = np.concatenate(([-np.inf], edges[1:-1]))
    upper = np.concatenate((edges[1:-1], [np.inf]))
    i_lo, i_hi = np.meshgrid(np.arange(bins), np.arange(bins), indexing="ij")
    finite_low = np.maximum(lower[i_lo], -np.finfo(np.float64).max)
    finite_high = np.minimum(upper[i_hi], np.finfo(np.float64).max)
    if nodes is None:
        table = max_opacity_over(tf, finite_low, finite_high)
        # ends at ±inf: the TF holds its end opacities there, which max_opacity_over(±max) already sees
    else:
        table = nodes.touches_opacity(finite_low, finite_high).astype(np.float64)
    return np.where(i_lo <= i_hi, table, 0.0).astype(np.float32)


def write_emptiness_table(tf, path, bins=EMPTINESS_BINS, nodes=None):
    """Write :func:`emptiness_table` over the TF's value range as a 1-channel EXR; returns TableInfo."""
    low, high = tf.value_range
    if not high > low:
        low, high = low - 0.5, high + 0.5
    table = emptiness_table(tf, low, high, bins, nodes)
    return TableInfo(_write_exr(path, table[:, :, None]), low, high, bins)


def write_thickness_2d(tf2d, path):
    """Write a 2D transfer function's optical thickness per reference length −ln(1 − α) (core.transfer2d) as an
    nv × ng 1-channel EXR: column i the value node i, row j the gradient node j, so that a linear texture read at
    texel centres is its bilinear interpolation; returns TableInfo (low … high the value axis, size nv)."""
    thickness = tf2d.thickness_table.astype(np.float32)  # (nv, ng)
    low, high = tf2d.value_range
    return TableInfo(_write_exr(path, np.ascontiguousarray(thickness.T)[:, :, None]), low, high, thickness.shape[0])


def write_full_table(nodes, path, step):
    """Write the full pre-integration table of ``nodes`` (core.preintegrate.sampled_tf) for segments of ``step``
    scene units as an n × n RGBA EXR; returns TableInfo."""
    return TableInfo(_write_exr(path, nodes.table(step)), nodes.lo, nodes.hi, nodes.n)


def write_preintegration_nodes(nodes, path):
    """Write ``nodes`` (core.preintegrate.sampled_tf) as a 2-row RGB EXR of n texels; returns TableInfo.

    Row 0 holds the node colours, row 1 (σ, S_hi, S_lo): σ at the node and S(v_i) = ∫ σ dv split into two
    float32s (S_hi + S_lo carries ~48 bits). Read with linear interpolation at node coordinate u, row 0 and the
    σ of row 1 are the sampled function itself; at whole u, S_hi and S_lo are the node's, and a difference
    S(v_j) − S(v_i) taken word by word keeps float32's relative precision even when both are large.
    """
    high_part = nodes.sigma_integral.astype(np.float32)
    low_part = (nodes.sigma_integral - high_part.astype(np.float64)).astype(np.float32)
    texels = np.stack([nodes.colors, np.stack([nodes.sigma, high_part, low_part], axis=-1)])
    return TableInfo(_write_exr(path, texels), nodes.lo, nodes.hi, nodes.n)


def write_psi_table(path, n=PSI_TABLE_SIZE):
    """Write core.preintegrate.psi_table(n) as a 1-channel EXR (row = γ_front, column = γ_back); returns TableInfo."""
    return TableInfo(_write_exr(path, preintegrate.psi_table(n)[:, :, None]), 0.0, 1.0, n)
