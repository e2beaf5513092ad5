"""Tests of core.atlas: atlas layout, the shader's lookups emulated in numpy against core.march, and the tables."""

import numpy as np
import pytest

from voxel_optics.core import atlas, march, preintegrate, transfer
from voxel_optics.core.transfer import TransferFunction


def bilinear_texture(image, s, t):
    """OpenImageIO's "linear" lookup with zero derivatives and clamp wrap: texel centres at (i + 0.5)/size."""
    height, width = image.shape[:2]
    x = np.clip(s * width - 0.5, 0.0, width - 1.0)
    y = np.clip(t * height - 0.5, 0.0, height - 1.0)
    x0 = np.minimum(np.floor(x).astype(int), width - 2)
    y0 = np.minimum(np.floor(y).astype(int), height - 2)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    top = image[y0, x0] + fx * (image[y0, x0 + 1] - image[y0, x0])
    bottom = image[y0 + 1, x0] + fx * (image[y0 + 1, x0 + 1] - image[y0 + 1, x0])
    return top + fy * (bottom - top)


def shader_grid_value(image, info, points):
    """The shader's grid_value: clamp, two bilinear slice reads, a lerp in z (float64 here)."""
    n = np.array([info.nx, info.ny, info.nz])
    p = np.clip(points, 0.0, n - 1.0)
    k = np.minimum(np.floor(p[:, 2]).astype(int), max(info.nz - 2, 0))
    fz = (p[:, 2] - k)[:, None]

    def slice_value(slice_index):
        tx, ty = slice_index % info.tiles_x, slice_index // info.tiles_x
        col = tx * info.tile_width + info.border + p[:, 0] + 0.5
        row = ty * info.tile_height + info.border + p[:, 1] + 0.5
        return bilinear_texture(image, col / info.width, row / info.height)

    v = slice_value(k)
    v = v + fz * (slice_value(np.minimum(k + 1, info.nz - 1)) - v)
    return info.value_offset + info.value_scale * v


@pytest.fixture
def grid():
    rng = np.random.default_rng(3)
    return rng.random((7, 5, 6))


def test_tiles_cover_every_slice_and_stay_nearly_square():
    for shape in [(7, 5, 6), (64, 64, 64), (181, 217, 181), (4, 4, 1), (3, 50, 200)]:
        tiles_x, tiles_y = atlas.atlas_tiles(*shape)
        assert tiles_x * tiles_y >= shape[2] > (tiles_y - 1) * tiles_x
        width, height = tiles_x * (shape[0] + 2), tiles_y * (shape[1] + 2)
        assert max(width, height) <= 2 * max(shape[0] + 2, shape[1] + 2) * np.sqrt(shape[2])


def test_voxels_sit_at_their_texels_with_clamped_borders(grid):
    pixels, (tiles_x, tiles_y) = atlas.atlas_pixels(grid)
    nx, ny, nz = grid.shape
    assert pixels.shape == (tiles_y * (ny + 2), tiles_x * (nx + 2), 1)
    for i, j, k in [(0, 0, 0), (6, 4, 5), (3, 2, 4), (6, 0, 1)]:
        tx, ty = k % tiles_x, k // tiles_x
        assert pixels[ty * (ny + 2) + 1 + j, tx * (nx + 2) + 1 + i, 0] == np.float32(grid[i, j, k])
    # the border repeats the slice's own edge voxels
    tx, ty = 2 % tiles_x, 2 // tiles_x
    tile = pixels[ty * (ny + 2) : (ty + 1) * (ny + 2), tx * (nx + 2) : (tx + 1) * (nx + 2), 0]
    np.testing.assert_array_equal(tile[0, 1:-1], grid[:, 0, 2].astype(np.float32))
    np.testing.assert_array_equal(tile[1:-1, -1], grid[-1, :, 2].astype(np.float32))
    assert tile[0, 0] == np.float32(grid[0, 0, 2])
    spare = tiles_x * tiles_y - nz
    if spare:
        assert not pixels[-(ny + 2) :, -(nx + 2) :].any()


def test_shader_lookup_is_core_trilinear_everywhere_in_the_cell_box(grid, tmp_path):
    info = atlas.write_atlas(grid, tmp_path / "values.exr")
    image = atlas.read_exr(info.path).astype(np.float64)
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.5, 1.0, (2000, 3)) * (np.array(grid.shape) + 0.0) - 0.25
    points = np.concatenate([points, [[-0.5, -0.5, -0.5], [6.5, 4.5, 5.5], [0, 0, 0], [6, 4, 5], [3, 2, 4.999]]])
    expected = march.trilinear(grid.astype(np.float32), points)
    np.testing.assert_allclose(shader_grid_value(image, info, points)[:, 0], expected, atol=1e-6)


def test_gradient_by_differences_of_the_trilinear_field_equals_core_gradient(grid):
    """The shader differentiates the trilinear field one voxel apart at the clamped point: core's gradient."""
    field = march.GridField(grid)
    rng = np.random.default_rng(5)
    points = rng.uniform(-0.5, 1.0, (500, 3)) * np.array(grid.shape) - 0.25
    clamped = np.clip(points, 0.0, np.array(grid.shape) - 1.0)
    shader = np.stack([0.5 * (field.sample(clamped + e) - field.sample(clamped - e)) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(shader, field.gradient(points), atol=1e-12)


def test_float_atlas_round_trips_exactly_and_half_within_its_precision(grid, tmp_path):
    info = atlas.write_atlas(grid, tmp_path / "f.exr")
    assert (info.value_offset, info.value_scale, info.pixel_type) == (0.0, 1.0, "float")
    np.testing.assert_array_equal(atlas.read_exr(info.path), atlas.atlas_pixels(grid)[0])
    data = 1000.0 + 3000.0 * grid
    half = atlas.write_atlas(data, tmp_path / "h.exr", half=True)
    assert half.pixel_type == "half"
    assert half.value_offset == pytest.approx(data.min()) and half.value_scale == pytest.approx(np.ptp(data))
    image = atlas.read_exr(half.path).astype(np.float64)
    got = shader_grid_value(image, half, np.argwhere(np.ones(grid.shape)).astype(float))[:, 0]
    np.testing.assert_allclose(got, data.ravel(), atol=np.ptp(data) * 2.0**-11)


@pytest.mark.parametrize("half", [False, True])
def test_void_voxels_are_stored_as_a_finite_mark(half, tmp_path):
    """NaN and ±inf voxels become VOID_TEXEL (Cycles 5.2+ loads non-finite texels as 0), below void_below as is
    any bilinear mix that gives them weight; finite values stay far above it."""
    data = np.ones((4, 4, 4))
    data[1, 2, 3], data[0, 0, 0], data[3, 3, 1] = np.nan, np.inf, -np.inf
    info = atlas.write_atlas(data, tmp_path / "n.exr", half=half)
    image = atlas.read_exr(info.path)
    kind = "half" if half else "float"
    assert np.isfinite(image).all() and info.void_below == atlas.VOID_BELOW[kind]
    void = image < info.void_below
    # 3 voids, the two on the x/y edges of their tile repeated into the border (clamp-to-edge): 1 + 4 + 4 texels
    assert void.sum() == 9 and np.all(image[void] == np.float32(atlas.VOID_TEXEL[kind]))
    assert np.all(0.5 * image[void] + 0.5 * 1.0 < info.void_below)
    assert np.all(np.abs(image[~void]) <= 1.0)


@pytest.fixture
def tf():
    return TransferFunction(
        "t",
        [[0.0, 0.0, 0.0, 0.0], [0.4, 1.0, 0.5, 0.0], [1.0, 0.2, 1.0, 1.0]],
        [[0.0, 0.0], [0.3, 0.0], [0.6, 0.8], [1.0, 0.5]],
    )


def test_lut_texel_centres_fall_on_the_tf_range_so_clamping_gives_its_ends(tf, tmp_path):
    info = atlas.write_lut(tf, tmp_path / "lut.exr", n=1024)
    image = atlas.read_exr(info.path).astype(np.float64)
    assert image.shape == (1, 1024, 4)
    np.testing.assert_allclose(image[0, 0], [0, 0, 0, 0], atol=1e-7)
    np.testing.assert_allclose(image[0, -1], [0.2, 1.0, 1.0, -np.log1p(-0.5)], atol=1e-7)  # thickness −ln(1 − α)
    values = np.linspace(-0.5, 1.5, 3001)
    got = bilinear_texture(image, (values - info.low) / (info.high - info.low), np.full_like(values, 0.5))
    np.testing.assert_allclose(got[:, :3], tf.color(values), atol=2e-3)
    np.testing.assert_allclose(got[:, 3], tf.extinction(values, 1.0) * tf.reference_length(1.0), atol=4e-3)
    outside = (values < 0) | (values > 1)
    np.testing.assert_allclose(got[outside, :3], tf.color(values[outside]), atol=1e-7)


def test_emptiness_table_is_conservative_and_finds_the_empty_range(tf, tmp_path):
    info = atlas.write_emptiness_table(tf, tmp_path / "empty.exr", bins=64)
    table = atlas.read_exr(info.path)[:, :, 0]
    rng = np.random.default_rng(6)
    low = rng.uniform(-0.5, 1.5, 5000)
    high = low + rng.exponential(0.1, 5000)
    scale = info.size / (info.high - info.low)
    i_low = np.clip(np.floor((low - info.low) * scale).astype(int), 0, info.size - 1)
    i_high = np.clip(np.floor((high - info.low) * scale).astype(int), 0, info.size - 1)
    said_empty = table[i_low, i_high] <= 0
    assert np.all(transfer.max_opacity_over(tf, low[said_empty], high[said_empty]) == 0)
    assert said_empty.sum() > 100  # values below 0.3 are transparent
    assert table[0, 0] == 0 and table[0, -1] == pytest.approx(0.8)


def _shader_mean_sigma(texels, info, front, back):
    """The OSL shader's preintegrated_mean_sigma in float32 (texture reads emulated as float32 lerps)."""
    f32 = np.float32
    n = info.size
    row = texels[1].astype(np.float32)

    def node(u):
        i = min(int(np.floor(u)), n - 2)
        return row[i] + f32(u - f32(i)) * (row[i + 1] - row[i])

    def coordinate(v):
        return f32(np.clip((f32(v) - f32(info.low)) / (f32(info.high) - f32(info.low)) * f32(n - 1), 0, n - 1))

    a, b = min(f32(front), f32(back)), max(f32(front), f32(back))
    h = (f32(info.high) - f32(info.low)) / f32(n - 1)
    ua, ub = coordinate(a), coordinate(b)
    ia, ib = min(int(np.floor(ua)), n - 2), min(int(np.floor(ub)), n - 2)
    sa, sb = node(ua)[0], node(ub)[0]
    if ia == ib:
        length = (ub - ua) * h
        total = length * f32(0.5) * (sa + sb)
    else:
        j = ia + 1
        node_j, node_b = row[j], row[ib]
        tail, head = (f32(j) - ua) * h, (ub - f32(ib)) * h
        length = tail + f32(ib - j) * h + head
        total = tail * f32(0.5) * (sa + node_j[0]) + ((node_b[1] - node_j[1]) + (node_b[2] - node_j[2]))
        total += head * f32(0.5) * (node_b[0] + sb)
    below, above = max(min(b, f32(info.low)) - a, f32(0)), max(b - max(a, f32(info.high)), f32(0))
    total += below * row[0, 0] + above * row[n - 1, 0]
    length += below + above
    return float(total / length) if length > 0 else float(sa)


def test_preintegration_nodes_keep_the_mean_extinction_precise_in_float32(tmp_path):
    """The shader's mean σ over a value interval, in float32, against core.preintegrate's float64 mean, on a CT
    range (16 HU between nodes) and an opaque TF (S large): spans from 0.002 HU to the whole range. Adding
    S_hi + S_lo before differencing (as before) gave a relative error of 1e-3 at a 0.1 HU span."""
    tf = TransferFunction("ct", [[-1024, 0.2, 0.1, 0.1], [3071, 1, 1, 0.9]], [[-1024, 0.0], [200, 0.6], [3071, 0.95]])
    voxel_size = 0.0005
    nodes = preintegrate.sampled_tf(tf, voxel_size, (-1024.0, 3071.0), n=256)
    info = atlas.write_preintegration_nodes(nodes, tmp_path / "nodes.exr")
    texels = atlas.read_exr(info.path)
    assert (info.low, info.high, info.size) == (-1024.0, 3071.0, 256) and texels.shape == (2, 256, 3)
    np.testing.assert_allclose(texels[0], nodes.colors, atol=1e-7)
    np.testing.assert_allclose(texels[1, :, 1].astype(np.float64) + texels[1, :, 2], nodes.sigma_integral, rtol=1e-12)
    for front in (1000.0, 2047.0 + 16.0 * 0.5, 2560.0):
        for span in (0.002, 0.1, 1.0, 40.0, 900.0):
            back = float(np.float32(front + span))
            expected = nodes.mean_extinction(np.float64(np.float32(front)), np.float64(back))
            assert _shader_mean_sigma(texels, info, front, back) == pytest.approx(float(expected), rel=2e-5)


def test_macrocell_atlas_holds_core_macrocells(grid, tmp_path):
    info, size = atlas.write_macrocell_atlas(grid, tmp_path / "m.exr", size=2)
    cells = march.Macrocells(grid, 2)
    image = atlas.read_exr(info.path)
    assert (info.nx, info.ny, info.nz, info.border, size) == (*cells.counts, 0, 2)
    low, high = np.reshape(cells.minimum, cells.counts), np.reshape(cells.maximum, cells.counts)
    for cx, cy, cz in np.ndindex(*cells.counts):
        tx, ty = cz % info.tiles_x, cz // info.tiles_x
        texel = image[ty * info.ny + cy, tx * info.nx + cx]
        assert texel[0] == np.float32(low[cx, cy, cz]) and texel[1] == np.float32(high[cx, cy, cz])


def test_preintegration_tables_round_trip(tf, tmp_path):
    full = atlas.write_full_table(preintegrate.sampled_tf(tf, 0.01, (0.1, 1.2), n=32), tmp_path / "full.exr", 0.005)
    assert (full.low, full.high, full.size) == (0.0, 1.2, 32)
    grid = np.linspace(0.0, 1.2, 32)
    expected = preintegrate.full_table(grid, tf.color(grid), tf.extinction(grid, 0.01), 0.005, 32)
    np.testing.assert_allclose(atlas.read_exr(full.path), expected, rtol=1e-6, atol=1e-7)
    psi = atlas.write_psi_table(tmp_path / "psi.exr", n=16)
    np.testing.assert_allclose(atlas.read_exr(psi.path)[:, :, 0], preintegrate.psi_table(16), atol=1e-7)


def _no_oiio():
    raise ImportError("OpenImageIO is not importable (test)")


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_without_openimageio_the_texels_go_to_a_tiff_unchanged(tmp_path, monkeypatch, channels):
    monkeypatch.setattr(atlas._deps, "oiio", _no_oiio)
    rng = np.random.default_rng(channels)
    pixels = rng.random((5, 7, channels), dtype=np.float32)
    pixels[..., -1] *= 0.1  # a small last channel: premultiplying by it (as alpha) would change the others
    path = atlas._write_exr(tmp_path / "t.exr", pixels)
    assert path.endswith(".tif") and not (tmp_path / "t.exr").exists()
    np.testing.assert_array_equal(atlas.read_exr(path), pixels)
    half = atlas._write_exr(tmp_path / "h.exr", pixels, half=True)
    np.testing.assert_array_equal(atlas.read_exr(half), pixels.astype(np.float16).astype(np.float32))


def test_without_openimageio_a_grid_atlas_reads_back_as_written(grid, tmp_path, monkeypatch):
    monkeypatch.setattr(atlas._deps, "oiio", _no_oiio)
    info = atlas.write_atlas(grid, tmp_path / "f.exr")
    assert info.path.endswith(".tif")
    np.testing.assert_array_equal(atlas.read_exr(info.path), atlas.atlas_pixels(grid)[0])
