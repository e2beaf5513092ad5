"""Label maps (segmentations): an integer volume whose values name regions, each drawn in its own colour.

A label map is not a scalar field: between a voxel of label 1 and one of label 3, trilinear interpolation gives 2,
which is a third region's colour — a colour no voxel there has. So a label map is sampled *nearest* (the value of
the voxel a sample lies in: core.march.GridField(nearest=True), the engine's Grid.nearest) and classified through
a table of labels, not a ramp:

- :class:`LabelTable` — per label value: name, colour (linear RGB), opacity, visible. Read from 3D Slicer colour
  tables (``.ctbl``/``.txt``: ``value name R G B A``, 0–255 sRGB) and ITK-SNAP label descriptions (``IDX R G B A
  VIS MSH "LABEL"``, A in 0–1); :func:`default_table` colours labels no table names (value 0, the background,
  transparent).
- :func:`indexed` — the labels of a volume renumbered 0, 1, 2 … in the table's order (0: no label), so that a
  transfer function over the indices has a plateau a whole index wide per label whatever the label values are
  (FreeSurfer's go to 14 175; the TF table has 4096 texels).
- :func:`transfer_function` — a step transfer function over those indices: constant colour and opacity on
  [i − ½, i + ½] for each label, clear for hidden ones and between.
- :func:`indicator_grids` — for Cycles and EEVEE, which interpolate every grid trilinearly: labels that touch go
  into different groups (:func:`label_groups`), and each group's grid is 1 on its labels' voxels (x) and holds each
  label's index on its voxels and their ring (y). A label is drawn where its indicator exceeds ½ (the smooth
  boundary of its region), and there y reads its index exactly; the indicators of disjoint labels sum to at most
  1, so no two labels ever share a point and no third label's colour appears between two others.
"""

import colorsys
import os
import re
import shlex
from dataclasses import dataclass, field

import numpy as np

from .transfer import TransferFunction, srgb_to_linear

MAX_LABELS = 1024
"""Most labels one map may draw: the engine's 4096-texel table then gives each label's plateau 4 texels."""
SLAB_VOXELS = 1 << 22
"""Voxels renumbered at a time by :func:`indexed` (its temporaries: about 100 MB)."""
DEFAULT_OPACITY = 0.8
"""Opacity per reference length (one voxel) of a label that its table gives none: the regions read as solid."""
MAX_INDICATOR_LABELS = 64
"""Most labels Cycles and EEVEE draw from indicator grids (:func:`indicator_grids`; the grids and the shader grow
with the groups of touching labels, the grouping with the pairs of labels); beyond it they read the label values
through a step transfer function (and may blend labels)."""


class LabelError(ValueError):
    """A volume or file that is not a label map / label table (the message says what was expected and found)."""


@dataclass(frozen=True)
class Label:
    value: int
    name: str
    colour: tuple  # linear RGB in [0, 1]
    opacity: float = DEFAULT_OPACITY  # per reference length (the TF's α), in [0, 1]
    visible: bool = True


@dataclass
class LabelTable:
    """Labels by value, in the order a file lists them; ``source``: where they came from (a file, "default")."""

    labels: dict = field(default_factory=dict)
    source: str = "default"

    def __getitem__(self, value):
        return self.labels[int(value)]

    def __contains__(self, value):
        return int(value) in self.labels

    def __len__(self):
        return len(self.labels)

    def values(self):
        return sorted(self.labels)

    def with_label(self, label):
        return LabelTable({**self.labels, label.value: label}, self.source)

    def to_json(self):
        return {
            "source": self.source,
            "labels": [
                [v.value, v.name, [round(c, 6) for c in v.colour], v.opacity, v.visible]
                for v in (self.labels[k] for k in self.values())
            ],
        }

    @classmethod
    def from_json(cls, record):
        labels = {
            int(value): Label(int(value), str(name), tuple(float(c) for c in colour), float(opacity), bool(visible))
            for value, name, colour, opacity, visible in record["labels"]
        }
        return cls(labels, record.get("source", "default"))


# -- label volumes ---------------------------------------------------------------------------------------------


def label_values(data):
    """The label values present in ``data`` (sorted ints); LabelError unless every voxel is a whole number."""
    data = np.asarray(data)
    if data.dtype.kind not in "iub":
        finite = np.isfinite(data)
        if not finite.all():
            raise LabelError(f"a label map holds whole numbers, found {int((~finite).sum())} NaN or infinite voxels")
        if not np.array_equal(data, np.round(data)):
            raise LabelError(
                f"a label map holds whole numbers, found fractions ({data.dtype} values such as "
                f"{float(data[data != np.round(data)].flat[0])!r})"
            )
    values = np.unique(data)
    if len(values) > MAX_LABELS + 1:
        raise LabelError(
            f"a label map has at most {MAX_LABELS} labels besides 0, found {len(values) - 1} distinct values"
            " (is this an intensity volume?)"
        )
    return [int(v) for v in values]


def _colour(k):
    """A distinct colour for the k-th label (golden-angle hues, two lightness levels), linear RGB."""
    hue = (k * 0.618033988749895) % 1.0
    value = 0.95 if k % 2 else 0.75
    return tuple(float(c) for c in srgb_to_linear(np.array(colorsys.hsv_to_rgb(hue, 0.75, value))))


def default_table(values, names=None):
    """A table for label ``values``: 0 the clear background, the others in distinct colours."""
    labels = {}
    for k, value in enumerate(v for v in sorted(set(int(v) for v in values)) if v != 0):
        labels[value] = Label(value, (names or {}).get(value, f"label {value}"), _colour(k))
    labels[0] = Label(0, "background", (0.0, 0.0, 0.0), 0.0, False)
    return LabelTable(labels, "default")


def table_for(values, table=None):
    """The labels of ``values`` (those a volume holds) as ``table`` (default: none) names and colours them, a value
    it does not name in a default colour; a table's labels the volume does not hold are left out (a 3D Slicer or
    FreeSurfer table names hundreds or thousands)."""
    if table is None:
        return default_table(values)
    extra = default_table([v for v in values if v not in table])
    return LabelTable({int(v): table[v] if v in table else extra[v] for v in values}, table.source)


def indexed(data, table):
    """(indices float32 (nx, ny, nz), order): each voxel's label renumbered 1 … n in ``table``'s value order
    (order[i − 1] is the value of index i), 0 where its value is not in the table."""
    order = table.values()
    data = np.asarray(data)
    lookup = np.asarray(order, dtype=np.float64)
    indices = np.empty(data.shape, dtype=np.float32)
    flat_in, flat_out = data.reshape(-1), indices.reshape(-1)
    for start in range(0, flat_in.size, SLAB_VOXELS):  # bounded temporaries (float64 and intp per voxel)
        part = flat_in[start : start + SLAB_VOXELS].astype(np.float64)
        position = np.searchsorted(lookup, part)
        found = (position < len(lookup)) & (lookup[np.minimum(position, len(lookup) - 1)] == part)
        flat_out[start : start + SLAB_VOXELS] = np.where(found, position + 1, 0)
    return indices, order


def transfer_function(table, unit_distance_voxels=1.0, name="labels", on="INDEX"):
    """The step transfer function over the indices of :func:`indexed` (``on`` "INDEX", what the engine renders) or
    over the label values themselves ("VALUE", for renderers that read the grid as stored): on [x − ½, x + ½] the
    label's colour and (visible) opacity, clear between labels."""
    colours, opacities = [], []
    for i, value in enumerate(table.values(), start=1):
        label = table[value]
        x = i if on == "INDEX" else value
        alpha = float(label.opacity) if label.visible else 0.0
        if not colours or colours[-1][0] < x - 0.5:  # a gap before this label (or the start): clear
            colours.append([x - 0.5, 0.0, 0.0, 0.0])
            opacities.append([x - 0.5, 0.0])
        colours += [[x - 0.5, *label.colour], [x + 0.5, *label.colour]]
        opacities += [[x - 0.5, alpha], [x + 0.5, alpha]]
    colours.append([colours[-1][0], 0.0, 0.0, 0.0])
    opacities.append([opacities[-1][0], 0.0])
    return TransferFunction(
        name,
        np.array(colours),
        np.array(opacities),
        unit_distance_voxels=unit_distance_voxels,
        metadata={"labels": table.to_json(), "rule": f"label map: {len(table)} labels ({table.source})"},
    )


LABEL_NAME = re.compile(r"(^|[^a-z])(labels?|seg|segmentation|segments?|mask|parcellation|aseg|aparc)([^a-z]|$)")
"""A file name that says label map (``nuclei_labels.tif``, ``brain.seg.nrrd``, ``aseg.mgz``, ``mask.nii``)."""


def _named_like_labels(volume):
    """An integer volume in a file named like a label map (its values still to be counted)."""
    name = os.path.basename(str(volume.metadata.get("path", volume.name))).lower()
    return np.asarray(volume.data).dtype.kind in "iub" and bool(LABEL_NAME.search(name))


def as_label_map(volume, choice="AUTO", table_path=""):
    """``volume`` as the import makes it (``choice``: AUTO, LABELS or INTENSITY; ``table_path``: a label table
    file or ""): a label map gets modality "LABELS" and its table in ``metadata["label_table"]``; LabelError when
    LABELS is asked of a volume that is not one, or the table cannot be read.

    AUTO takes a volume that says it is a label map: a reader's modality "LABELS" (a NIfTI of intent
    NIFTI_INTENT_LABEL, a 3D Slicer .seg.nrrd), or integer values in a file named like one with at most
    MAX_LABELS distinct values. An integer CT or MR volume is not one (its name says nothing of labels)."""
    if choice not in ("AUTO", "LABELS", "INTENSITY"):
        raise LabelError(f"labels: expected AUTO, LABELS or INTENSITY, found {choice!r}")
    told = choice == "LABELS" or volume.modality == "LABELS"
    if choice == "INTENSITY" or not (told or _named_like_labels(volume)):
        return volume
    try:
        values = label_values(volume.data)  # (counted once)
    except LabelError:
        if told:
            raise
        return volume  # named like one, but more values than a label map has: an intensity volume
    table = table_for(values, read_table(table_path) if table_path else None)
    volume.modality = "LABELS"
    volume.units = ""
    volume.metadata["label_table"] = table.to_json()
    return volume


# -- label tables ----------------------------------------------------------------------------------------------


def _lines(path):
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            return [line.strip() for line in handle]
    except OSError as error:
        raise LabelError(f"{os.path.basename(path)}: cannot be read ({error.strerror or error})") from error


def _byte(text, what, where):
    try:
        number = float(text)
    except ValueError:
        raise LabelError(f"{where}: expected {what} as a number, found {text!r}") from None
    if not 0 <= number <= 255:
        raise LabelError(f"{where}: expected {what} in 0–255, found {text}")
    return number / 255.0


def read_slicer(path):
    """A 3D Slicer colour table (``.ctbl``, or the ``.txt`` Slicer writes): ``value name R G B A`` per line,
    R, G, B, A in 0–255 (sRGB); ``#`` starts a comment."""
    labels = {}
    name = os.path.basename(path)
    for number, line in enumerate(_lines(path), start=1):
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        where = f"{name}, line {number}"
        if len(fields) < 5 or not re.fullmatch(r"-?\d+", fields[0]):
            raise LabelError(f"{where}: expected 'value name R G B [A]' (a 3D Slicer colour table), found {line!r}")
        value = int(fields[0])
        rgb = [_byte(t, c, where) for t, c in zip(fields[-4:-1] if len(fields) >= 6 else fields[-3:], "RGB")]
        alpha = _byte(fields[-1], "A", where) if len(fields) >= 6 else 1.0
        label_name = " ".join(fields[1:-4] if len(fields) >= 6 else fields[1:-3]) or f"label {value}"
        colour = tuple(float(c) for c in srgb_to_linear(np.array(rgb)))
        labels[value] = Label(value, label_name, colour, DEFAULT_OPACITY * alpha, alpha > 0 and value != 0)
    if not labels:
        raise LabelError(f"{name}: expected lines 'value name R G B A' (a 3D Slicer colour table), found none")
    return LabelTable(labels, name)


def read_itksnap(path):
    """An ITK-SNAP label description: ``IDX R G B A VIS MSH "LABEL"`` per line, R, G, B in 0–255 (sRGB), A (the
    label's opacity) in 0–1, VIS 0/1; ``#`` starts a comment."""
    labels = {}
    name = os.path.basename(path)
    for number, line in enumerate(_lines(path), start=1):
        if not line or line.startswith("#"):
            continue
        where = f"{name}, line {number}"
        try:
            fields = shlex.split(line)
        except ValueError as error:
            raise LabelError(f"{where}: {error} in {line!r}") from None
        if len(fields) != 8 or not re.fullmatch(r"-?\d+", fields[0]):
            raise LabelError(f'{where}: expected IDX R G B A VIS MSH "LABEL" (an ITK-SNAP label file), found {line!r}')
        value = int(fields[0])
        rgb = [_byte(t, c, where) for t, c in zip(fields[1:4], "RGB")]
        try:
            alpha, visible = float(fields[4]), int(fields[5])
        except ValueError:
            raise LabelError(f"{where}: expected A (0–1) and VIS (0 or 1) as numbers, found {fields[4:6]}") from None
        if not 0 <= alpha <= 1:
            raise LabelError(f"{where}: expected A in 0–1, found {fields[4]}")
        colour = tuple(float(c) for c in srgb_to_linear(np.array(rgb)))
        labels[value] = Label(value, fields[7], colour, DEFAULT_OPACITY * alpha, bool(visible) and value != 0)
    if not labels:
        raise LabelError(f'{name}: expected lines IDX R G B A VIS MSH "LABEL" (an ITK-SNAP label file), found none')
    return LabelTable(labels, name)


def read_table(path):
    """A label table from a 3D Slicer colour table or an ITK-SNAP label description (told apart by their lines)."""
    for line in _lines(path):
        if line and not line.startswith("#"):
            return read_itksnap(path) if '"' in line else read_slicer(path)
    raise LabelError(
        f"{os.path.basename(path)}: expected a 3D Slicer colour table or an ITK-SNAP label file, "
        "found no line of labels"
    )


# -- indicator grids (Cycles, EEVEE) ---------------------------------------------------------------------------

GROUP_REACH = 2
"""Labels of one group lie more than this many voxels apart (Chebyshev), so that a trilinear stencil never holds
voxels of two of them, nor of one and the other's ring (:func:`indicator_grids`)."""


def indicator_name(group):
    """The grid name of indicator group ``group`` (the material's Attribute node reads it)."""
    return f"vo_labels_{int(group)}"


def drawn_labels(table):
    """The labels a renderer draws: the visible ones with an opacity, in value order."""
    return [table[v] for v in table.values() if table[v].visible and table[v].opacity > 0.0]


def drawn_indices(table):
    """(value, index) of each drawn label, the index its place in ``table`` (as :func:`indexed` numbers them)."""
    order = {value: i for i, value in enumerate(table.values(), start=1)}
    return [(label.value, order[label.value]) for label in drawn_labels(table)]


def _spans(member):
    """The [low, high) index range of ``member``'s True voxels on each axis, or None when there are none."""
    spans = [np.flatnonzero(member.any(axis=tuple(a for a in range(3) if a != axis))) for axis in range(3)]
    if any(span.size == 0 for span in spans):
        return None
    return np.array([span[0] for span in spans]), np.array([span[-1] + 1 for span in spans])


def _dilated(mask, reach):
    """``mask`` grown by ``reach`` voxels along every axis (a (2·reach + 1)³ box), within its own shape."""
    grown = mask.copy()
    for axis in range(3):
        moved = np.moveaxis(grown, axis, 0)
        out = moved.copy()
        for step in range(1, reach + 1):
            out[step:] |= moved[:-step]
            out[:-step] |= moved[step:]
        grown = np.moveaxis(out, 0, axis)
    return grown


def label_groups(data, values, reach=GROUP_REACH):
    """``values`` (labels present in ``data``) split into groups whose labels lie more than ``reach`` voxels apart,
    greedily, the labels with most neighbours first: a list of lists of values. Labels that touch are never in one
    group; labels far apart share one (a segmentation of separate cells needs one or two groups)."""
    data = np.asarray(data)
    shape = np.array(data.shape[:3])
    boxes = {}
    for value in values:
        spans = _spans(data == value)
        if spans is not None:
            boxes[int(value)] = spans
    near = {value: set() for value in boxes}
    ordered = sorted(boxes)
    for i, a in enumerate(ordered):
        low_a, high_a = boxes[a]
        grown_low, grown_high = np.maximum(low_a - reach, 0), np.minimum(high_a + reach, shape)
        for b in ordered[i + 1 :]:
            low_b, high_b = boxes[b]
            low, high = np.maximum(grown_low, low_b), np.minimum(grown_high, high_b)
            if np.any(low >= high):
                continue  # their boxes, grown, do not meet
            box = tuple(slice(int(lo), int(hi)) for lo, hi in zip(grown_low, grown_high))
            around_a = _dilated(data[box] == a, reach)
            inner = tuple(slice(int(lo - g), int(hi - g)) for lo, hi, g in zip(low, high, grown_low))
            overlap = tuple(slice(int(lo), int(hi)) for lo, hi in zip(low, high))
            if np.any(around_a[inner] & (data[overlap] == b)):
                near[a].add(b)
                near[b].add(a)
    groups, group_of = [], {}
    for value in sorted(boxes, key=lambda v: (-len(near[v]), v)):
        taken = {group_of[other] for other in near[value] if other in group_of}
        group = next(g for g in range(len(groups) + 1) if g not in taken)
        if group == len(groups):
            groups.append([])
        groups[group].append(value)
        group_of[value] = group
    return [sorted(group) for group in groups]


def indicator_grids(data, labels, active_mask=None):
    """{:func:`indicator_name` (g): float32 (nx, ny, nz, 3)} for Cycles and EEVEE, which interpolate every grid
    trilinearly: ``labels`` is (value, index) of the labels to draw (:func:`drawn_indices`), put in groups of labels
    far apart (:func:`label_groups`). In a group's grid, x is 1 on the voxels of its labels (and ``active_mask``,
    where given: a crop) and 0 elsewhere; y is each label's index on its voxels and the ring of voxels around them.

    Where x exceeds ½ a sample is inside one of the group's labels, and every voxel of its stencil holds that
    label's index in y, so y reads it exactly: the colour of no other label appears. Between labels of two groups
    x₁ + x₂ ≤ 1, so at most one group claims a point. z is unused (0)."""
    data = np.asarray(data)
    index_of = dict((int(v), int(i)) for v, i in labels)
    grids = {}
    for group, members in enumerate(label_groups(data, list(index_of))):
        grid = np.zeros(data.shape[:3] + (3,), dtype=np.float32)
        for value in members:
            member = data == value
            if active_mask is not None:
                member &= active_mask
            spans = _spans(member)
            if spans is None:
                continue
            low, high = np.maximum(spans[0] - 1, 0), np.minimum(spans[1] + 1, data.shape[:3])
            box = tuple(slice(int(a), int(b)) for a, b in zip(low, high))
            grid[..., 0][member] = 1.0
            ring = _dilated(member[box], 1)
            grid[box + (1,)][ring] = float(index_of[value])
        grids[indicator_name(group)] = grid
    return grids
