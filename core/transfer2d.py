"""Two-dimensional transfer functions: opacity over value × gradient magnitude (Kniss, Kindlmann & Hansen 2002),
colour over value.

A boundary between two materials is a arc in the (value, |∇f|) plane — its voxels span the values between the two
materials' and have large gradients there — where a 1D transfer function over values alone also catches every voxel
of those intermediate values inside a material. :class:`TransferFunction2D` holds a table of opacities over value ×
gradient magnitude (bilinear between nodes, clamped at the edges) and takes its colours, units and reference length
from a 1D :class:`~.transfer.TransferFunction`. Presets pick boundaries: :func:`levoy_iso_contours` is Levoy's
(1988) iso-value contour surface opacity, a band of constant thickness ``r`` around each iso value.

Gradient magnitude is in value units per voxel: |∇f| in the scene's units (central differences, the shading's
gradient) times the volume's mean voxel size, so the same table fits a volume whatever unit the scene is in.
:func:`histogram2d` is the joint histogram the Classify panel draws.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .optics import extinction_from_opacity
from .transfer import TransferFunction


@dataclass
class TransferFunction2D:
    """Opacity α(v, g) per reference length on a (values × gradients) table of nodes (between them the optical
    thickness −ln(1 − α) is bilinear); colour c(v) of ``base``.

    base            a TransferFunction: colour, units, reference length (its own opacity unused but by
                    :meth:`envelope`).
    opacity_table   (nv, ng) float64 in [0, 1]: node (i, j) at value lo + i·(hi − lo)/(nv − 1), gradient
                    magnitude j·g_max/(ng − 1) (value units per voxel).
    value_range     (lo, hi) of the table's value axis; gradient_max g_max of its gradient axis.
    """

    base: TransferFunction
    opacity_table: np.ndarray
    value_range: tuple
    gradient_max: float
    name: str = "2d"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.opacity_table = np.asarray(self.opacity_table, dtype=np.float64)
        if self.opacity_table.ndim != 2 or min(self.opacity_table.shape) < 2:
            raise ValueError(
                f"{self.name}: the opacity table is (values ≥ 2, gradients ≥ 2), found {self.opacity_table.shape}"
            )
        if not np.all(np.isfinite(self.opacity_table)) or self.opacity_table.min() < 0 or self.opacity_table.max() > 1:
            raise ValueError(f"{self.name}: opacities must lie in [0, 1]")
        lo, hi = (float(v) for v in self.value_range)
        if not hi > lo:
            raise ValueError(f"{self.name}: the value range needs high > low, found ({lo}, {hi})")
        self.value_range = (lo, hi)
        self.gradient_max = float(self.gradient_max)
        if not self.gradient_max > 0:
            raise ValueError(f"{self.name}: gradient_max must be > 0, found {self.gradient_max}")
        self.thickness_table = extinction_from_opacity(self.opacity_table, 1.0)  # −ln(1 − α) at the nodes

    # -- what a renderer reads

    @property
    def unit_distance_voxels(self):
        return self.base.unit_distance_voxels

    @property
    def units(self):
        return self.base.units

    def reference_length(self, voxel_size):
        return self.base.reference_length(voxel_size)

    def color(self, values):
        return self.base.color(values)

    def thickness(self, values, gradients):
        """The optical thickness per reference length −ln(1 − α) at ``values`` and gradient magnitudes
        ``gradients`` (value units per voxel): bilinear between the nodes' thicknesses, clamped at the table's
        edges, 0 where either is NaN. Between nodes the thickness is interpolated (as every renderer's table holds
        it, docs/CONVENTIONS.md), so the reference and the marchers classify alike."""
        values, gradients = np.broadcast_arrays(np.asarray(values, np.float64), np.asarray(gradients, np.float64))
        nv, ng = self.opacity_table.shape
        lo, hi = self.value_range
        u = np.clip((values - lo) / (hi - lo) * (nv - 1), 0.0, nv - 1.0)
        w = np.clip(gradients / self.gradient_max * (ng - 1), 0.0, ng - 1.0)
        bad = ~(np.isfinite(u) & np.isfinite(w))
        u, w = np.where(bad, 0.0, u), np.where(bad, 0.0, w)
        i, j = np.minimum(u.astype(np.intp), nv - 2), np.minimum(w.astype(np.intp), ng - 2)
        fu, fw = u - i, w - j
        t = self.thickness_table
        low = t[i, j] + fw * (t[i, j + 1] - t[i, j])
        high = t[i + 1, j] + fw * (t[i + 1, j + 1] - t[i + 1, j])
        return np.where(bad, 0.0, low + fu * (high - low))

    def opacity(self, values, gradients):
        """α per reference length at ``values`` and ``gradients``: 1 − e^(−thickness) (:meth:`thickness`)."""
        return -np.expm1(-self.thickness(values, gradients))

    def extinction(self, values, voxel_size, gradients):
        """σ per scene unit at (value, gradient magnitude): the thickness / Δ0."""
        return self.thickness(values, gradients) / self.reference_length(voxel_size)

    def envelope(self):
        """A 1D TransferFunction with ``base``'s colours and, at each value node, the largest opacity over every
        gradient: what empty-space skipping asks (a macrocell whose values have no opacity at any gradient)."""
        lo, hi = self.value_range
        values = np.linspace(lo, hi, self.opacity_table.shape[0])
        points = np.column_stack([values, self.opacity_table.max(axis=1)])
        return TransferFunction(
            f"{self.name} (envelope)", self.base.color_points, points, self.base.unit_distance_voxels, self.base.units
        )

    def table(self, voxel_size):
        """(σ table (nv, ng) float32 per scene unit, lo, value scale (nodes per value unit), gradient scale)."""
        lo, hi = self.value_range
        nv, ng = self.opacity_table.shape
        sigma = (self.thickness_table / self.reference_length(voxel_size)).astype(np.float32)
        return np.ascontiguousarray(sigma), lo, (nv - 1) / (hi - lo), (ng - 1) / self.gradient_max

    def scaled(self, opacity_scale):
        """This function with its extinction multiplied by ``opacity_scale`` (the volume's Opacity Scale)."""
        return TransferFunction2D(
            self.base.scaled(opacity_scale),
            self.opacity_table,
            self.value_range,
            self.gradient_max,
            self.name,
            dict(self.metadata),
        )

    # -- storing

    def to_dict(self):
        return {
            "format": "voxel_optics.TransferFunction2D/1",
            "name": self.name,
            "base": self.base.to_dict(),
            "opacity_table": self.opacity_table.tolist(),
            "value_range": list(self.value_range),
            "gradient_max": self.gradient_max,
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, d):
        if d.get("format") != "voxel_optics.TransferFunction2D/1":
            raise ValueError(f"not a voxel_optics.TransferFunction2D/1 dict: format is {d.get('format')!r}")
        return cls(
            TransferFunction.from_dict(d["base"]),
            d["opacity_table"],
            tuple(d["value_range"]),
            d["gradient_max"],
            d.get("name", "2d"),
            dict(d.get("metadata", {})),
        )


def is_2d(tf):
    return isinstance(tf, TransferFunction2D)


def levoy_iso_contours(
    base, iso_values, opacities, thickness=1.0, value_range=None, gradient_max=None, nodes=(256, 64)
):
    """Levoy's iso-value contour surfaces (Levoy 1988, "Display of surfaces from volume data", eq. 3) as a 2D TF.

    For each iso value f_n of opacity α_n: α_n(v, g) = α_n·(1 − |f_n − v|/(r·g)) where |f_n − v| ≤ r·g (g > 0),
    α_n at v = f_n with g = 0, else 0; r = ``thickness`` in voxels (g in value units per voxel), the surfaces
    composited as 1 − Π(1 − α_n). ``base`` gives the colours; the table spans ``value_range`` (default: the iso
    values ± their spread) and gradients 0 … ``gradient_max`` (default: 4 × the largest iso spacing)."""
    iso = np.atleast_1d(np.asarray(iso_values, dtype=np.float64))
    alpha = np.broadcast_to(np.asarray(opacities, dtype=np.float64), iso.shape)
    if iso.size == 0 or not np.all(np.isfinite(iso)):
        raise ValueError(f"Levoy's contours need finite iso values, found {iso_values!r}")
    if np.any(alpha < 0) or np.any(alpha > 1):
        raise ValueError("opacities must lie in [0, 1]")
    if not thickness > 0:
        raise ValueError(f"the contours' thickness must be > 0 voxels, found {thickness}")
    spread = float(np.ptp(iso)) or max(1.0, abs(float(iso[0])))
    lo, hi = value_range or (float(iso.min()) - spread, float(iso.max()) + spread)
    g_max = float(gradient_max) if gradient_max is not None else 4.0 * spread
    v = np.linspace(lo, hi, nodes[0])[:, None]
    g = np.linspace(0.0, g_max, nodes[1])[None, :]
    clear = np.ones((nodes[0], nodes[1]))
    for f_n, a_n in zip(iso, alpha):
        reach = thickness * g
        with np.errstate(divide="ignore", invalid="ignore"):
            ramp = np.where(reach > 0, 1.0 - np.abs(f_n - v) / np.where(reach > 0, reach, 1.0), 0.0)
        at_zero = (reach == 0) & (np.abs(f_n - v) <= 0.5 * (hi - lo) / (nodes[0] - 1))
        a = a_n * np.where(at_zero, 1.0, np.clip(ramp, 0.0, 1.0))
        clear *= 1.0 - a
    metadata = {
        "rule": f"Levoy iso contours at {', '.join(f'{x:.4g}' for x in iso)}, thickness {thickness:g} voxels",
        "levoy": {
            "iso_values": iso.tolist(),
            "opacity": float(alpha.max()),
            "thickness": float(thickness),
            "gradient_max": g_max,
        },
    }
    return TransferFunction2D(base, 1.0 - clear, (lo, hi), g_max, "levoy_iso_contours", metadata)


def gradient_magnitude(data, spacing):
    """|∇f| (value units per voxel) of ``data`` (nx, ny, nz) with voxel ``spacing`` (3,): central differences in
    world units times the mean spacing (as the renderers compute it at voxel centres)."""
    from .march import central_difference_gradient

    spacing = np.asarray(spacing, dtype=np.float64)
    gradient = central_difference_gradient(data, dtype=np.float32) / spacing.astype(np.float32)
    return np.linalg.norm(gradient, axis=-1) * np.float32(spacing.mean())


def histogram2d(data, spacing, bins=(128, 64), value_range=None, gradient_max=None):
    """The joint histogram of value × gradient magnitude (counts (bins_v, bins_g), value edges, gradient edges) of
    the finite voxels; the gradient axis up to ``gradient_max`` (default its 99.5th percentile)."""
    values = np.asarray(data, dtype=np.float64)
    g = gradient_magnitude(data, spacing).astype(np.float64)
    ok = np.isfinite(values) & np.isfinite(g)
    values, g = values[ok], g[ok]
    if values.size == 0:
        raise ValueError("histogram2d: the data holds no finite value")
    lo, hi = value_range or (float(values.min()), float(values.max()))
    if not hi > lo:
        hi = lo + 1.0
    g_max = gradient_max or float(np.percentile(g, 99.5)) or 1.0
    counts, v_edges, g_edges = np.histogram2d(values, g, bins=bins, range=[[lo, hi], [0.0, g_max]])
    return counts, v_edges, g_edges


def picture(counts, value_range, gradient_max, tf2d=None, width=256, height=128):
    """The joint histogram ``counts`` (over ``value_range`` × 0 … ``gradient_max``) as an RGBA float image (height,
    width, 4), row 0 on top (the largest gradients): log counts in grey, and where ``tf2d`` gives opacity its
    colour over them (α per reference length as the tint's weight); values along x, gradient magnitude up."""
    grey = log_image(counts)
    rows = np.linspace(0, grey.shape[0] - 1, height).round().astype(int)
    cols = np.linspace(0, grey.shape[1] - 1, width).round().astype(int)
    image = np.ones((height, width, 4), dtype=np.float32)
    image[..., :3] = 0.12 + 0.6 * grey[rows][:, cols, None]
    if tf2d is not None:
        v = np.linspace(value_range[0], value_range[1], width)[None, :]
        g = np.linspace(gradient_max, 0.0, height)[:, None]
        alpha = np.clip(tf2d.opacity(v, g), 0.0, 1.0)[..., None]
        image[..., :3] = (1.0 - alpha) * image[..., :3] + alpha * tf2d.color(np.broadcast_to(v, alpha.shape[:2]))
    return image


def log_image(counts):
    """A histogram as an image in [0, 1]: log(1 + count) / log(1 + max), values along x, gradients up (row 0 top)."""
    scaled = np.log1p(counts) / max(math.log1p(float(counts.max())), 1e-12)
    return scaled.T[::-1]
