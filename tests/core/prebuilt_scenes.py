"""Small scenes rendered by two copies of the kernel in tests/core/test_prebuilt.py (modules passed in, so that
the installed copy's own core.transfer and core.camera are used with its kernel)."""

import numpy as np

MODES = ("MIP", "EMISSION_ABSORPTION", "SHADED", "XRAY")


def render_all(kernel, transfer, camera):
    """{name: image} for each storage type (int16: whole numbers; float32) × MODES, 24 × 20 pixels."""
    x, y, z = np.meshgrid(*(np.linspace(-1.0, 1.0, n) for n in (20, 18, 16)), indexing="ij")
    blob = np.exp(-4.0 * (x**2 + (y - 0.2) ** 2 + z**2)) + 0.5 * np.exp(-9.0 * ((x - 0.4) ** 2 + y**2 + z**2))
    volumes = {"int16": np.round(blob * 1000.0), "float32": blob.astype(np.float32) * 0.9}
    images = {}
    for storage, data in volumes.items():
        top = float(data.max())
        tf = transfer.TransferFunction(
            "test",
            [[0.0, 0.1, 0.2, 0.9], [0.5 * top, 1.0, 0.6, 0.2], [top, 1.0, 1.0, 1.0]],
            [[0.0, 0.0], [0.2 * top, 0.0], [top, 0.8]],
        )
        scene = kernel.prepare(data, np.diag([0.1, 0.1, 0.1, 1.0]), tf)
        assert scene.data.dtype.name == storage
        view = camera.Camera.look_at((3.0, -2.0, 1.5), (1.0, 0.9, 0.8), resolution_x=24, resolution_y=20)
        for mode in MODES:
            images[f"{storage}-{mode}"] = kernel.render(scene, view, mode)[0]
    return images
