"""The Cycles OSL ray-marcher renders what core.reference renders: RMSE ≤ 1e-3 for every operator, volume and camera.

Each scene is rendered by Cycles (CPU, OSL, 1 sample through pixel centres, jitter off) with the
box and material of nodes.osl_material, and by core.reference with the same grid, matrix,
transfer function, camera numbers, step and accelerations (partial pre-integration, which
core.reference lacks, against a float64 walk of the same model). Renders are tiny (≤ 40 × 40).
"""

import json
import os

import numpy as np
import pytest
from mathutils import Matrix

from blender_env import ROOT, bpy, render_to_array
from voxel_optics.core import analytic, atlas, composite, march, preintegrate, reference, vdb
from voxel_optics.core.camera import Camera
from voxel_optics.core.composite import Over, ShadingParams
from voxel_optics.core.transfer import TransferFunction
from voxel_optics.nodes import osl_material

TOLERANCE = 1e-3
MRI_PATH = os.path.join(os.path.dirname(ROOT), "shared", "data", "volumes", "mri_head_colin27.nii.gz")
MODES = ("MIP", "MINIP", "AVERAGE", "XRAY", "EMISSION", "EMISSION_ABSORPTION", "SHADED", "ISOSURFACE")


# -- scenes -----------------------------------------------------------------------------------------


def _rotated_affine(shape, spacing_mm, angle_deg):
    """Anisotropic voxels, turned about z, centred on the origin: index → mm."""
    angle = np.radians(angle_deg)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    affine = np.eye(4)
    affine[:3, :3] = rotation @ np.diag(spacing_mm)
    affine[:3, 3] = -affine[:3, :3] @ (0.5 * (np.array(shape) - 1.0))
    return affine


def _mri_head(downsample=4, margin=2):
    """The Colin27 head, block-averaged by ``downsample``, in ``margin`` voxels of zeros, centred: (data, affine).

    The scan's own faces cut the neck and the ears; the zero margin keeps MIP and MINIP away from
    the one place where their step rule is discontinuous (a sliver segment appearing at the exit
    face as the ray length crosses a whole number of steps), where a sub-pixel offset between
    Cycles' ray and the reference's would change a pixel.
    """
    import nibabel

    image = nibabel.load(MRI_PATH)
    data = np.asarray(image.dataobj, dtype=np.float64)
    shape = tuple(n // downsample for n in data.shape)
    blocks = data[: shape[0] * downsample, : shape[1] * downsample, : shape[2] * downsample]
    blocks = blocks.reshape(shape[0], downsample, shape[1], downsample, shape[2], downsample).mean(axis=(1, 3, 5))
    blocks = np.pad(blocks, margin)
    shape = blocks.shape
    affine = np.eye(4)
    affine[:3, :3] = image.affine[:3, :3] * downsample
    affine[:3, 3] = -affine[:3, :3] @ (0.5 * (np.array(shape) - 1.0))
    return blocks, affine


GREY = TransferFunction(
    "grey",
    [[0.0, 0.0, 0.0, 0.0], [0.5, 0.9, 0.5, 0.2], [1.0, 1.0, 1.0, 0.9]],
    [[0.0, 0.0], [0.15, 0.0], [0.6, 0.4], [1.0, 0.7]],
)
HEAD = TransferFunction(
    "head",
    [[0.0, 0.0, 0.0, 0.0], [60.0, 0.8, 0.4, 0.3], [120.0, 1.0, 0.9, 0.8], [255.0, 1.0, 1.0, 1.0]],
    [[0.0, 0.0], [30.0, 0.0], [90.0, 0.25], [255.0, 0.6]],
)


class Scene:
    """A grid, its index → scene matrix, a TF, a camera and the options both renderers get."""

    def __init__(self, name, data, affine_mm, tf, camera, iso_value, scene_units_per_mm=0.01, planes=()):
        self.name, self.data, self.tf, self.camera, self.iso_value = name, data, tf, camera, iso_value
        self.affine_mm = affine_mm
        self.index_to_scene = np.diag([scene_units_per_mm] * 3 + [1.0]) @ affine_mm
        self.voxel_size = reference.voxel_size_of(self.index_to_scene)
        self.planes = planes


def _scene(name):
    if name == "gaussian":
        data, affine = analytic.gaussian_volume(n=24, width_mm=4.0, center_mm=(1.0, -0.5, 0.5))
        camera = Camera.look_at((0.9, -1.2, 0.6), (0.0, 0.0, 0.0), lens_mm=50.0, resolution_x=40, resolution_y=32)
        return Scene(name, data, affine, GREY, camera, 0.5)
    if name == "sphere":
        data, affine = analytic.sphere_volume(n=24, radius_mm=10.0, profile="LINEAR")
        camera = Camera.look_at(
            (1.0, 0.6, 0.8), (0.0, 0.0, 0.0), type="ORTHO", ortho_scale=0.34, resolution_x=36, resolution_y=36
        )
        return Scene(name, data, affine, GREY, camera, 0.5)
    if name == "ramp":
        # a ramp on anisotropic, rotated voxels, seen by a perspective camera *inside* the volume
        shape = (16, 20, 24)
        data, _ = analytic.ramp_volume(shape=shape, axis=2)
        data = data * (0.75 + 0.25 * np.cos(np.linspace(0.0, np.pi, shape[0])))[:, None, None]
        affine = _rotated_affine(shape, (0.8, 1.0, 1.3), 30.0)
        camera = Camera.look_at(
            (0.02, -0.05, -0.08), (0.0, 0.05, 0.2), lens_mm=24.0, clip_start=0.01, resolution_x=40, resolution_y=32
        )
        planes = [((0.0, 0.0, 0.0), (0.3, 1.0, 0.2))]
        setup = Scene(name, data, affine, GREY, camera, 0.5, planes=planes)
        inside = np.linalg.inv(setup.index_to_scene) @ np.append(camera.location, 1.0)
        assert np.all(np.abs(inside[:3] - 0.5 * (np.array(shape) - 1.0)) < 0.5 * np.array(shape)), "camera not inside"
        return setup
    if name == "mri":
        data, affine = _mri_head()
        camera = Camera.orbit((0.0, 0.0, 0.0), 5.0, -70.0, 15.0, lens_mm=60.0, resolution_x=40, resolution_y=40)
        return Scene(name, data, affine, HEAD, camera, 80.0)
    raise KeyError(name)


_SCENES = {}
_SETTINGS = (
    "device",
    "shading_system",
    "samples",
    "use_adaptive_sampling",
    "use_denoising",
    "pixel_filter_type",
    "filter_width",
    "transparent_max_bounces",
)


@pytest.fixture(scope="module", autouse=True)
def restore_cycles_settings():
    """These tests set a 0.01-pixel filter and 1 sample: give the next test module the settings it had."""
    cycles = bpy.context.scene.cycles
    saved = {name: getattr(cycles, name) for name in _SETTINGS}
    engine = bpy.context.scene.render.engine
    yield
    for name, value in saved.items():
        setattr(cycles, name, value)
    bpy.context.scene.render.engine = engine


def scene_named(name):
    if name not in _SCENES:
        _SCENES[name] = _scene(name)
    return _SCENES[name]


# -- rendering --------------------------------------------------------------------------------------


def _fresh(background):
    for collection in (bpy.data.objects, bpy.data.meshes, bpy.data.materials, bpy.data.cameras, bpy.data.worlds):
        for item in list(collection):
            collection.remove(item)
    scene = bpy.context.scene
    osl_material.apply_osl_render_settings(scene, samples=1, pixel_centres=True)
    world = bpy.data.worlds.new("VO test world")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*background, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world
    return scene


def blender_camera(scene, camera):
    """A Blender camera with the numbers of the core Camera ``camera``."""
    data = bpy.data.cameras.new("VO test camera")
    data.type, data.lens = camera.type, camera.lens_mm
    data.sensor_width, data.sensor_height, data.sensor_fit = (
        camera.sensor_width_mm,
        camera.sensor_height_mm,
        camera.sensor_fit,
    )
    data.ortho_scale, data.shift_x, data.shift_y = camera.ortho_scale, camera.shift_x, camera.shift_y
    data.clip_start, data.clip_end = camera.clip_start, camera.clip_end
    obj = bpy.data.objects.new("VO test camera", data)
    scene.collection.objects.link(obj)
    obj.matrix_world = Matrix(camera.matrix_world.tolist())
    scene.camera = obj
    scene.render.resolution_x, scene.render.resolution_y = camera.resolution_x, camera.resolution_y
    scene.render.resolution_percentage = 100


def render_both(setup, mode, tmp_path, classification="POST", background=(0.0, 0.0, 0.0), half=False, **options):
    """(OSL image, reference image), each (H, W, 3) float, for ``setup`` in ``mode``; ``half``: 16-bit atlas."""
    options = {"step_voxels": 1.0, "early_termination": None, "empty_space_skipping": False, **options}
    background = (1.0, 1.0, 1.0) if mode == "XRAY" else background
    scene = _fresh(background)
    blender_camera(scene, setup.camera)
    osl_material.build_osl_box(
        setup.name,
        setup.data,
        setup.index_to_scene,
        setup.voxel_size,
        setup.tf,
        mode,
        str(tmp_path.parent / "atlas-cache"),
        planes=setup.planes,
        classification=classification,
        jitter=options.pop("jitter", False),
        iso_value=setup.iso_value,
        half=half,
        **options,
    )
    image = render_to_array(scene, tmp_path / f"{setup.name}-{mode}.exr")[..., :3]
    if classification == "PARTIAL":
        expected = partial_reference(setup, mode, options["step_voxels"], background)
    else:
        expected = reference.render(
            setup.data,
            setup.index_to_scene,
            setup.tf,
            setup.camera,
            mode,
            cutting_planes=setup.planes,
            background=background,
            iso_value=setup.iso_value,
            classification=classification,
            voxel_size=setup.voxel_size,
            **options,
        ).image
    return image, expected


def partial_reference(setup, mode, step_voxels, background):
    """Moreland–Angel partial pre-integration in float64 (exact Ψ) on core.march's segments: 'PARTIAL' ground truth.

    core.reference has no 'PARTIAL' classification (its 'PREINTEGRATED' integrates the TF exactly
    for values linear along a segment); this is the same walk with colour and extinction linear
    along a segment instead, shaded as core.reference shades SHADED.
    """
    origins, directions = setup.camera.rays()
    shape = origins.shape[:2]
    rays = march.clip_rays(
        origins.reshape(-1, 3),
        directions.reshape(-1, 3),
        setup.camera.clip_lengths().ravel(),
        setup.index_to_scene,
        setup.data.shape,
        osl_material.scene_planes(setup.planes),
    )
    accumulator = Over(len(rays))
    field = march.GridField(setup.data)
    step = step_voxels * setup.voxel_size
    shading = ShadingParams()
    span = setup.tf.value_range[1] - setup.tf.value_range[0]
    to_world = np.linalg.inv(setup.index_to_scene[:3, :3])

    def visit(batch):
        color_f, color_b = setup.tf.color(batch.values_front), setup.tf.color(batch.values)
        sigma_f = setup.tf.extinction(batch.values_front, setup.voxel_size)
        sigma_b = setup.tf.extinction(batch.values, setup.voxel_size)
        color, opacity = preintegrate.partial_segment(color_f, color_b, sigma_f, sigma_b, batch.lengths)
        if mode == "SHADED":  # core.reference's shading at the segment midpoint, headlight
            mid = rays.points(batch.rows, 0.5 * (batch.t_front + batch.t_back))
            normals = composite.unit_normals(
                field.gradient(mid) @ to_world, shading.gradient_epsilon * span / setup.voxel_size
            )
            view = rays.directions_world[batch.rows]
            factor, highlight = composite.lighting(normals, -view, -view, shading)
            color = composite.shade_premultiplied(color, opacity, factor, highlight)
        accumulator.add(batch.rows, color, 0.5 * (sigma_f + sigma_b) * batch.lengths)

    march.walk(rays, field, step, visit, placement=march.ENDS)
    rgb = np.tile(np.asarray(background, dtype=np.float64), (shape[0] * shape[1], 1))
    if mode == "XRAY":
        rgb[rays.ids] = np.exp(-accumulator.depth)[:, None]
    else:
        rgb[rays.ids] = accumulator.finish(np.asarray(background))[0]
    return rgb.reshape(shape + (3,))


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a, dtype=np.float64) - b) ** 2)))


# -- accuracy -----------------------------------------------------------------------------------------


def mirrored(setup):
    """The scene with values v → lo + hi − v and the TF mirrored to match: MINIP of it shows what MIP shows."""
    lo, hi = setup.tf.value_range
    return Scene(
        setup.name + "-mirrored",
        lo + hi - setup.data,
        setup.affine_mm,
        setup.tf.windowed(hi, lo),
        setup.camera,
        lo + hi - setup.iso_value,
        planes=setup.planes,
    )


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("volume", ["gaussian", "sphere", "ramp", "mri"])
def test_every_operator_matches_the_reference(volume, mode, tmp_path):
    setup = scene_named(volume)
    if mode == "MINIP":
        setup = mirrored(setup)  # a minimum inside the volume, the box's faces (high values) black
    image, expected = render_both(setup, mode, tmp_path)
    assert np.ptp(expected) > 0.05, "a blank reference image tests nothing"
    assert rmse(image, expected) <= TOLERANCE, f"{volume} {mode}: RMSE {rmse(image, expected):.2e}"


@pytest.mark.parametrize("classification", ["PREINTEGRATED", "PARTIAL"])
@pytest.mark.parametrize("mode", ["XRAY", "EMISSION_ABSORPTION", "SHADED"])
@pytest.mark.parametrize("volume", ["gaussian", "mri"])
def test_preintegrated_classification_matches(volume, mode, classification, tmp_path):
    image, expected = render_both(scene_named(volume), mode, tmp_path, classification=classification)
    assert rmse(image, expected) <= TOLERANCE, f"{volume} {mode} {classification}: RMSE {rmse(image, expected):.2e}"


def test_jittered_start_still_converges_to_the_reference(tmp_path):
    """Jitter moves every sample (first segments shorter than the table's, integrated in Ψ pieces).

    The per-pixel phases are OSL's hash, not the reference's generator, so the images differ by
    the sampling error only: pre-integration keeps that small; post-classification shows noise.
    """
    setup = scene_named("gaussian")
    for classification, tolerance in (("PREINTEGRATED", 2e-3), ("POST", 2e-2)):
        image, expected = render_both(
            setup, "EMISSION_ABSORPTION", tmp_path, classification=classification, jitter=True
        )
        plain, _ = render_both(setup, "EMISSION_ABSORPTION", tmp_path, classification=classification)
        assert 0 < rmse(image, plain) and rmse(image, expected) <= tolerance, classification


@pytest.mark.parametrize("mode", ["MIP", "MINIP", "XRAY", "EMISSION_ABSORPTION", "SHADED"])
def test_accelerations_keep_the_image(mode, tmp_path):
    """Empty-space skipping changes nothing; early termination matches the reference's at the same threshold."""
    setup = mirrored(scene_named("mri")) if mode == "MINIP" else scene_named("mri")
    image, expected = render_both(setup, mode, tmp_path, empty_space_skipping=True, macrocell=4, early_termination=0.95)
    assert rmse(image, expected) <= TOLERANCE, f"{mode}: RMSE {rmse(image, expected):.2e}"


def test_empty_space_skipping_reads_the_emptiness_table(tmp_path):
    """Pointing the shader at a table that calls every macrocell empty leaves only the background."""
    setup = scene_named("gaussian")
    image, expected = render_both(setup, "EMISSION_ABSORPTION", tmp_path, empty_space_skipping=True)
    assert rmse(image, expected) <= TOLERANCE and image.max() > 0.1
    table = atlas.write_emptiness_table(TransferFunction("clear", [[0, 0, 0, 0]], [[0, 0.0]]), tmp_path / "none.exr")
    script = bpy.data.materials[osl_material.material_name(setup.name)].node_tree.nodes["Script"]
    script.inputs["EmptinessTable"].default_value = table.path
    assert render_to_array(bpy.context.scene, tmp_path / "skipped.exr")[..., :3].max() == 0.0


@pytest.mark.parametrize("mode", ["SHADED", "ISOSURFACE"])
def test_a_sun_lights_like_the_reference(mode, tmp_path):
    image, expected = render_both(scene_named("gaussian"), mode, tmp_path, light_direction=(-1.0, 0.5, -2.0))
    assert rmse(image, expected) <= TOLERANCE, f"{mode}: RMSE {rmse(image, expected):.2e}"


def test_background_shows_through_by_the_transmittance(tmp_path):
    image, expected = render_both(scene_named("gaussian"), "EMISSION_ABSORPTION", tmp_path, background=(0.2, 0.3, 0.5))
    assert rmse(image, expected) <= TOLERANCE
    assert image[0, 0] == pytest.approx((0.2, 0.3, 0.5), abs=1e-6)


@pytest.mark.parametrize("classification", ["POST", "PARTIAL"])
def test_emission_adds_up_and_never_stops_early(classification, tmp_path):
    """EMISSION through a dense slab (τ ≈ 18, past any termination depth) with early termination on: the pixel is
    c·∫σ dt = c·(7·σ(1) + 2·∫₀¹σ(v) dv) voxels, as nothing absorbs (the shader once stopped it at τ = 4.6)."""
    data, affine = analytic.slab_volume(shape=(10, 10, 16), axis=2, start=4, stop=12)
    colour = np.array([0.2, 0.5, 1.0])
    tf = TransferFunction("flat", [[0.0, *colour], [1.0, *colour]], [[0.0, 0.0], [1.0, 0.9]])
    index_to_scene = np.diag([0.01, 0.01, 0.01, 1.0]) @ affine
    voxel_size = reference.voxel_size_of(index_to_scene)
    values = np.linspace(0.0, 1.0, 100001)
    ramp = float(np.mean(tf.extinction(values, voxel_size)))
    exact = colour * voxel_size * (7.0 * float(tf.extinction(np.array([1.0]), voxel_size)[0]) + 2.0 * ramp)
    scene = _fresh((0.0, 0.0, 0.0))
    centre = index_to_scene[:3, :3] @ ((np.array(data.shape) - 1) / 2.0) + index_to_scene[:3, 3]
    camera = Camera.look_at(centre + [0.0, 0.0, 1.0], centre, type="ORTHO", ortho_scale=0.04, resolution_x=4,
                            resolution_y=4, clip_start=0.01, clip_end=10.0)  # fmt: skip
    blender_camera(scene, camera)
    osl_material.build_osl_box("slab", data, index_to_scene, voxel_size, tf, "EMISSION", str(tmp_path),
                               classification=classification, step_voxels=0.25, early_termination=0.99,
                               jitter=False)  # fmt: skip
    image = render_to_array(scene, tmp_path / "slab.exr")[..., :3]
    np.testing.assert_allclose(image.reshape(-1, 3), np.tile(exact, (16, 1)), rtol=1e-2)


@pytest.mark.parametrize(
    "value, opacity_points",
    [
        (0.5, [[0.0, 0.0], [0.499, 0.0], [0.5, 0.9], [0.501, 0.0], [1.0, 0.0]]),  # a spike between nodes
        (0.5, [[0.0, 0.0], [0.495, 0.0], [0.5, 0.9], [0.505, 0.0], [1.0, 0.0]]),  # a spike over two nodes
        (0.299, [[0.0, 0.0], [0.3, 0.0], [0.301, 0.8], [1.0, 0.8]]),  # just below an opacity edge
    ],
)
def test_preintegration_takes_colour_and_opacity_from_one_sampling(value, opacity_points, tmp_path):
    """A homogeneous cube 8 voxels deep, pre-integrated: C = c̃(v)·α, α = 1 − e^(−8·σ̃(v)·voxel) with c̃, σ̃ the
    transfer function as pre-integration samples it (core.preintegrate.sampled_tf), as in the kernel and the
    reference (tests/core/test_kernel.py); the shader once read σ from a 16× finer S table than the colours."""
    tf = TransferFunction("one-sampling", [[0.0, 1.0, 0.2, 0.1], [1.0, 0.1, 0.3, 1.0]], opacity_points)
    affine = np.eye(4)
    affine[:3, 3] = -3.5
    camera = Camera.look_at((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), type="ORTHO", ortho_scale=0.04, resolution_x=4,
                            resolution_y=4, clip_start=0.01, clip_end=10.0)  # fmt: skip
    setup = Scene("cube", np.full((8, 8, 8), value), affine, tf, camera, 0.5)
    image, expected = render_both(
        setup, "EMISSION_ABSORPTION", tmp_path, classification="PREINTEGRATED", step_voxels=0.5
    )
    nodes = preintegrate.sampled_tf(tf, setup.voxel_size, (value, value))
    alpha = -np.expm1(-8.0 * setup.voxel_size * float(nodes.extinction(value)))
    colour = nodes.color(value) * alpha
    np.testing.assert_allclose(expected.reshape(-1, 3), np.tile(colour, (16, 1)), atol=1e-5)
    np.testing.assert_allclose(image.reshape(-1, 3), np.tile(colour, (16, 1)), atol=1e-3)


@pytest.mark.parametrize("half", [False, True])
@pytest.mark.parametrize("mode", ["XRAY", "MINIP", "AVERAGE"])
def test_a_void_voxel_voids_every_sample_whose_stencil_holds_it(mode, half, tmp_path):
    """A NaN slice (k = 4) across a cube of 0.5, seen along z at one-voxel steps: the samples fall on slices
    (z = 7 … 0, float32-exact scene units), and the two whose trilinear stencil holds slice 4 (z = 3, with
    weight 0, and z = 4) are void, as in core.reference and the kernel: XRAY counts six samples, MINIP and
    AVERAGE see 0.5 only. Cycles 5.2+ loads NaN texels as 0, which once made the slice a value (MINIP 0.175), and
    the shader skipped slice k + 1 at fz = 0."""
    data = np.full((8, 8, 8), 0.5)
    data[:, :, 4] = np.nan
    affine = np.eye(4)
    affine[:3, 3] = -3.5
    camera = Camera.look_at((0.0, 0.0, 2.0), (0.0, 0.0, 0.0), type="ORTHO", ortho_scale=0.25, resolution_x=4,
                            resolution_y=4, clip_start=0.5, clip_end=8.0)  # fmt: skip
    setup = Scene("void-slice", data, affine, GREY, camera, 0.5, scene_units_per_mm=0.0625)
    image, expected = render_both(setup, mode, tmp_path, step_voxels=1.0, half=half)
    if mode == "XRAY":
        depth = 6.0 * setup.voxel_size * float(GREY.extinction(np.array([0.5]), setup.voxel_size)[0])
        want = np.full(expected.shape, np.exp(-depth))
    else:
        want = np.tile(GREY.color(np.array([0.5]))[0], expected.shape[:2] + (1,))
    np.testing.assert_allclose(expected, want, rtol=1e-9)
    np.testing.assert_allclose(image, want, rtol=2e-3 if half else 1e-3)


def test_half_float_atlas_stays_within_tolerance(tmp_path):
    image, expected = render_both(scene_named("mri"), "EMISSION_ABSORPTION", tmp_path, half=True)
    assert rmse(image, expected) <= TOLERANCE


def test_several_cutting_planes_and_an_outside_camera(tmp_path):
    setup = scene_named("gaussian")
    cut = Scene(
        "gaussian-cut",
        setup.data,
        setup.affine_mm,
        setup.tf,
        setup.camera,
        setup.iso_value,
        planes=[((0.0, 0.0, 0.01), (0.0, 0.0, -1.0)), ((0.02, 0.0, 0.0), (1.0, 0.0, 0.0), True)],
    )
    for mode in ("MIP", "EMISSION_ABSORPTION", "ISOSURFACE"):
        image, expected = render_both(cut, mode, tmp_path)
        assert rmse(image, expected) <= TOLERANCE, f"{mode}: RMSE {rmse(image, expected):.2e}"


# -- the Blender side ---------------------------------------------------------------------------------


def test_box_stands_in_for_the_volume_and_reports_its_settings(tmp_path):
    setup = scene_named("gaussian")
    scene = _fresh((0.0, 0.0, 0.0))
    parent = bpy.data.objects.new("holder", None)
    scene.collection.objects.link(parent)
    box, material = osl_material.build_osl_box(
        "blob", setup.data, setup.index_to_scene, setup.voxel_size, setup.tf, "MIP", str(tmp_path), parent=parent
    )
    assert box.name == "VO OSL box blob" and box.parent is parent and box.data.materials[0] is material
    # object space is index space: the mesh spans the cell box, grown by the margin
    index_corners = np.array([v.co for v in box.data.vertices])
    margin = osl_material.BOX_MARGIN_VOXELS
    np.testing.assert_allclose(index_corners.min(axis=0), np.full(3, -0.5 - margin), atol=1e-6)
    np.testing.assert_allclose(index_corners.max(axis=0), np.array(setup.data.shape) - 0.5 + margin, atol=1e-5)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(np.array(box.matrix_world), setup.index_to_scene, atol=1e-7)
    assert not box.visible_shadow and box.visible_camera
    osl_material.update_osl_planes("blob", [((0.0, 0.0, 0.01), (0.0, 0.0, -2.0))])
    script = material.node_tree.nodes["Script"]
    assert script.inputs["PlaneCount"].default_value == 1
    assert tuple(script.inputs["Plane0Normal"].default_value) == pytest.approx((0.0, 0.0, -1.0))
    report = osl_material.apply_osl_render_settings(scene)
    assert report["samples"] == 4 and report["shading_system"] == "OSL" and scene.cycles.device == "CPU"
    assert osl_material.osl_supported(scene)[0]
    scene.cycles.device = "GPU"
    supported, message = osl_material.osl_supported(scene)
    assert supported == (bpy.context.preferences.addons["cycles"].preferences.compute_device_type == "OPTIX")
    assert "CPU" in message
    with pytest.raises(osl_material.OSLBuildError, match="EMISSION"):
        osl_material.build_osl_box(
            "blob",
            setup.data,
            setup.index_to_scene,
            setup.voxel_size,
            setup.tf,
            "EMISSION",
            str(tmp_path),
            classification="PREINTEGRATED",
        )


def test_plane_empties_become_scene_planes():
    plane = bpy.data.objects.new("plane", None)
    plane.matrix_world = Matrix.Translation((0.1, 0.2, 0.3)) @ Matrix.Rotation(np.pi / 2, 4, "X")
    box = bpy.data.objects.new("crop", None)
    box.matrix_world = Matrix.Diagonal((2.0, 1.0, 1.0, 1.0))
    found = osl_material.scene_planes([(plane, "PLANE", False), (box, "BOX", False)])
    assert len(found) == 7
    point, normal = found[0]
    np.testing.assert_allclose(point, (0.1, 0.2, 0.3), atol=1e-7)
    np.testing.assert_allclose(normal, (0.0, -1.0, 0.0), atol=1e-7)  # local +Z turned by 90° about X
    inside = np.array([1.9, 0.0, 0.0])
    outside = np.array([2.1, 0.0, 0.0])
    assert all(np.dot(inside - p, n) >= 0 for p, n in found[1:])
    assert any(np.dot(outside - p, n) < 0 for p, n in found[1:])


def test_through_the_extension(clean_scene, tmp_path):
    """A Volume made by the extension gets the OSL box, hides itself from render, and renders like the reference."""
    scene = clean_scene
    assert bpy.ops.voxel_optics.add_sample_volume(kind="HEAD_PHANTOM", resolution=24, size_mm=200.0) == {"FINISHED"}
    obj = bpy.context.active_object
    index_to_scene = np.array(obj.matrix_world) @ np.array(json.loads(obj.data.voxel_optics.affine_json))
    tf = TransferFunction(
        "phantom", [[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.9, 0.7]], [[0.0, 0.0], [0.05, 0.0], [1.0, 0.5]]
    )
    material = osl_material.build_osl_material(
        obj, tf, "EMISSION_ABSORPTION", jitter=False, early_termination=None, cache_dir=str(tmp_path)
    )
    assert obj.hide_render and material.name == f"VO OSL {obj.name}"
    osl_material.apply_osl_render_settings(scene, samples=1, pixel_centres=True)
    camera = Camera.orbit((0.0, 0.0, 0.0), 0.45, 30.0, 20.0, resolution_x=32, resolution_y=32)
    blender_camera(scene, camera)
    world = bpy.data.worlds.new("black")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world
    image = render_to_array(scene, tmp_path / "extension.exr")[..., :3]
    data = vdb.read_vdb(bpy.path.abspath(obj.data.filepath)).data
    expected = reference.render(
        data,
        index_to_scene,
        tf,
        camera,
        "EMISSION_ABSORPTION",
        step_voxels=1.0,
        voxel_size=obj.data.voxel_optics.voxel_size,
    ).image
    assert np.ptp(expected) > 0.05
    assert rmse(image, expected) <= TOLERANCE
    osl_material.remove_osl(obj)
    assert not obj.hide_render and osl_material.box_name(obj.name) not in bpy.data.objects


def test_back_to_cycles_switches_osl_shading_off_again(clean_scene):
    """The OSL backend switches Cycles' OSL shading on; the native backend switches it off again when no OSL box is
    left (left on, Cycles' own volumes render through OSL, on the CPU only), but not where the user had it on."""
    assert bpy.ops.voxel_optics.add_sample_volume(resolution=8) == {"FINISHED"}
    clean_scene.cycles.shading_system = False
    assert bpy.ops.voxel_optics.set_mode(mode="EMISSION_ABSORPTION", engine="OSL") == {"FINISHED"}
    assert clean_scene.cycles.shading_system
    assert bpy.ops.voxel_optics.set_mode(engine="CYCLES") == {"FINISHED"}
    assert not clean_scene.cycles.shading_system
    clean_scene.cycles.shading_system = True  # the user's own choice stays
    assert bpy.ops.voxel_optics.set_mode(engine="OSL") == {"FINISHED"}
    assert bpy.ops.voxel_optics.set_mode(engine="CYCLES") == {"FINISHED"}
    assert clean_scene.cycles.shading_system


def _two_osl_samples(scene, mode, apart, behind=0.0):
    volumes = []
    for n in range(2):
        assert bpy.ops.voxel_optics.add_sample_volume(resolution=24, size_mm=200.0) == {"FINISHED"}
        obj = bpy.context.active_object
        obj.location.x, obj.location.y = n * apart, n * behind
        assert bpy.ops.voxel_optics.set_mode(mode=mode, engine="OSL", jitter=False) == {"FINISHED"}
        volumes.append(obj)
    osl_material.apply_osl_render_settings(scene, samples=1, pixel_centres=True)
    camera = Camera.look_at((apart / 2, -1.0, 0.0), (apart / 2, 0.0, 0.0), type="ORTHO", ortho_scale=0.5,
                            resolution_x=48, resolution_y=24)  # fmt: skip
    blender_camera(scene, camera)
    return volumes


def _osl_alone(scene, volumes, keep, path):
    boxes = [bpy.data.objects[osl_material.box_name(obj.name)] for obj in volumes]
    for obj, box in zip(volumes, boxes):
        box.hide_render = obj is not keep
    try:
        return render_to_array(scene, path)[..., :3]
    finally:
        for box in boxes:
            box.hide_render = False


def test_the_osl_ray_marcher_draws_every_volume(clean_scene, tmp_path):
    """Two volumes side by side on OSL: each box's shader marches its own volume, and the image of both is each
    one's alone where it lies."""
    volumes = _two_osl_samples(clean_scene, "EMISSION_ABSORPTION", apart=0.25)
    both = render_to_array(clean_scene, tmp_path / "both.exr")[..., :3]
    first, second = (_osl_alone(clean_scene, volumes, obj, tmp_path / f"{obj.name}.exr") for obj in volumes)
    assert first.max() > 0.05 and second.max() > 0.05 and np.abs(first - second).max() > 0.05
    background = _osl_alone(clean_scene, volumes, None, tmp_path / "none.exr")
    np.testing.assert_allclose(both, first + second - background, atol=2e-3)


def test_osl_volumes_one_behind_the_other_multiply_their_transmittance(clean_scene, tmp_path):
    """X-ray through two volumes one behind the other: Cycles passes the ray through one box's transparency, then
    the other's: the transmittance is the product of each one's alone (their optical depths add)."""
    volumes = _two_osl_samples(clean_scene, "XRAY", apart=0.0, behind=0.25)
    both = render_to_array(clean_scene, tmp_path / "both.exr")[..., :3]
    first, second = (_osl_alone(clean_scene, volumes, obj, tmp_path / f"{obj.name}.exr") for obj in volumes)
    assert first.min() < 0.9 and second.min() < 0.9
    np.testing.assert_allclose(both, first * second, atol=2e-3)


@pytest.mark.parametrize("mode", ["XRAY", "EMISSION", "EMISSION_ABSORPTION", "SHADED"])
@pytest.mark.parametrize("volume", ["sphere", "ramp"])
def test_a_2d_transfer_function_matches_the_reference(volume, mode, tmp_path):
    """σ over value × gradient magnitude (core.transfer2d: Levoy's contours at two iso values), the shader's
    thickness table against the reference's bilinear thickness; a 1D TF of its envelope gives another image."""
    from voxel_optics.core.transfer2d import levoy_iso_contours

    base = scene_named(volume)
    tf = levoy_iso_contours(GREY, [0.3, 0.6], [0.7, 0.5], thickness=1.5, value_range=(0.0, 1.0), gradient_max=0.2)
    setup = Scene(base.name + "-2d", base.data, base.affine_mm, tf, base.camera, 0.5, planes=base.planes)
    image, expected = render_both(setup, mode, tmp_path)
    assert np.ptp(expected) > 0.05, "a blank reference image tests nothing"
    assert rmse(image, expected) <= TOLERANCE, f"{volume} {mode} 2D: RMSE {rmse(image, expected):.2e}"
    flat = Scene(
        base.name + "-envelope", base.data, base.affine_mm, tf.envelope(), base.camera, 0.5, planes=base.planes
    )
    assert rmse(render_both(flat, mode, tmp_path)[1], expected) > 10 * TOLERANCE
