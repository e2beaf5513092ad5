"""Tests of engine.kernel, the compiled ray caster: every mode against core.reference (float64) on the same scene.

Images are small (≤ 32²) so that the reference stays fast; the kernel is compiled once per
install (numba cache) — the first run of this file pays the JIT (~10–20 s on 2 cores).
"""

import os

import numpy as np
import pytest

pytest.importorskip("numba")

from voxel_optics.core import analytic, march, preintegrate, reference  # noqa: E402
from voxel_optics.core.camera import Camera  # noqa: E402
from voxel_optics.core.composite import ShadingParams  # noqa: E402
from voxel_optics.core.transfer import TransferFunction  # noqa: E402
from voxel_optics.engine import kernel  # noqa: E402

HEAD = os.path.join(
    os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))),
    "shared",
    "data",
    "volumes",
    "mri_head_colin27.nii.gz",
)
OPTICAL = ("XRAY", "EMISSION", "EMISSION_ABSORPTION", "SHADED", "SHADOWS")
TOLERANCE = 1e-3
MAX_ABS = 1e-4
"""The largest pixel difference from the reference: measured ≤ 6e-5 on the analytic scenes (float32 tables and
arithmetic against float64), so one pixel off by 0.02 fails where the RMSE bound alone would pass it."""


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) ** 2)))


def colour_tf(lo=0.0, hi=1.0, peak=0.6):
    """Colours varying over [lo, hi], opacity clear at lo, a ramp with a kink (TF nodes off the table grid)."""
    span = hi - lo
    return TransferFunction(
        "kernel-test",
        [[lo, 0.1, 0.2, 0.9], [lo + 0.45 * span, 1.0, 0.5, 0.1], [hi, 1.0, 1.0, 1.0]],
        [[lo + 0.05 * span, 0.0], [lo + 0.4 * span, 0.3], [hi, peak]],
    )


def centre_of(shape, affine):
    return affine[:3, :3] @ ((np.asarray(shape) - 1) / 2.0) + affine[:3, 3]


def view(center, distance, kind="PERSP", resolution=(24, 20), azimuth=35.0, elevation=20.0, **fields):
    options = dict(type=kind, resolution_x=resolution[0], resolution_y=resolution[1], clip_start=0.05, clip_end=1e4)
    if kind == "ORTHO":
        options["ortho_scale"] = 0.9 * distance
    options.update(fields)
    return Camera.orbit(center, distance, azimuth, elevation, **options)


def compare(data, affine, tf, camera, mode, step_voxels=0.5, classification="POST", **options):
    """(kernel image, kernel alpha, kernel stats, reference result), accelerations as given in options."""
    kernel_options = dict(options)
    kernel_options.setdefault("early_termination", None)
    reference_options = {
        key: value for key, value in options.items() if key not in ("early_termination", "empty_space_skipping")
    }
    scene = kernel.prepare(data, affine, tf, step_voxels=step_voxels)
    image, alpha, stats = kernel.render(scene, camera, mode, classification=classification, **kernel_options)
    ref_classification = "PREINTEGRATED" if classification == "PARTIAL" else classification
    if mode not in OPTICAL:
        ref_classification = "POST"
    ref = reference.render(
        data, affine, tf, camera, mode, step_voxels=step_voxels, classification=ref_classification, **reference_options
    )
    return image, alpha, stats, ref


# -- analytic volumes --------------------------------------------------------------------------------


def sphere_scene():
    data, affine = analytic.sphere_volume(n=20, spacing_mm=1.0, radius_mm=7.0, profile="LINEAR")
    return data, affine, colour_tf()


def slab_scene():
    data, affine = analytic.slab_volume(shape=(16, 18, 14), spacing_mm=1.5, axis=1, start=5, stop=12, value=0.8)
    return data, affine, colour_tf()


def gaussian_scene():
    data, affine = analytic.gaussian_volume(n=22, spacing_mm=1.0, width_mm=4.0, center_mm=(1.0, -1.5, 0.5))
    return data, affine, colour_tf()


def marschner_lobb_scene():
    data, affine = analytic.marschner_lobb_volume(n=24)
    return data, affine, colour_tf(0.0, 1.0, peak=0.4)


SCENES = {
    "sphere": sphere_scene,
    "slab": slab_scene,
    "gaussian": gaussian_scene,
    "marschner_lobb": marschner_lobb_scene,
}


@pytest.mark.parametrize("mode", kernel.MODES)
@pytest.mark.parametrize("scene_name", sorted(SCENES))
def test_every_mode_matches_the_reference_on_analytic_volumes(scene_name, mode):
    data, affine, tf = SCENES[scene_name]()
    center = centre_of(data.shape, affine)
    extent = float(np.max(np.array(data.shape) * np.linalg.norm(affine[:3, :3], axis=0)))
    kind = "ORTHO" if scene_name in ("slab", "marschner_lobb") else "PERSP"
    camera = view(center, 3.0 * extent, kind)
    options = {"iso_value": 0.45} if mode == "ISOSURFACE" else {}
    if mode == "LIT":  # (a bright sun: single scattering of a unit irradiance is dim)
        options = {"light_irradiance": 20.0, "light_direction": (0.3, -1.0, -0.5)}
    image, alpha, stats, ref = compare(data, affine, tf, camera, mode, **options)
    assert image.dtype == np.float32 and image.shape == (20, 24, 3) and alpha.shape == (20, 24)
    assert rmse(image, ref.image) <= TOLERANCE, (rmse(image, ref.image), stats)
    assert rmse(alpha, ref.alpha) <= TOLERANCE
    assert np.max(np.abs(image - ref.image)) <= MAX_ABS and np.max(np.abs(alpha - ref.alpha)) <= MAX_ABS
    assert stats["rays"] == ref.stats["rays"] > 0
    assert np.max(ref.image) > 0.05  # the scene shows something


@pytest.mark.parametrize("mode", ("XRAY", "EMISSION_ABSORPTION", "SHADED", "SHADOWS"))
def test_preintegrated_classification_matches_the_reference(mode):
    data, affine, tf = gaussian_scene()
    camera = view(centre_of(data.shape, affine), 60.0, "PERSP")
    image, alpha, stats, ref = compare(
        data, affine, tf, camera, mode, step_voxels=1.0, classification="PREINTEGRATED", empty_space_skipping=False
    )
    assert rmse(image, ref.image) <= TOLERANCE
    assert rmse(alpha, ref.alpha) <= TOLERANCE
    assert np.max(np.abs(image - ref.image)) <= MAX_ABS and np.max(np.abs(alpha - ref.alpha)) <= MAX_ABS
    assert stats["samples"] == ref.stats["samples"]  # ENDS placement: same samples as the reference walk


ONE_SAMPLING_CASES = {
    # (value of the cube, opacity points): a spike of half-width 0.001 between the table's nodes 127 and 128, a
    # spike wide enough to hold both, data just below an opacity edge at 0.3 (node 77 above it)
    "spike between nodes": (0.5, [[0.0, 0.0], [0.499, 0.0], [0.5, 0.9], [0.501, 0.0], [1.0, 0.0]]),
    "spike over nodes": (0.5, [[0.0, 0.0], [0.495, 0.0], [0.5, 0.9], [0.505, 0.0], [1.0, 0.0]]),
    "below an edge": (0.299, [[0.0, 0.0], [0.3, 0.0], [0.301, 0.8], [1.0, 0.8]]),
}


@pytest.mark.parametrize("case", sorted(ONE_SAMPLING_CASES))
def test_preintegration_takes_colour_and_opacity_from_one_sampling(case):
    """A homogeneous cube of value v seen along an axis (8 voxels deep), pre-integrated: opacity and colour are
    those of the transfer function as pre-integration samples it (core.preintegrate.sampled_tf, 256 nodes), in the
    kernel and the reference alike: α = 1 − e^(−8σ̃(v)), C ≈ c̃(v)·α. Colour once came from the table's nodes and
    opacity from a 16× finer integral: the spike between nodes rendered black and opaque (C = 0, α = 1) and the
    cube below the edge emitted colour with α = 0."""
    value, opacity_points = ONE_SAMPLING_CASES[case]
    tf = TransferFunction("one-sampling", [[0.0, 1.0, 0.2, 0.1], [1.0, 0.1, 0.3, 1.0]], opacity_points)
    data = np.full((8, 8, 8), value)
    affine = np.eye(4)
    nodes = preintegrate.sampled_tf(tf, 1.0, (value, value))
    alpha = -np.expm1(-8.0 * float(nodes.extinction(value)))
    colour = nodes.color(value) * alpha
    camera = Camera.look_at((3.5, 3.5, 40.0), (3.5, 3.5, 3.5), type="ORTHO", ortho_scale=4.0, resolution_x=4,
                            resolution_y=4, clip_start=0.05, clip_end=1e3)  # fmt: skip
    image, got_alpha, _, ref = compare(
        data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.5, classification="PREINTEGRATED", jitter=False
    )
    for pixels, alphas in ((image, got_alpha), (ref.image, ref.alpha)):
        np.testing.assert_allclose(alphas.reshape(-1), alpha, atol=1e-6)
        np.testing.assert_allclose(pixels.reshape(-1, 3), np.tile(colour, (16, 1)), atol=0.02 * alpha + 1e-6)
    if case == "spike between nodes":
        assert alpha == 0.0  # the nodes miss the spike: transparent, not black and opaque
    else:
        assert alpha > 0.5


def test_partial_preintegration_approaches_full_preintegration():
    """Moreland–Angel per segment (linear c and σ) vs the reference's full table: a different approximation of
    the same integral; they agree within 1e-3 at half-voxel steps and get closer as the step shrinks."""
    data, affine, tf = gaussian_scene()
    camera = view(centre_of(data.shape, affine), 60.0, "PERSP")
    errors = []
    for step in (1.0, 0.5):
        image, _, _, ref = compare(
            data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=step, classification="PARTIAL"
        )
        errors.append(rmse(image, ref.image))
    assert errors[1] <= TOLERANCE
    assert errors[1] < errors[0]


@pytest.mark.parametrize("classification", ["POST", "PARTIAL"])
def test_emission_is_the_integral_of_colour_times_extinction(classification):
    """EMISSION through a slab (value 1 inside, a one-voxel ramp at each face, constant colour): the pixel is
    c·∫σ(v(t)) dt = c·(7·σ(1) + 2·∫₀¹σ(v) dv) voxels, whatever the classification (partial pre-integration once
    gave c·∫σ·τ, a sixth of it here)."""
    data, affine = analytic.slab_volume(shape=(10, 10, 16), axis=2, start=4, stop=12)
    colour = np.array([0.2, 0.5, 1.0])
    tf = TransferFunction("flat", [[0.0, *colour], [1.0, *colour]], [[0.0, 0.0], [1.0, 0.3]])
    values = np.linspace(0.0, 1.0, 100001)
    ramp = float(np.mean(tf.extinction(values, 1.0)))  # ∫₀¹ σ(v) dv (σ is smooth: the mean of a fine grid)
    exact = colour * (7.0 * float(tf.extinction(np.array([1.0]), 1.0)[0]) + 2.0 * ramp)
    centre = centre_of(data.shape, affine)
    camera = Camera.look_at(centre + [0.0, 0.0, 40.0], centre, type="ORTHO", ortho_scale=4.0, resolution_x=4,
                            resolution_y=4, clip_start=0.05, clip_end=1e3)  # fmt: skip
    scene = kernel.prepare(data, affine, tf)
    image, _, _ = kernel.render(scene, camera, "EMISSION", step_voxels=0.1, classification=classification)
    np.testing.assert_allclose(image.reshape(-1, 3), np.tile(exact, (16, 1)), rtol=2e-3)


def test_xray_stops_only_below_the_transmittance_floor():
    """A dense slab (T ≈ e^−8 ≈ 3e-4) with early termination at opacity 0.99: the radiograph keeps its dark tone
    to within XRAY_TRANSMITTANCE_FLOOR (stopping at τ = −ln 0.01 once floored T at 0.01), in the kernel and the
    reference alike."""
    data, affine = analytic.slab_volume(shape=(10, 10, 16), axis=2, start=4, stop=12)
    sigma = 1.0  # per voxel inside (7 voxels of value 1); the two face ramps add ∫₀¹ σ(v) dv each
    alpha = -np.expm1(-sigma)
    tf = TransferFunction("dense", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0.0, 0.0], [1.0, alpha]])
    values = np.linspace(0.0, 1.0, 100001)
    depth = 7.0 * sigma + 2.0 * float(np.mean(tf.extinction(values, 1.0)))
    centre = centre_of(data.shape, affine)
    camera = Camera.look_at(centre + [0.0, 0.0, 40.0], centre, type="ORTHO", ortho_scale=4.0, resolution_x=4,
                            resolution_y=4, clip_start=0.05, clip_end=1e3)  # fmt: skip
    scene = kernel.prepare(data, affine, tf)
    image, _, _ = kernel.render(scene, camera, "XRAY", step_voxels=0.1, early_termination=0.99)
    ref = reference.render(data, affine, tf, camera, "XRAY", step_voxels=0.1, early_termination=0.99).image
    assert np.exp(-depth) < 1e-3
    for got in (image, ref):
        assert np.max(np.abs(got - np.exp(-depth))) <= reference.XRAY_TRANSMITTANCE_FLOOR


def test_emission_refuses_full_preintegration():
    data, affine, tf = gaussian_scene()
    scene = kernel.prepare(data, affine, tf)
    with pytest.raises(ValueError, match="EMISSION"):
        kernel.render(scene, view(centre_of(data.shape, affine), 60.0), "EMISSION", classification="PREINTEGRATED")


# -- a real dataset ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def head():
    if not os.path.exists(HEAD):
        pytest.skip(f"the MRI head is not at {HEAD}")
    from voxel_optics.core import io
    from voxel_optics.core.transfer import percentile_window, preset

    volume = io.read(HEAD, downsample=4)
    tf = preset("mri_t1_head", percentile_window(volume.data))
    return volume, tf


@pytest.mark.parametrize("mode", ("MIP", "AVERAGE", "XRAY", "EMISSION_ABSORPTION", "SHADED", "SHADOWS", "ISOSURFACE"))
def test_mri_head_matches_the_reference(head, mode):
    volume, tf = head
    center = centre_of(volume.shape, volume.affine)
    camera = view(center, 600.0, "PERSP", resolution=(32, 32), azimuth=30.0, elevation=15.0, clip_start=1.0)
    options = {"iso_value": 60.0} if mode == "ISOSURFACE" else {}
    if mode in ("SHADED", "SHADOWS"):
        options["light_direction"] = (-0.3, -0.5, -0.8)
    image, alpha, stats, ref = compare(volume.data, volume.affine, tf, camera, mode, step_voxels=1.0, **options)
    assert rmse(image, ref.image) <= TOLERANCE
    assert rmse(alpha, ref.alpha) <= TOLERANCE
    assert np.max(ref.image) > 0.1


# -- accelerations -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "mode", ("MIP", "MINIP", "XRAY", "EMISSION", "EMISSION_ABSORPTION", "SHADED", "SHADOWS", "ISOSURFACE")
)
def test_empty_space_skipping_keeps_the_image_and_saves_samples(head, mode):
    volume, tf = head
    scene = kernel.prepare(volume.data, volume.affine, tf)
    camera = view(centre_of(volume.shape, volume.affine), 500.0, "ORTHO", resolution=(32, 32), clip_start=1.0)
    options = dict(early_termination=None, iso_value=60.0)
    plain, plain_alpha, plain_stats = kernel.render(scene, camera, mode, empty_space_skipping=False, **options)
    fast, fast_alpha, fast_stats = kernel.render(scene, camera, mode, empty_space_skipping=True, **options)
    assert np.max(np.abs(fast - plain)) <= 1e-6
    assert np.max(np.abs(fast_alpha - plain_alpha)) <= 1e-6
    assert fast_stats["samples"] < plain_stats["samples"]
    if mode == "SHADOWS":
        assert fast_stats["light_samples"] < plain_stats["light_samples"]


def test_skipping_tables_never_skip_a_visible_value():
    """A macrocell is empty only when every table node a lookup in its [min, max] can read has opacity 0."""
    data = np.zeros((24, 24, 24))
    data[6:11, 6:11, 6:11] = 0.6  # a visible cube, read by macrocells 0 and 1 on each axis
    tf = TransferFunction("t", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0.0, 0.0], [0.199, 0.0], [1.0, 1.0]])
    scene = kernel.prepare(data, np.eye(4), tf, lut_size=64, macrocell=8)
    cells = march.Macrocells(data, 8)
    np.testing.assert_array_equal(scene.cell_min, cells.minimum.reshape(cells.counts).astype(np.float32))
    np.testing.assert_array_equal(scene.cell_max, cells.maximum.reshape(cells.counts).astype(np.float32))
    assert scene.cell_empty[2, 2, 2] == 1  # zeros only
    assert scene.cell_empty[0, 0, 0] == 0 and scene.cell_empty[1, 1, 1] == 0  # both read the 0.2 voxel
    assert scene.cell_empty.sum() == 27 - 8
    camera = view((11.5, 11.5, 11.5), 80.0, "ORTHO", resolution=(16, 16), ortho_scale=30.0)
    plain = kernel.render(scene, camera, "EMISSION_ABSORPTION", empty_space_skipping=False, early_termination=None)
    fast = kernel.render(scene, camera, "EMISSION_ABSORPTION", empty_space_skipping=True, early_termination=None)
    assert np.max(plain[0]) > 0
    assert np.max(np.abs(fast[0] - plain[0])) <= 1e-6
    assert fast[2]["samples"] < plain[2]["samples"]


def test_macrocells_match_core_march_with_void_voxels():
    rng = np.random.default_rng(3)
    data = rng.normal(size=(19, 9, 17))
    data[3, 4, 5] = np.nan
    data[10:, :, :] = np.nan
    scene = kernel.prepare(data, np.eye(4), colour_tf(-2.0, 2.0), macrocell=4)
    cells = march.Macrocells(data, 4)
    np.testing.assert_array_equal(scene.cell_min, cells.minimum.reshape(cells.counts).astype(np.float32))
    np.testing.assert_array_equal(scene.cell_max, cells.maximum.reshape(cells.counts).astype(np.float32))


def test_leap_map_is_the_chessboard_distance_to_the_nearest_cell_that_is_not_empty():
    rng = np.random.default_rng(5)
    empty = rng.random((9, 7, 11)) > 0.04
    leap = kernel.leap_distances(empty)
    full = np.argwhere(~empty)
    assert len(full) > 0
    for cell in np.ndindex(empty.shape):
        expected = 0 if not empty[cell] else int(np.abs(full - np.array(cell)).max(axis=1).min())
        assert leap[cell] == expected, cell
    assert (kernel.leap_distances(np.ones((3, 4, 5), dtype=bool)) == kernel.LEAP_CAP).all()
    assert (kernel.leap_distances(np.zeros((3, 4, 5), dtype=bool)) == 0).all()


def test_leap_codes_mark_boxes_of_empty_and_of_non_empty_cells():
    empty = np.ones((7, 7, 7), dtype=bool)
    empty[3, 3, 3] = False
    empty[0, :, :] = False  # a full wall
    codes = kernel.leap_codes(empty)
    assert codes[3, 3, 3] == kernel.DENSE + 1  # a lone full cell: its neighbours are empty
    assert codes[0, 3, 3] == kernel.DENSE + 1
    assert codes[2, 5, 5] == 2  # empty, the full wall two cells away
    for cell in np.ndindex(empty.shape):  # every cell in the box a code promises has the cell's kind
        code = int(codes[cell])
        reach = code - 1 if code < kernel.DENSE else code - kernel.DENSE - 1
        box = tuple(slice(max(c - reach, 0), c + reach + 1) for c in cell)
        assert (empty[box] == empty[cell]).all(), cell


@pytest.mark.parametrize(
    "values, dtype, offset",
    [
        (np.arange(0, 256, dtype=np.uint8), np.int16, 0.0),  # MRI-like bytes
        (np.arange(-1024, 3072, dtype=np.int16), np.int16, 0.0),  # CT Hounsfield units
        (np.arange(0, 65536, 7, dtype=np.uint16), np.int16, 32768.0),  # 16-bit microscopy above 32767
        (np.arange(-3, 90, dtype=np.float32), np.int16, 0.0),  # a float grid of whole numbers (Blender's)
        (np.array([0.0, 0.5, 2.0], dtype=np.float64), np.float32, 0.0),  # fractions
        (np.array([0, 70000], dtype=np.int32), np.float32, 0.0),  # a span int16 cannot hold
        (np.array([1.0, np.nan, np.inf], dtype=np.float32), np.float32, 0.0),
    ],
)
def test_grids_are_stored_exactly_in_the_smallest_form(values, dtype, offset):
    data = np.resize(values, (3, 4, len(values)))
    stored, value_offset = kernel.store(data)
    assert stored.dtype == dtype and value_offset == offset
    finite = np.isfinite(data.astype(np.float64))
    np.testing.assert_array_equal(stored.astype(np.float64)[finite] + value_offset, data.astype(np.float64)[finite])
    assert np.isnan(stored[~finite]).all()


@pytest.mark.parametrize("shape", [(9, 5, 17), (1, 8, 3), (16, 16, 16)])
def test_bricks_hold_every_voxel_and_the_tables_clamp_to_the_edge(shape):
    data = np.arange(np.prod(shape), dtype=np.float32).reshape(shape)
    scene = kernel.prepare(data, np.eye(4), colour_tf(0.0, float(data.max())))
    np.testing.assert_array_equal(scene.unbrick(scene.data), data)
    for table, n in zip(scene.addresses, shape):
        assert len(table) == n + 3
        assert table[0] == table[1] and table[n + 1] == table[n] and table[n + 2] == table[n]


def test_macrocells_are_near_cubes_in_space_and_skipping_stays_exact():
    """Auto macrocells of a CT-like grid (0.6 × 0.6 × 4 mm) span about as far on each axis; skipping keeps the image."""
    spacing = np.array([0.6, 0.6, 4.0])
    shape = (80, 80, 12)  # 48 mm a side
    x, y, z = (np.arange(n) * s - 0.5 * (n - 1) * s for n, s in zip(shape, spacing))
    r2 = x[:, None, None] ** 2 + y[None, :, None] ** 2 + z[None, None, :] ** 2
    data = np.exp(-r2 / (2.0 * 6.0**2))  # a Gaussian blob 6 mm wide: the outer cells are empty
    affine = np.diag([0.6, 0.6, 4.0, 1.0])
    scene = kernel.prepare(data, affine, colour_tf())
    sizes = np.array(scene.cell_size) * spacing
    assert scene.cell_size[0] > scene.cell_size[2] and sizes.max() / sizes.min() < 2.0
    camera = view(centre_of(data.shape, affine), 60.0, "PERSP", resolution=(24, 20))
    for mode in ("MIP", "MINIP", "EMISSION_ABSORPTION", "SHADED", "ISOSURFACE"):
        options = dict(early_termination=None, iso_value=0.3)
        plain = kernel.render(scene, camera, mode, empty_space_skipping=False, **options)
        fast = kernel.render(scene, camera, mode, empty_space_skipping=True, **options)
        assert np.max(np.abs(fast[0] - plain[0])) <= 1e-6, mode
        assert fast[2]["samples"] < plain[2]["samples"], mode


@pytest.mark.parametrize("mode", ("MIP", "MINIP"))
def test_brightest_cell_first_gives_the_marched_extremum(mode):
    """MIP/MINIP take a ray's macrocells brightest (darkest) first: the same image as every sample in order,
    with jitter, cutting planes and a camera inside the volume, from fewer samples."""
    data, affine, tf = gaussian_scene()
    rng = np.random.default_rng(2)
    data = data + 0.05 * rng.random(data.shape)  # many local maxima
    scene = kernel.prepare(data, affine, tf, macrocell=2)  # MIP's cells: 6 voxels a side
    center = centre_of(data.shape, affine)
    planes = [(center + [0.0, 0.0, 1.0], (0.1, 0.2, -1.0))]
    for camera in (
        view(center, 50.0, "PERSP"),
        Camera.look_at(
            center + [2.0, 1.0, 0.5], center + [10.0, 3.0, -1.0], lens_mm=20.0, resolution_x=20, resolution_y=16
        ),
    ):
        options = dict(jitter=True, seed=3, cutting_planes=planes)
        plain = kernel.render(scene, camera, mode, empty_space_skipping=False, **options)
        fast = kernel.render(scene, camera, mode, empty_space_skipping=True, **options)
        np.testing.assert_array_equal(fast[0], plain[0])
        assert fast[2]["samples"] < plain[2]["samples"]


@pytest.mark.parametrize("mode", ("XRAY", "EMISSION_ABSORPTION", "SHADED", "SHADOWS"))
def test_early_termination_error_is_bounded_and_saves_samples(mode):
    data, affine = analytic.sphere_volume(n=20, spacing_mm=1.0, radius_mm=8.0, value=1.0)
    tf = TransferFunction("opaque", [[0.0, 1.0, 0.8, 0.6], [1.0, 1.0, 0.8, 0.6]], [[0.0, 0.0], [1.0, 0.5]])
    scene = kernel.prepare(data, affine, tf, step_voxels=0.5)
    camera = view((0.0, 0.0, 0.0), 60.0, "PERSP", resolution=(20, 20))
    threshold = 0.99
    full, full_alpha, full_stats = kernel.render(scene, camera, mode, early_termination=None)
    cut, cut_alpha, cut_stats = kernel.render(scene, camera, mode, early_termination=threshold)
    brightest = 1.0 + ShadingParams().specular  # colour ≤ 1, shading adds at most k_s
    bound = (1.0 - threshold) * brightest * (2.0 if mode == "SHADOWS" else 1.0)  # SHADOWS: light rays stop too
    assert np.max(np.abs(cut - full)) <= bound
    assert np.max(np.abs(cut_alpha - full_alpha)) <= 1.0 - threshold
    assert cut_stats["samples"] < full_stats["samples"]
    assert cut_stats["rays_stopped"] > 0 and full_stats["rays_stopped"] == 0
    if mode == "SHADOWS":
        assert cut_stats["light_samples"] < full_stats["light_samples"]
    ref = reference.render(data, affine, tf, camera, mode, step_voxels=0.5, early_termination=threshold)
    assert rmse(cut, ref.image) <= TOLERANCE


# -- geometry ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "fields",
    [
        dict(type="PERSP", lens_mm=35.0, shift_x=0.1, shift_y=-0.05, resolution_x=13, resolution_y=7),
        dict(type="PERSP", sensor_fit="VERTICAL", resolution_x=9, resolution_y=14, clip_start=0.5),
        dict(type="ORTHO", ortho_scale=7.5, shift_x=-0.2, resolution_x=6, resolution_y=11, clip_start=0.0),
    ],
)
def test_kernel_rays_are_the_camera_rays(fields):
    camera = Camera.look_at((3.0, -4.0, 2.5), (0.2, 0.1, -0.3), **fields)
    origins, directions, lengths = kernel.kernel_rays(camera)
    expected_origins, expected_directions = camera.rays()
    np.testing.assert_allclose(origins, expected_origins, atol=1e-12)
    np.testing.assert_allclose(directions, expected_directions, atol=1e-12)
    np.testing.assert_allclose(lengths, camera.clip_lengths(), rtol=1e-12)


def oblique_affine():
    """Anisotropic voxels (1, 1.5, 2 mm), rotated and offset: index, world and gradient spaces all differ."""
    angle = np.radians(25.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    affine = np.eye(4)
    affine[:3, :3] = rotation @ np.diag([1.0, 1.5, 2.0])
    affine[:3, 3] = [4.0, -3.0, 7.0]
    return affine


@pytest.mark.parametrize("mode", ("EMISSION_ABSORPTION", "SHADED", "ISOSURFACE", "MIP"))
def test_oblique_anisotropic_volume_with_cutting_planes(mode):
    data, _ = analytic.gaussian_volume(n=18, width_mm=4.0)
    affine = oblique_affine()
    center = centre_of(data.shape, affine)
    planes = [
        (center + [0.0, 0.0, 2.0], (0.2, 0.1, -1.0)),  # keep below z ≈ centre + 2
        {"point": center, "normal": (1.0, 0.0, 0.0), "inverted": True},
    ]  # keep x < centre
    camera = view(center, 80.0, "PERSP", azimuth=-20.0, elevation=35.0)
    options = {"iso_value": 0.3} if mode == "ISOSURFACE" else {}
    image, alpha, stats, ref = compare(
        data, affine, colour_tf(), camera, mode, cutting_planes=planes, light_direction=(0.4, -0.2, -1.0), **options
    )
    assert rmse(image, ref.image) <= TOLERANCE
    assert stats["rays"] == ref.stats["rays"]
    uncut = kernel.render(kernel.prepare(data, affine, colour_tf(), step_voxels=0.5), camera, mode, **options)[0]
    assert rmse(uncut, image) > 1e-3  # the planes matter


@pytest.mark.parametrize("mode", ("EMISSION_ABSORPTION", "MIP", "SHADED"))
def test_camera_inside_the_volume(mode):
    data, affine, tf = gaussian_scene()
    center = centre_of(data.shape, affine)
    camera = Camera.look_at(
        center + [2.0, 1.0, 0.5],
        center + [10.0, 3.0, -1.0],
        lens_mm=20.0,
        resolution_x=20,
        resolution_y=16,
        clip_start=0.5,
    )
    image, alpha, stats, ref = compare(data, affine, tf, camera, mode)
    assert stats["rays"] == stats["rays_total"]
    assert rmse(image, ref.image) <= TOLERANCE


def test_void_voxels_and_integer_data():
    data = (analytic.sphere_volume(n=18, radius_mm=6.0, profile="LINEAR")[0] * 1000).astype(np.int16)
    affine = np.diag([1.0, 1.0, 1.0, 1.0])
    tf = colour_tf(0.0, 1000.0)
    camera = view(centre_of(data.shape, affine), 50.0, "ORTHO")
    for mode in ("EMISSION_ABSORPTION", "MIP", "AVERAGE"):
        image, _, _, ref = compare(data, affine, tf, camera, mode)
        assert rmse(image, ref.image) <= TOLERANCE
    voids = data.astype(np.float64)
    voids[8:10, 5:12, 3:15] = np.nan
    voids[2, 2, 2] = np.inf
    zeros = np.nan_to_num(voids, nan=0.0, posinf=0.0)
    for mode in ("EMISSION_ABSORPTION", "SHADED", "MINIP", "AVERAGE", "ISOSURFACE"):
        image, _, _, ref = compare(voids, affine, tf, camera, mode, iso_value=400.0)
        assert np.all(np.isfinite(image))
        assert rmse(image, ref.image) <= TOLERANCE
        if mode in ("AVERAGE", "ISOSURFACE"):  # where a void voxel read as 0 would show
            as_zero = reference.render(zeros, affine, tf, camera, mode, iso_value=400.0).image
            assert rmse(image, as_zero) > 3 * TOLERANCE, mode


def test_background_and_misses():
    data, affine, tf = sphere_scene()
    camera = view(centre_of(data.shape, affine), 25.0, "PERSP", lens_mm=20.0)  # the box does not fill the view
    for mode in ("EMISSION_ABSORPTION", "XRAY", "MIP"):
        image, alpha, stats, ref = compare(data, affine, tf, camera, mode, background=(0.2, 0.3, 0.4))
        assert stats["rays"] < stats["rays_total"]
        assert rmse(image, ref.image) <= TOLERANCE
        assert rmse(alpha, ref.alpha) <= TOLERANCE


# -- jitter, bands, API -----------------------------------------------------------------------------------


def test_jitter_is_deterministic_and_unbiased():
    data, affine, tf = gaussian_scene()
    scene = kernel.prepare(data, affine, tf, step_voxels=1.0)
    camera = view(centre_of(data.shape, affine), 60.0, "PERSP", resolution=(32, 32))
    first = kernel.render(scene, camera, "EMISSION_ABSORPTION", jitter=True, seed=7)[0]
    again = kernel.render(scene, camera, "EMISSION_ABSORPTION", jitter=True, seed=7)[0]
    other = kernel.render(scene, camera, "EMISSION_ABSORPTION", jitter=True, seed=8)[0]
    steady = kernel.render(scene, camera, "EMISSION_ABSORPTION", jitter=False)[0]
    np.testing.assert_array_equal(first, again)
    assert np.max(np.abs(first - other)) > 0
    assert np.max(np.abs(first - steady)) > 0
    fine = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=0.125).image
    assert abs(float(np.mean(first - fine))) < 2e-3  # noise, not bias


def test_jittered_emission_through_a_sharp_slab_is_unbiased():
    """EMISSION through a slab with sharp faces (8 voxels, step TF) at steps of 0.7 voxel: without jitter every
    ray counts 11 or 12 whole steps (4–5 % off); with jitter the step grid's phase is uniform, so the mean over
    pixels and seeds is c·σ·8 to within its noise (0.2 %; a phase drawn from half the interval would shift it by a
    quarter step, 2 %)."""
    data, affine = analytic.slab_volume(shape=(6, 6, 16), axis=2, start=4, stop=12)
    tf = TransferFunction(
        "step", [[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]], [[0, 0], [0.499, 0], [0.501, 0.2], [1, 0.2]]
    )
    exact = 8.0 * float(tf.extinction(np.array([1.0]), 1.0)[0])
    centre = centre_of(data.shape, affine)
    camera = Camera.look_at(centre + [0.0, 0.0, 40.0], centre, type="ORTHO", ortho_scale=3.0, resolution_x=4,
                            resolution_y=4, clip_start=0.05, clip_end=1e3)  # fmt: skip
    scene = kernel.prepare(data, affine, tf)
    steady = kernel.render(scene, camera, "EMISSION", step_voxels=0.7)[0][..., 0]
    jittered = [
        kernel.render(scene, camera, "EMISSION", step_voxels=0.7, jitter=True, seed=s)[0][..., 0] for s in range(16)
    ]
    assert np.min(np.abs(steady / exact - 1.0)) > 0.03
    assert float(np.mean(jittered)) == pytest.approx(exact, rel=0.01)


def test_tile_callback_reports_bands_and_can_cancel():
    data, affine, tf = sphere_scene()
    scene = kernel.prepare(data, affine, tf)
    camera = view(centre_of(data.shape, affine), 40.0, "PERSP", resolution=(12, 20))
    bands = []
    whole = kernel.render(scene, camera, "SHADED")[0]
    image, _, stats = kernel.render(
        scene, camera, "SHADED", band_rows=6, tile_callback=lambda a, b, img, alpha: bands.append((a, b))
    )
    assert bands == [(0, 6), (6, 12), (12, 18), (18, 20)]
    np.testing.assert_array_equal(image, whole)
    _, _, stats = kernel.render(scene, camera, "SHADED", band_rows=6, tile_callback=lambda *args: True)
    assert stats["cancelled"]
    single, _, stats = kernel.render(scene, camera, "SHADED", threads=1)
    assert stats["threads"] == 1
    np.testing.assert_array_equal(single, whole)


def test_light_volume_matches_the_reference_light_pass():
    data, affine, tf = gaussian_scene()
    scene = kernel.prepare(data, affine, tf, step_voxels=0.5)
    to_light = np.array([0.3, -0.4, 0.87])
    light, samples = kernel.light_volume(scene, to_light)
    want = reference.light_volume(
        data, affine, tf, -to_light, step_voxels=0.5, empty_space_skipping=False, view_direction=(0.0, 0.0, -1.0)
    )
    # the table's texel spacing (1/4095 of the TF range) smooths the TF's kinks: ~3e-5 here
    assert np.max(np.abs(light - want)) < 1e-4
    assert samples > 0


def test_errors_say_what_is_wrong():
    data, affine, tf = sphere_scene()
    scene = kernel.prepare(data, affine, tf)
    camera = view((0.0, 0.0, 0.0), 40.0)
    with pytest.raises(ValueError, match="unknown mode"):
        kernel.render(scene, camera, "PAINT")
    with pytest.raises(ValueError, match="iso_value"):
        kernel.render(scene, camera, "ISOSURFACE")
    with pytest.raises(ValueError, match="classification"):
        kernel.render(scene, camera, "EMISSION_ABSORPTION", classification="PRE")
    with pytest.raises(ValueError, match="at most 8"):
        kernel.render(scene, camera, "MIP", cutting_planes=[((0, 0, 0), (1, 0, 0))] * 9)
    with pytest.raises(ValueError, match="3D"):
        kernel.prepare(np.zeros((4, 4)), affine, tf)


def test_step_tables_follow_the_step_and_tf_swaps_keep_the_grid():
    data, affine, tf = gaussian_scene()
    scene = kernel.prepare(data, affine, tf, step_voxels=1.0)
    camera = view(centre_of(data.shape, affine), 60.0, "ORTHO")
    for step in (1.0, 0.25):
        image = kernel.render(scene, camera, "EMISSION_ABSORPTION", step_voxels=step, early_termination=None)[0]
        ref = reference.render(data, affine, tf, camera, "EMISSION_ABSORPTION", step_voxels=step).image
        assert rmse(image, ref) <= TOLERANCE
    table = scene.step_table(scene.step(0.25))
    sigma = scene.lut_sigma.astype(np.float64)
    np.testing.assert_allclose(table[:, 3], -np.expm1(-sigma * scene.step(0.25)), rtol=1e-6, atol=1e-7)
    other_tf = colour_tf(0.2, 0.9, peak=0.9)
    swapped = scene.with_transfer_function(other_tf)
    assert swapped.data is scene.data
    image = kernel.render(swapped, camera, "EMISSION_ABSORPTION", early_termination=None)[0]
    ref = reference.render(data, affine, other_tf, camera, "EMISSION_ABSORPTION", step_voxels=1.0).image
    assert rmse(image, ref) <= TOLERANCE


def test_warm_up_reports_seconds():
    seconds = kernel.warm_up()
    assert 0.0 < seconds < 600.0


@pytest.mark.parametrize("mode", ["EMISSION_ABSORPTION", "MIP", "XRAY"])
def test_a_new_transfer_function_on_a_prepared_scene_renders_as_a_fresh_one(mode):
    """A stop edited in the UI: the engine swaps the tables of its prepared scene (with_transfer_function) instead of
    storing the grid again; the image is the one a scene prepared from scratch with that function gives, bit for
    bit, and it differs from the old function's (so the swap is seen)."""
    data, affine = analytic.gaussian_volume(n=20, spacing_mm=1.0, width_mm=4.0)
    camera = view(centre_of(data.shape, affine), 40.0)
    old, new = colour_tf(peak=0.6), colour_tf(lo=0.1, hi=0.9, peak=0.3)
    swapped = kernel.with_transfer_function(kernel.prepare(data, affine, old), new)
    fresh = kernel.prepare(data, affine, new)
    assert swapped.data is not fresh.data  # (two scenes; the swapped one shares the old scene's bricks)
    image, alpha, _ = kernel.render(swapped, camera, mode, jitter=False)
    expected, expected_alpha, _ = kernel.render(fresh, camera, mode, jitter=False)
    np.testing.assert_array_equal(image, expected)
    np.testing.assert_array_equal(alpha, expected_alpha)
    before, _, _ = kernel.render(kernel.prepare(data, affine, old), camera, mode, jitter=False)
    assert np.abs(before - image).max() > 1e-3


# -- multichannel volumes ---------------------------------------------------------------------------------


def two_channel_scene():
    """A Gaussian blob and a sphere as two channels of one grid, each with its own transfer function."""
    from voxel_optics.core.channels import Channels

    blob, affine = analytic.gaussian_volume(n=20, spacing_mm=1.0, width_mm=4.0, center_mm=(2.0, -1.0, 0.5))
    sphere, _ = analytic.sphere_volume(n=20, spacing_mm=1.0, radius_mm=6.0, profile="LINEAR")
    data = np.stack([blob, sphere], axis=-1).astype(np.float32)
    green = TransferFunction("g", [[0.0, 0.0, 0.0, 0.0], [1.0, 0.1, 1.0, 0.2]], [[0.05, 0.0], [1.0, 0.5]])
    magenta = colour_tf(0.0, 1.0, peak=0.4)
    return data, affine, Channels([green, magenta])


@pytest.mark.parametrize("mode", kernel.CHANNEL_MODES)
def test_a_multichannel_volume_marches_its_channels_together_as_the_reference_does(mode):
    """σ = Σσ_c and Σσ_c·c_c at each sample (core.reference_channels), within the kernel's usual float32 bounds;
    a hidden channel drops out."""
    from voxel_optics.core.reference_channels import render_channels

    data, affine, chs = two_channel_scene()
    camera = view(centre_of(data.shape[:3], affine), 60.0)
    for visible in ([True, True], [False, True]):
        chs.visible = visible
        scene = kernel.prepare_channels(data, affine, chs, step_voxels=0.5)
        image, alpha, stats = kernel.render(scene, camera, mode, early_termination=None)
        ref = render_channels(data, affine, chs, camera, mode, step_voxels=0.5)
        assert rmse(image, ref.image) <= TOLERANCE and rmse(alpha, ref.alpha) <= TOLERANCE, visible
        assert np.max(np.abs(image - ref.image)) <= MAX_ABS, visible
        assert np.ptp(ref.image) > 0.05 and not stats["empty_space_skipping"]


def test_a_multichannel_scene_refuses_what_the_kernel_does_not_march_together():
    data, affine, chs = two_channel_scene()
    scene = kernel.prepare_channels(data, affine, chs)
    camera = view(centre_of(data.shape[:3], affine), 60.0)
    with pytest.raises(ValueError, match="channels together in"):
        kernel.render(scene, camera, "MIP")
    with pytest.raises(ValueError, match="post-classified"):
        kernel.render(scene, camera, "EMISSION_ABSORPTION", classification="PREINTEGRATED")
    chs.visible = [False, False]
    with pytest.raises(ValueError, match="no channel is shown"):
        kernel.prepare_channels(data, affine, chs)


# -- an intensity coloured by its label map --------------------------------------------------------------------


def labelled_scene(hidden=(), unlabelled="SHOW", strength=1.0):
    """A sphere of linear profile coloured by three labels (x thirds; the middle one green), its top unlabelled."""
    from voxel_optics.core.labelled import LabelledTransferFunction
    from voxel_optics.core.labels import Label, LabelTable

    data, affine = analytic.sphere_volume(n=20, spacing_mm=1.0, radius_mm=7.0, profile="LINEAR")
    labels = np.ones(data.shape, dtype=np.int32)
    labels[7:13], labels[13:] = 2, 3
    labels[:, :, 14:] = 0
    colours = {1: (1.0, 0.0, 0.0), 2: (0.0, 1.0, 0.0), 3: (0.0, 0.0, 1.0)}
    table = LabelTable({v: Label(v, f"l{v}", c, 0.8, v not in hidden) for v, c in colours.items()}, "test")
    tf = LabelledTransferFunction.from_table(colour_tf(0.0, 1.0, peak=0.5), labels, table, strength, unlabelled)
    return data.astype(np.float32), affine, tf


@pytest.mark.parametrize("mode", ("EMISSION_ABSORPTION", "EMISSION", "XRAY", "SHADED", "SHADOWS"))
def test_labels_colour_an_intensity_as_the_reference_does(mode):
    """core.labelled's model (nearest label, keep, colour weight) against the reference, with skipping on; a hidden
    label, hidden unlabelled voxels and a half strength change the image as they change the reference's."""
    first = None
    for options in ({}, {"hidden": (2,), "unlabelled": "HIDE", "strength": 0.5}):
        data, affine, tf = labelled_scene(**options)
        camera = view(centre_of(data.shape, affine), 60.0)
        light = {"light_direction": (-0.3, -0.2, -1.0)} if mode == "SHADOWS" else {}
        scene = kernel.prepare_labelled(data, affine, tf, step_voxels=0.5)
        image, alpha, stats = kernel.render(scene, camera, mode, early_termination=None, **light)
        ref = reference.render(data, affine, tf, camera, mode, step_voxels=0.5, **light)
        assert rmse(image, ref.image) <= TOLERANCE and rmse(alpha, ref.alpha) <= TOLERANCE, options
        assert np.max(np.abs(image - ref.image)) <= MAX_ABS, options
        assert np.ptp(ref.image) > 0.05
        if first is None:
            first = ref.image
        else:
            assert rmse(first, ref.image) > 0.01  # the options change the picture


def test_a_labelled_scene_refuses_projections_and_pre_integration():
    data, affine, tf = labelled_scene()
    scene = kernel.prepare_labelled(data, affine, tf)
    camera = view(centre_of(data.shape, affine), 60.0)
    with pytest.raises(ValueError, match="labels colour a volume post-classified in"):
        kernel.render(scene, camera, "MIP")
    with pytest.raises(ValueError, match="labels colour a volume post-classified in"):
        kernel.render(scene, camera, "EMISSION_ABSORPTION", classification="PREINTEGRATED")
    with pytest.raises(ValueError, match="shaped as the volume"):
        kernel.prepare_labelled(data[:-1], affine, tf)


# -- 2D transfer functions ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ("EMISSION_ABSORPTION", "EMISSION", "XRAY", "SHADED"))
def test_a_2d_transfer_function_matches_the_reference(mode):
    """σ from value × gradient magnitude (core.transfer2d): Levoy's contours around two iso values of a sphere of
    linear profile and of the Marschner–Lobb field, the kernel's float32 against the reference's float64."""
    from voxel_optics.core.transfer2d import levoy_iso_contours

    for data, affine in (sphere_scene()[:2], marschner_lobb_scene()[:2]):
        tf = levoy_iso_contours(colour_tf(), [0.3, 0.6], [0.6, 0.4], thickness=1.5, value_range=(0.0, 1.0))
        extent = float(np.max(np.array(data.shape) * np.linalg.norm(affine[:3, :3], axis=0)))
        camera = view(centre_of(data.shape, affine), 3.0 * extent)
        scene = kernel.prepare(data, affine, tf, step_voxels=0.5)
        image, alpha, _ = kernel.render(scene, camera, mode, early_termination=None)
        ref = reference.render(data, affine, tf, camera, mode, step_voxels=0.5)
        assert rmse(image, ref.image) <= TOLERANCE and np.max(np.abs(image - ref.image)) <= 10 * MAX_ABS, mode
        assert np.ptp(ref.image) > 0.05
        flat = reference.render(data, affine, tf.envelope(), camera, mode, step_voxels=0.5)
        assert rmse(flat.image, ref.image) > 10 * TOLERANCE  # (the gradient axis matters here)


def test_a_2d_transfer_function_skips_only_space_its_envelope_leaves_empty():
    from voxel_optics.core.transfer2d import levoy_iso_contours

    data, affine, _ = sphere_scene()
    tf = levoy_iso_contours(colour_tf(), [0.5], [0.7], thickness=1.0, value_range=(0.0, 1.0), gradient_max=0.3)
    camera = view(centre_of(data.shape, affine), 60.0)  # (the sphere: 20 mm across)
    scene = kernel.prepare(data, affine, tf, step_voxels=0.5)
    skipped = kernel.render(scene, camera, "EMISSION_ABSORPTION", early_termination=None, empty_space_skipping=True)
    full = kernel.render(scene, camera, "EMISSION_ABSORPTION", early_termination=None, empty_space_skipping=False)
    assert np.max(np.abs(skipped[0] - full[0])) <= 1e-6 and skipped[2]["samples"] < full[2]["samples"]
    with pytest.raises(ValueError, match="post-classified"):
        kernel.render(scene, camera, "EMISSION_ABSORPTION", classification="PREINTEGRATED")
