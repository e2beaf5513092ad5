"""The built zip installs, enables, disables, re-enables and uninstalls cleanly through Blender's extension machinery,
ten times in one session: what it registers is there while enabled and gone after, and it leaves no file behind; and it
installs and updates from the static repository `make repo` builds."""

import os
import subprocess
import sys
import textwrap

import build

from blender_env import ROOT, built_zip

CYCLES_SCRIPT = textwrap.dedent("""
    import os, sys, tempfile
    sys.path.insert(0, {tools!r})
    import blender_session as s
    user = tempfile.mkdtemp(prefix="vo-cycles-")
    bpy = s.start(user)
    OPERATORS = ("import_volume", "add_sample_volume", "set_mode", "add_cutting_plane", "frame_camera")
    PANELS = ("VIEW3D_PT_voxel_optics", "DATA_PT_voxel_optics")

    def menu_entries():
        funcs = bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
        return sum(getattr(f, "__module__", "").startswith(s.MODULE) for f in funcs)

    def ours():
        \"\"\"Everything of the extension Blender still holds: classes, properties, handlers, the CLI command.\"\"\"
        found = []
        for name in dir(bpy.types):
            cls = getattr(bpy.types, name, None)
            if getattr(cls, "__module__", "").startswith(s.MODULE):
                found.append("class " + name)
        for owner in (bpy.types.Volume, bpy.types.Object, bpy.types.Scene, bpy.types.WindowManager):
            found += [owner.__name__ + "." + p for p in ("voxel_optics", "voxel_optics_plane", "voxel_optics_classify")
                      if hasattr(owner, p)]
        for name in dir(bpy.app.handlers):
            handlers = getattr(bpy.app.handlers, name)
            if isinstance(handlers, list):
                found += ["handler " + name for h in handlers if getattr(h, "__module__", "").startswith(s.MODULE)]
        return found

    def files(top):
        out = set()
        for folder, dirs, names in os.walk(top):
            out |= {{os.path.join(folder, n) for n in names}}
        return out

    watched = [tempfile.gettempdir(), os.environ["HOME"], {root!r}]  # this process's own TMPDIR and HOME
    before = {{top: files(top) for top in watched}}
    for cycle in range(10):
        module = s.install({zip!r})  # installs and enables
        package_dir = os.path.dirname(sys.modules[module].__file__)
        assert os.path.isfile(os.path.join(package_dir, "blender_manifest.toml"))
        assert ours(), "nothing registered after install"
        for op in OPERATORS:
            assert getattr(bpy.ops.voxel_optics, op).get_rna_type() is not None, op
        assert all(hasattr(bpy.types, panel) for panel in PANELS) and menu_entries() == 1
        bpy.ops.preferences.addon_disable(module=module)
        left = ours()
        assert not left, ("after disable", cycle, left)
        bpy.ops.preferences.addon_enable(module=module)
        assert module in bpy.context.preferences.addons and hasattr(bpy.types.Volume, "voxel_optics")
        bpy.context.scene.render.engine = "VOXEL_OPTICS"
        bpy.context.scene.render.engine = "CYCLES"
        s.uninstall()
        left = ours()
        assert not left, ("after uninstall", cycle, left)
        assert module not in bpy.context.preferences.addons and menu_entries() == 0
        assert not any(hasattr(bpy.types, panel) for panel in PANELS)
        assert not os.path.exists(package_dir), "the package folder stayed on disk"
        try:
            bpy.context.scene.render.engine = "VOXEL_OPTICS"
        except TypeError:
            pass
        else:
            raise AssertionError("the render engine stayed registered")
    for top in watched:
        new = sorted(p for p in files(top) - before[top]
                     if not p.startswith(user) and "__pycache__" not in p and not p.endswith(".pyc"))
        assert not new, ("files left outside Blender's folders", new[:20])
    print("TEN-CYCLES-OK")
""")


def test_enable_disable_reenable_uninstall_ten_times_leaves_nothing(tmp_path):
    script = CYCLES_SCRIPT.format(tools=os.path.join(ROOT, "tools"), zip=built_zip(), root=ROOT)
    (tmp_path / "tmp").mkdir()
    (tmp_path / "home").mkdir()
    env = dict(os.environ, TMPDIR=str(tmp_path / "tmp"), HOME=str(tmp_path / "home"))
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=900, env=env)
    assert result.returncode == 0 and "TEN-CYCLES-OK" in result.stdout, result.stdout[-3000:] + result.stderr[-3000:]


REPOSITORY_SCRIPT = textwrap.dedent("""
    import os, sys, tomllib, zipfile
    sys.path.insert(0, {tools!r})
    import blender_session as s
    import build
    bpy = s.start({user!r})
    prefs = bpy.context.preferences
    prefs.system.use_online_access = True  # (a bpy module starts offline; a user allows it once in Preferences)

    def bumped(zip_path, version, folder):
        \"\"\"A copy of the built zip whose manifest says ``version``: the next release, as far as Blender knows.\"\"\"
        target = os.path.join(folder, os.path.basename(zip_path).replace(build.manifest()["version"], version))
        with zipfile.ZipFile(zip_path) as source, zipfile.ZipFile(target, "w") as out:
            for info in source.infolist():
                data = source.read(info)
                if info.filename.endswith("blender_manifest.toml"):
                    text = data.decode()
                    old = tomllib.loads(text)["version"]
                    data = text.replace(f'version = "{{old}}"', f'version = "{{version}}"', 1).encode()
                out.writestr(info, data)
        return target

    def installed_version(index):
        path = os.path.join(prefs.extensions.repos[index].directory, s.EXTENSION_ID, "blender_manifest.toml")
        with open(path, "rb") as handle:
            return tomllib.load(handle)["version"]

    folder = build.repo({repo!r}, [{zip!r}])
    assert bpy.ops.preferences.extension_repo_add(
        name="Voxel Optics", remote_url="file://" + folder, type="REMOTE"
    ) == {{"FINISHED"}}
    index = next(i for i, r in enumerate(prefs.extensions.repos) if r.remote_url == "file://" + folder)
    module = "bl_ext." + prefs.extensions.repos[index].module + "." + s.EXTENSION_ID
    assert bpy.ops.extensions.repo_sync(repo_index=index) == {{"FINISHED"}}
    assert bpy.ops.extensions.package_install(repo_index=index, pkg_id=s.EXTENSION_ID, enable_on_install=True) == {{
        "FINISHED"
    }}
    first = installed_version(index)
    assert module in prefs.addons and hasattr(bpy.ops.voxel_optics, "import_volume"), list(prefs.addons.keys())
    major, minor, patch = (int(n) for n in build.manifest()["version"].split("."))
    newer = bumped({zip!r}, f"{{major}}.{{minor}}.{{patch + 1}}", {scratch!r})
    build.repo(folder, [newer])
    assert bpy.ops.extensions.repo_sync(repo_index=index) == {{"FINISHED"}}
    assert bpy.ops.extensions.package_upgrade_all() == {{"FINISHED"}}
    print("VERSIONS", first, installed_version(index), module in prefs.addons)
""")


def test_installs_and_updates_from_the_repository_make_repo_builds(tmp_path):
    """`make repo` (tools/build.py repo) over the built zip, added to Blender as a remote repository by its file://
    URL: the extension installs from it and enables; a newer version placed in it arrives as an update."""
    (tmp_path / "scratch").mkdir()
    script = REPOSITORY_SCRIPT.format(
        tools=os.path.join(ROOT, "tools"),
        user=str(tmp_path / "user"),
        repo=str(tmp_path / "repo"),
        zip=built_zip(),
        scratch=str(tmp_path / "scratch"),
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=900)
    output = result.stdout[-3000:] + result.stderr[-3000:]
    assert result.returncode == 0, output
    version = [line for line in result.stdout.splitlines() if line.startswith("VERSIONS")]
    current = build.manifest()["version"]
    major, minor, patch = (int(n) for n in current.split("."))
    assert version and version[-1].split()[1:] == [current, f"{major}.{minor}.{patch + 1}", "True"], output
