"""The import's automatic transfer function (core.transfer_presets.default_for) shows the object, not its box: on
every shared volume and on generated data with a known foreground, the corners (background) stay clear and the
foreground is opaque enough to see."""

import numpy as np
import pytest

from helpers import shared
from voxel_optics.core import io
from voxel_optics.core.transfer_presets import default_for, otsu_threshold

CLEAR = 0.01  # mean opacity per voxel over the corner blocks: the background all but invisible
BLOCK = 6  # voxels on a side of each corner block


def corner_values(data):
    b = BLOCK
    blocks = [
        data[x, y, z]
        for x in (slice(0, b), slice(-b, None))
        for y in (slice(0, b), slice(-b, None))
        for z in (slice(0, b), slice(-b, None))
    ]
    return np.concatenate([block.ravel() for block in blocks])


@pytest.mark.parametrize(
    ("name", "fills_its_box"),
    [
        ("ct_chest_lung1.nrrd", False),
        ("mri_head_colin27.nii.gz", False),
        ("microscopy_nuclei.tif", False),
        ("microscopy_nuclei_labels.tif", False),
        ("protein_potential_mache.dx.gz", False),
        ("xray_density_1jzv.ccp4", True),
    ],
)
def test_every_shared_volume_shows_its_object_with_the_background_clear(name, fills_its_box):
    """Before: the microscopy stack's background got up to α 0.04 per voxel (an opaque green slab over 60 slices)
    and the density map's solvent 0.13 (a grey box filled with noise). A crystallographic map fills its whole box,
    so its corners are density too; it must still show its densest features."""
    volume = io.read(shared(name))
    data = volume.data if volume.data.ndim == 3 else volume.data[..., 0]
    tf = default_for(volume.modality, volume.value_range, data)
    finite = np.asarray(data, dtype=np.float64)[np.isfinite(data)]
    corners = corner_values(np.asarray(data, dtype=np.float64))
    corner_alpha = float(np.mean(tf.opacity(corners[np.isfinite(corners)])))
    seen = float(np.mean(tf.opacity(finite[:: max(1, finite.size // 2_000_000)]) > 0.02))
    densest = float(tf.opacity(np.percentile(finite, 99.9)))
    print(f"{name}: {tf.name} over {tf.value_range}, corners α {corner_alpha:.4f}, seen {seen:.1%}, top α {densest}")
    assert len(tf.metadata["rule"]) > 20  # the rule, with its numbers, for the UI and the reports
    if not fills_its_box:
        assert corner_alpha < CLEAR
    assert 0.002 < seen < 0.7  # something shows, and not the whole box
    assert densest > 0.2


def _spheres(shape, centres, radius):
    c = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1)
    return [np.linalg.norm(c - np.array(centre), axis=-1) < radius for centre in centres]


CENTRES = [(12, 12, 10), (30, 20, 12), (20, 34, 9)]


def test_fluorescence_background_is_clear_and_the_cells_show():
    rng = np.random.default_rng(1)
    shape = (44, 44, 20)
    data = rng.normal(1000.0, 60.0, shape)  # camera offset and background
    for i, inside in enumerate(_spheres(shape, CENTRES, 6)):
        data[inside] = rng.normal(3000.0 + 800.0 * i, 200.0, int(inside.sum()))
    data = np.clip(data, 0, 65535).astype(np.uint16)
    tf = default_for("MICROSCOPY", (float(data.min()), float(data.max())), data)
    assert float(np.mean(tf.opacity(corner_values(data.astype(np.float64))))) < 1e-3
    for inside in _spheres(shape, CENTRES, 3):
        assert float(np.mean(tf.opacity(data[inside].astype(np.float64)))) > 0.1


def test_density_map_solvent_is_clear_and_its_blobs_show():
    rng = np.random.default_rng(2)
    shape = (40, 40, 40)
    data = rng.normal(0.0, 1.0, shape)  # solvent noise
    c = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1)
    for centre in [(12, 12, 12), (26, 28, 20), (14, 30, 28)]:
        data += 10.0 * np.exp(-np.sum((c - np.array(centre)) ** 2, axis=-1) / (2 * 2.0**2))
    tf = default_for("DENSITY", (float(data.min()), float(data.max())), data)
    assert float(np.mean(tf.opacity(corner_values(data)))) < CLEAR
    assert float(tf.opacity(data[12, 12, 12])) > 0.2


def test_a_label_map_shows_every_label():
    shape = (44, 44, 20)
    data = np.zeros(shape, np.uint16)
    for label, inside in enumerate(_spheres(shape, CENTRES, 5), start=1):
        data[inside] = label
    tf = default_for("MICROSCOPY", (0.0, 3.0), data)
    assert float(tf.opacity(0.0)) == 0.0
    assert all(float(tf.opacity(float(label))) > 0.0 for label in (1, 2, 3))


def test_otsu_splits_two_populations():
    rng = np.random.default_rng(3)
    data = np.concatenate([rng.normal(100.0, 10.0, 30000), rng.normal(300.0, 20.0, 5000)])
    threshold = otsu_threshold(data)
    assert 140.0 < threshold < 260.0
    assert otsu_threshold(np.full(10, 3.0)) is None


def test_mr_background_below_otsus_threshold_is_clear():
    """A head of values 100…200 in a background of noise 0…60 (most of the box): the 1st percentile is in the
    noise, so the preset's clear range (its lowest 12 %) alone would show the noise's top as haze; Otsu's threshold
    moves the window until the clear range reaches it, and the rule says so."""
    rng = np.random.default_rng(3)
    data = rng.uniform(0.0, 60.0, (40, 40, 40))
    (head,) = _spheres(data.shape, [(20, 20, 20)], 12)
    data[head] = rng.uniform(100.0, 200.0, int(head.sum()))
    tf = default_for("MR", (float(data.min()), float(data.max())), data)
    threshold = otsu_threshold(data)
    assert 60.0 <= threshold <= 100.0
    assert float(tf.opacity(np.array([threshold]))[0]) == 0.0
    assert float(np.max(tf.opacity(data[~head]))) == 0.0  # all the noise is clear
    assert float(np.mean(tf.opacity(data[head]))) > 0.1
    assert "Otsu" in tf.metadata["rule"] and "moved" in tf.metadata["rule"]
    quiet = np.where(head, data, 0.0)  # no noise: the percentile window's clear range already covers it
    tf = default_for("MR", (0.0, float(quiet.max())), quiet)
    assert "already clear" in tf.metadata["rule"]
