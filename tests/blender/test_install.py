"""The built zip installs, registers and uninstalls cleanly through Blender's extension machinery, twice."""
import os
import subprocess
import sys
import textwrap

from blender_env import ROOT, built_zip

SCRIPT = textwrap.dedent("""
    import os, sys, tempfile
    sys.path.insert(0, {tools!r})
    import blender_session as s
    bpy = s.start(tempfile.mkdtemp(prefix="vo-install-"))
    OPERATORS = ("import_volume", "add_sample_volume", "set_mode", "add_cutting_plane", "frame_camera")
    PANELS = ("VIEW3D_PT_voxel_optics", "DATA_PT_voxel_optics")
    def menu_entries():
        funcs = bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
        return sum(getattr(f, "__module__", "").startswith(s.MODULE) for f in funcs)
    for attempt in range(2):
        module = s.install({zip!r})
        package_dir = os.path.dirname(sys.modules[module].__file__)
        assert os.path.isfile(os.path.join(package_dir, "blender_manifest.toml"))
        assert module in bpy.context.preferences.addons, module
        for op in OPERATORS:
            assert getattr(bpy.ops.voxel_optics, op).get_rna_type() is not None, op
        for panel in PANELS:
            assert hasattr(bpy.types, panel), panel
        assert hasattr(bpy.types.Volume, "voxel_optics")
        bpy.context.scene.render.engine = "VOXEL_OPTICS"  # the render engine is registered
        bpy.context.scene.render.engine = "CYCLES"
        assert menu_entries() == 1
        s.uninstall()
        assert module not in bpy.context.preferences.addons
        for panel in PANELS:
            assert not hasattr(bpy.types, panel), panel
        assert not hasattr(bpy.types.Volume, "voxel_optics")
        assert menu_entries() == 0
        try:
            bpy.context.scene.render.engine = "VOXEL_OPTICS"
        except TypeError:
            pass
        else:
            raise AssertionError("the render engine stayed registered")
        assert not os.path.exists(package_dir), "the package folder stayed on disk"
    print("INSTALL-CYCLES-OK")
""")


def test_install_register_uninstall_twice():
    script = SCRIPT.format(tools=os.path.join(ROOT, "tools"), zip=built_zip())
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and "INSTALL-CYCLES-OK" in result.stdout, result.stdout + result.stderr
