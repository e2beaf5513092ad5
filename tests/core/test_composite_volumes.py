"""core.composite's compositing of several volumes in one view (the engine's scenes of several volumes)."""

import numpy as np
import pytest

from voxel_optics.core import composite


def _layer(rgb, alpha, depth):
    return (np.full((1, 2, 3), rgb, float), np.full((1, 2), alpha, float), np.array([depth], float))


def test_over_composites_front_to_back_in_the_order_each_ray_enters():
    """Pixel 0 meets red first, pixel 1 green first: each pixel's nearer layer is in front."""
    red = _layer((0.5, 0.0, 0.0), 0.5, (1.0, 3.0))
    green = _layer((0.0, 0.4, 0.0), 0.8, (2.0, 0.5))
    rgb, alpha, rule = composite.composite_layers([red, green], "EMISSION_ABSORPTION", (0.0, 0.0, 1.0))
    assert rule == "over"
    np.testing.assert_allclose(rgb[0, 0], (0.5, 0.5 * 0.4, 0.5 * 0.2 * 1.0))  # red, then green, then the blue back
    np.testing.assert_allclose(rgb[0, 1], (0.2 * 0.5, 0.4, 0.2 * 0.5 * 1.0))
    np.testing.assert_allclose(alpha, 1.0 - 0.5 * 0.2)


def test_transmittances_multiply_emissions_add_and_projections_pick_a_hit():
    a, b = _layer((0.5, 0.5, 0.5), 0.5, (1.0, 1.0)), _layer((0.2, 0.2, 0.2), 0.8, (2.0, 2.0))
    rgb, _, rule = composite.composite_layers([a, b], "XRAY", (1.0, 1.0, 1.0))
    assert rule == "product" and rgb[0, 0, 0] == pytest.approx(0.1)
    rgb, _, rule = composite.composite_layers([a, b], "EMISSION", (0.1, 0.1, 0.1))
    assert rule == "sum" and rgb[0, 0, 0] == pytest.approx(0.8)
    miss = _layer((0.0, 0.0, 0.0), 0.0, (np.inf, np.inf))
    rgb, alpha, rule = composite.composite_layers([b, a, miss], "MIP", (0.0, 0.0, 0.3))
    assert rule == "brightest" and rgb[0, 0, 0] == pytest.approx(0.5) and alpha[0, 0] == 1.0
    rgb, alpha, _ = composite.composite_layers([miss, miss], "MIP", (0.0, 0.0, 0.3))
    np.testing.assert_allclose(rgb[0, 0], (0.0, 0.0, 0.3))
    np.testing.assert_allclose(alpha, 0.0)
    rgb, _, rule = composite.composite_layers([a, b, miss], "MINIP", (0.0, 0.0, 0.0))
    assert rule == "darkest" and rgb[0, 0, 0] == pytest.approx(0.2)
    rgb, _, rule = composite.composite_layers([a, b, miss], "AVERAGE", (0.0, 0.0, 0.0))
    assert rule == "mean" and rgb[0, 0, 0] == pytest.approx(0.35)


def test_entry_depths_of_a_box():
    """A 4-voxel cube of 1-unit voxels centred on the origin's cells: rays along -z from z = 10 enter at 10 − 3.5 =
    6.5 (the cell box reaches index 3.5), a ray that starts inside at 0, a ray beside it never."""
    origins = np.array([[[1.0, 1.0, 10.0], [1.0, 1.0, 1.0], [9.0, 1.0, 10.0]]])
    directions = np.broadcast_to(np.array([0.0, 0.0, -1.0]), origins.shape).copy()
    depths = composite.entry_depths(origins, directions, np.eye(4), (4, 4, 4))
    np.testing.assert_allclose(depths, [[6.5, 0.0, np.inf]])
