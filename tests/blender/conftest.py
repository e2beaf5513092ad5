"""Fixtures of the real-Blender tests: the extension installed by Blender itself, and a clean scene."""

import os

import pytest

from bench.context import restore_scene_settings, scene_settings_snapshot
from blender_env import blender_session, bpy, built_zip  # noqa: F401

_FACTORY_SETTINGS = {}
"""The scene's settings just after the extension was installed (bench.context.scene_settings_snapshot)."""


@pytest.fixture(scope="session")
def extension():
    """The installed, enabled extension's module name (installed once per test session)."""
    previous = os.environ.get("VOXEL_OPTICS_COMPILE_AHEAD")
    os.environ["VOXEL_OPTICS_COMPILE_AHEAD"] = "1"  # this session compiles ahead, as a user's Blender does
    try:
        module = blender_session.install(built_zip())
    finally:
        os.environ["VOXEL_OPTICS_COMPILE_AHEAD"] = previous if previous is not None else "0"
    _FACTORY_SETTINGS.update(scene_settings_snapshot(bpy.context.scene))
    yield module


@pytest.fixture
def clean_scene(extension, tmp_path):
    """An empty scene (factory settings would drop the add-on, so objects and data are removed by hand), its
    settings (render, Cycles, EEVEE, colour management, the extension's) back at what the session started with, as
    bench's clean scene does: a test sees the scene it would see run alone (a render spec sets samples, the camera
    orbit, the view transform, file format, the world…)."""
    for collection in (
        bpy.data.objects,
        bpy.data.volumes,
        bpy.data.materials,
        bpy.data.cameras,
        bpy.data.node_groups,
        bpy.data.images,
        bpy.data.lights,
        bpy.data.worlds,
    ):
        for item in list(collection):
            if not (collection is bpy.data.images and item.name == "Render Result"):
                collection.remove(item)
    addon = bpy.context.preferences.addons[extension]
    addon.preferences.cache_dir = str(tmp_path / "cache")
    scene = bpy.context.scene
    restore_scene_settings(scene, _FACTORY_SETTINGS)
    scene.camera = None
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.engine = "CYCLES"
    scene.cycles.pixel_filter_type, scene.cycles.filter_width = "BLACKMAN_HARRIS", 1.5  # Cycles' own (a test's
    # narrow box for rays through pixel centres, nodes.osl_material.apply_osl_render_settings, stays otherwise)
    yield scene
