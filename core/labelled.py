"""An intensity volume coloured by the label map that segments it: the labels colour, the intensity shades.

A segmentation drawn alone (core.labels) shows each region as a solid of one colour. Drawn over the scan it
segments, the scan's own transfer function gives the opacity (and, in the shaded modes, the normals through its
gradient) and the label at each point gives the colour:

    σ(x) = σ_I(v(x)) · keep[l(x)]
    c(x) = (1 − k) · c_I(v(x)) + k · colour[l(x)]      where l(x) is a drawn label, else c_I(v(x))

v is the intensity, sampled trilinearly; l the label *index* of the nearest voxel (core.labels.indexed) — the
nearest, so that no colour between two labels' is ever drawn; keep is 1 for a visible label, 0 for a hidden one
(its region cut away), and for the unlabelled voxels (value 0, or a value the table lacks) whether they are drawn
at all (in the intensity's own colours); k the strength of the label colours (1: the labels' colours alone).

The reference (core.reference, :class:`LabelledTransferFunction` as its ``tf``), the engine's kernel
(engine.kernel.prepare_labelled) and Cycles/EEVEE (a material reading the label map's indicator grids,
nodes.transfer.build_labelled_group) all draw this model. The label grid must lie on the intensity's voxels (the
same shape and affine), as a segmentation of that scan does.
"""

import math
from dataclasses import dataclass

import numpy as np

from . import labels as core_labels

MODES = ("EMISSION_ABSORPTION", "EMISSION", "XRAY", "SHADED", "SHADOWS", "LIT")
"""The modes in which labels colour an intensity volume (the optical models that classify each sample; the
projections — MIP, MinIP, average — and the iso-surface take no transfer function to colour)."""
UNLABELLED = ("SHOW", "HIDE")


class LabelledError(ValueError):
    """A label map that cannot colour this volume (the message says what was expected and found)."""


def check_grids(intensity_shape, intensity_affine, label_shape, label_affine, label_name="the label map"):
    """Raise LabelledError unless the label grid lies on the intensity's voxels (same shape, same affine)."""
    if tuple(intensity_shape[:3]) != tuple(label_shape[:3]):
        raise LabelledError(
            f"{label_name} must have the volume's voxels: expected shape {tuple(intensity_shape[:3])}, found "
            f"{tuple(label_shape[:3])} (a segmentation of another scan, or resampled?)"
        )
    a, b = np.asarray(intensity_affine, dtype=np.float64), np.asarray(label_affine, dtype=np.float64)
    tolerance = 1e-4 * max(np.abs(a[:3, :3]).max(), 1e-12)
    if not np.allclose(a, b, rtol=1e-5, atol=tolerance):
        spacing_a, spacing_b = np.linalg.norm(a[:3, :3], axis=0), np.linalg.norm(b[:3, :3], axis=0)
        raise LabelledError(
            f"{label_name} must lie on the volume's voxels: expected spacing {np.round(spacing_a, 4).tolist()} mm "
            f"at origin {np.round(a[:3, 3], 3).tolist()}, found {np.round(spacing_b, 4).tolist()} mm at "
            f"{np.round(b[:3, 3], 3).tolist()}"
        )


@dataclass
class LabelledTransferFunction:
    """The intensity's transfer function ``tf`` with a label map's colours over it (the model above).

    indices  float32 (nx, ny, nz): each voxel's label index (core.labels.indexed; 0: not in the table).
    colours  (L, 3) float64 linear RGB per index (row 0 unused).
    keep     (L,) float64: 1 where an index is drawn, 0 where cut away (row 0: the unlabelled voxels).
    labelled (L,) bool: the indices whose colour replaces the intensity's (visible labels other than value 0).
    strength k in [0, 1].
    """

    tf: object
    indices: np.ndarray
    colours: np.ndarray
    keep: np.ndarray
    labelled: np.ndarray
    strength: float = 1.0

    @classmethod
    def from_table(cls, tf, label_data, table, strength=1.0, unlabelled="SHOW"):
        """From a label map's values and its core.labels.LabelTable (colours, visibility; the labels' own
        opacities are not used: the intensity gives the opacity)."""
        if unlabelled not in UNLABELLED:
            raise LabelledError(f"unlabelled must be one of {UNLABELLED}, found {unlabelled!r}")
        strength = float(strength)
        if not 0.0 <= strength <= 1.0:
            raise LabelledError(f"the label colours' strength must be within 0 … 1, found {strength}")
        indices, order = core_labels.indexed(label_data, table)
        count = len(order) + 1
        colours = np.zeros((count, 3))
        keep = np.zeros(count)
        labelled = np.zeros(count, dtype=bool)
        keep[0] = unlabelled == "SHOW"
        for i, value in enumerate(order, start=1):
            label = table[value]
            colours[i] = label.colour
            if int(value) == 0:  # the background's row: unlabelled voxels
                keep[i] = keep[0]
            else:
                keep[i] = 1.0 if label.visible else 0.0
                labelled[i] = bool(label.visible)
        return cls(tf, indices, colours, keep, labelled, strength)

    # -- what core.reference asks of a transfer function, the intensity's ------------------------------

    @property
    def value_range(self):
        return self.tf.value_range

    @property
    def unit_distance_voxels(self):
        return self.tf.unit_distance_voxels

    def reference_length(self, voxel_size):
        return self.tf.reference_length(voxel_size)

    def to_dict(self):
        return self.tf.to_dict()

    def __getattr__(self, name):
        """Anything else (opacity tables, LUTs, metadata) is the intensity's: skipping by its opacity stays exact,
        as a label only removes opacity. (Only called for names the instance lacks; none before ``tf`` is set.)"""
        if name.startswith("_") or name == "tf":
            raise AttributeError(name)
        return getattr(self.tf, name)

    # -- the model ----------------------------------------------------------------------------------------

    def index_at(self, points):
        """Label index of the nearest voxel of each index-space point (n, 3), clamped to the grid."""
        shape = np.array(self.indices.shape)
        ijk = np.clip(np.floor(np.asarray(points, dtype=np.float64) + 0.5).astype(np.int64), 0, shape - 1)
        return self.indices[ijk[:, 0], ijk[:, 1], ijk[:, 2]].astype(np.int64)

    def classify(self, values, points, voxel_size):
        """(σ (n,) per scene unit, colour (n, 3)) at samples of intensity ``values`` at index ``points``."""
        index = self.index_at(points)
        sigma = self.tf.extinction(values, voxel_size) * self.keep[index]
        colour = np.array(self.tf.color(values), dtype=np.float64)
        k = self.strength * self.labelled[index]
        colour = colour * (1.0 - k[:, None]) + self.colours[index] * k[:, None]
        return sigma, colour


KEEP_ALPHA = -math.expm1(-1.0)
"""The opacity whose thickness −ln(1 − α) is exactly 1: :func:`index_tf`'s drawn labels (a thickness of 1 = keep)."""


def indicator_pairs(table):
    """(value, index) of every label but the background (value 0), shown or hidden: the labels Cycles and EEVEE
    read from indicator grids over an intensity (a hidden label must be known to be cut away)."""
    order = {value: i for i, value in enumerate(table.values(), start=1)}
    return [(int(value), order[value]) for value in table.values() if int(value) != 0]


def index_tf(table, unit_distance_voxels=1.0):
    """A step transfer function over the label indices for the Cycles/EEVEE material: each label's colour (hidden
    ones too), and a thickness of 1 where it is shown (KEEP_ALPHA) and 0 where hidden — its keep factor."""
    kept = core_labels.LabelTable(
        {v: core_labels.Label(v, table[v].name, table[v].colour, KEEP_ALPHA, table[v].visible) for v in table.values()},
        table.source,
    )
    return core_labels.transfer_function(kept, unit_distance_voxels, name="label colours")


def is_labelled(tf):
    return isinstance(tf, LabelledTransferFunction)
