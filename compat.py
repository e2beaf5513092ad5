"""Every difference between the Blender versions Voxel Optics supports (4.2 LTS – 5.3), on the Blender side.

One function per difference, each saying which versions take which path; nothing else in the extension asks
``bpy.app.version``. Measured on the bpy wheels 4.2.23, 4.5.18, 5.0.1, 5.1.2, 5.2.4, 5.3.1 and Debian 13's Blender 4.3.2
(``tests/matrix``, ``tests/binary``):

- EEVEE's engine id: BLENDER_EEVEE_NEXT in 4.2 – 4.5, BLENDER_EEVEE from 5.0.
- Cycles' ray-marching switch: none before 5.0 (always marches); ``volume_biased`` from 5.0.
- material/world node trees: need ``use_nodes`` before 5.0; always there from 5.0.
- ``bpy.utils.expose_bundled_modules``: missing in 4.2 and 4.3, present from 4.4.
- ``blf.bind_imbuf`` (text into an ImBuf): missing before 4.5.
- Cycles with OSL: every official build; not Debian 13's 4.3.2.
- Volume Scatter's phase functions: Henyey–Greenstein only in 4.2, all from 4.3.
- a Volume object's bound_box: grid bounds + padding before 5.0, half a voxel wider from 5.0.
- OSL texture(): t = 0 at the top row before 5.2, at the bottom row from 5.2.
- Cycles' shift of a volume object: none before 5.1, up to 0.001 object units from 5.1.
- where Cycles and EEVEE put a grid's voxels: half a voxel along +x, +y and +z from where the grid's transform
  puts their centres before 5.0 (the grids are written half a voxel back there); at them from 5.0.
- a file-path property that takes "//" (relative to the .blend): PATH_SUPPORTS_BLEND_RELATIVE from 4.5 (5.0+ warn
  on a "//" path without it); no such option in 4.2 (every path took "//").
- EEVEE with a Volume object: the whole frame opaque in 4.3 (seen on Mesa's software GL; renders go through a
  mesh stand-in there); right elsewhere.

The bpy wheels 4.2.23, 4.5.18, 5.0.1, 5.1.2, 5.2.4 and 5.3.1 were probed for each row (RNA properties, module
attributes); 4.4 from its release notes and API docs (docs/compatibility.md lists the sources).

The bpy-free differences (which OpenVDB module: ``openvdb`` from 4.4, ``pyopenvdb`` in 4.2/4.3 binaries, none
in the 4.2 bpy wheel, then core/vdbfile.py; OpenImageIO: bundled in the binaries and the 4.4+ wheels, Debian's
python3-openimageio for its Blender, none in the 4.2 wheel) live in ``core/_deps.py``; image files fall back
to Blender's own image API here.
"""

import os

import bpy
import numpy as np

from .core import _deps

VERSION = bpy.app.version


def eevee_engine_id():
    """EEVEE's ``scene.render.engine`` id: BLENDER_EEVEE_NEXT in 4.2 – 4.5 (EEVEE Next), BLENDER_EEVEE from 5.0."""
    return "BLENDER_EEVEE_NEXT" if (4, 2, 0) <= VERSION < (5, 0, 0) else "BLENDER_EEVEE"


def engine_name(engine_id):
    """Our name for a ``scene.render.engine`` id ('EEVEE' for either EEVEE id), else the id itself."""
    return "EEVEE" if engine_id in ("BLENDER_EEVEE", "BLENDER_EEVEE_NEXT") else engine_id


def set_render_engine(scene, name):
    """Set the scene's engine by our name (CYCLES, EEVEE, VOXEL_OPTICS) or a Blender id."""
    scene.render.engine = eevee_engine_id() if name in ("EEVEE", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT") else name


def set_cycles_ray_marching(cycles, biased=True):
    """Cycles' biased ray marching of volumes (the step rate is honoured). 5.0 made unbiased null scattering the
    default and added ``volume_biased`` to get ray marching back; 4.2 – 4.5 always ray-march (no switch):
    there ``biased=False`` cannot be had and is refused."""
    if hasattr(cycles, "volume_biased"):
        cycles.volume_biased = biased
    elif not biased:
        raise ValueError(f"Blender {bpy.app.version_string} has no unbiased volume rendering in Cycles (5.0+)")


def eevee_needs_mesh_proxy():
    """True where EEVEE mis-draws Volume objects, so that its renders go through a mesh stand-in
    (nodes/eevee_proxy.py): Blender 4.3.

    Seen with the bpy 4.3.0 wheel and Debian 13's 4.3.2, on Mesa's software OpenGL with EGL and under Xvfb:
    as soon as a Volume object's material reads a grid, the whole frame is opaque (transmittance 0
    everywhere, with the grid's density multiplied by 0 too, and for a Geometry Nodes Volume Cube on a Volume
    object); the same grids on a mesh object (Geometry Nodes' Object Info) draw right. 4.2 and 4.5 draw the
    same scenes on the same Mesa. Not checked on a GPU driver (the stand-in renders the same there).
    """
    return VERSION[:2] == (4, 3)


def eevee_volume_note():
    """What to tell a user of EEVEE where EEVEE mis-draws Volume objects (:func:`eevee_needs_mesh_proxy`), else
    None: renders are right (through the stand-in), the viewport's EEVEE preview may not be."""
    if eevee_needs_mesh_proxy():
        return (
            "Blender 4.3's EEVEE can draw volume objects as an opaque frame (seen on software OpenGL): renders "
            "go through a mesh stand-in; if the viewport preview is black, render or use Cycles there"
        )
    return None


def node_tree(idblock):
    """The node tree of a material or world, made node-based first where Blender needs ``use_nodes`` (before
    5.0; from 5.0 every material and world has a tree and the property is deprecated)."""
    if VERSION < (5, 0, 0) and not idblock.use_nodes:
        idblock.use_nodes = True
    return idblock.node_tree


def cycles_has_osl():
    """True where this Blender's Cycles can compile OSL shaders. Official builds of every version can; a
    distribution may build Cycles without OSL (Debian 13's 4.3.2: ``bpy.app.build_options.cycles_osl`` is False
    and ``_cycles.osl_compile`` is missing), and then the OSL ray-marcher is refused with a message."""
    options = getattr(bpy.app, "build_options", None)
    if options is not None and hasattr(options, "cycles_osl"):
        return bool(options.cycles_osl)
    try:
        import _cycles
    except ImportError:
        return False
    return hasattr(_cycles, "osl_compile")


def set_scatter_phase(node, phase):
    """Set a Volume Scatter node's phase function. 4.3 added the choice (Fournier–Forand, Draine, Rayleigh, Mie);
    4.2's node is Henyey–Greenstein only (no ``phase`` property), so another phase there is refused."""
    if hasattr(node, "phase"):
        node.phase = phase
    elif phase != "HENYEY_GREENSTEIN":
        raise ValueError(
            f"Blender {bpy.app.version_string} scatters with Henyey–Greenstein only; the {phase} phase "
            "function needs Blender 4.3 or newer"
        )


def volume_world_corners(obj):
    """(8, 3) world corners of a Voxel Optics volume's voxel-cell box (index −0.5 … n − 0.5).

    Blender's own ``bound_box`` of a Volume object is not that box and changed between versions (the MRI head
    at 2 mm: 0.190 m wide in 4.5, 0.192 m in 5.2, for a 0.180 m cell box), so framing, EEVEE's depth range and
    new cutting planes use this box; objects made before ``grid_shape`` was stored fall back to ``bound_box``."""
    import json

    settings = obj.data.voxel_optics
    shape = np.array(settings.grid_shape, dtype=np.float64)
    if settings.affine_json and shape.min() > 0:
        index = np.array(
            [
                [x, y, z, 1.0]
                for x in (-0.5, shape[0] - 0.5)
                for y in (-0.5, shape[1] - 0.5)
                for z in (-0.5, shape[2] - 0.5)
            ]
        )
        index_to_world = np.array(obj.matrix_world, dtype=np.float64) @ np.array(json.loads(settings.affine_json))
        return (index @ index_to_world.T)[:, :3]
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    corners = np.array([list(c) + [1.0] for c in obj.bound_box], dtype=np.float64)
    return (corners @ matrix.T)[:, :3]


def osl_texture_rows_up():
    """True where OSL's texture() puts t = 0 at an image's bottom row: Cycles reads OSL textures through
    its own image manager in 5.2+ (which also ignores "interp" and "wrap"; the shader's lookups do not depend
    on them); up to 5.1 OpenImageIO's texture system reads them with t = 0 at the top (probed on 5.1.2, 5.2.4)."""
    return VERSION >= (5, 2, 0)


def cycles_volume_offset(obj):
    """The world-space translation Cycles adds to a volume object when it renders it (a mathutils Vector).

    Cycles 5.1+ translates every volume object by ``transform_direction(tfm, h * 0.001)``: h in [0, 1] from a
    hash of the object's name, in object units, so up to 1 mm (one voxel of a 1 mm scan) for our objects,
    "to avoid overlapping faces with other volumes or meshes" (Cycles ``Object::set_tfm`` /
    ``adjust_volume_tfm``; blender/cycles commits 7cf8340, Fix #151621, in 5.1: one h for all three axes;
    95d76f7 in 5.2: one h per axis). 5.0 offset only the bounding mesh's vertices, not the grid. No setting
    turns it off. Measured with blobs at known voxels, object "v": 5.1.2 +0.82 voxel on x, y and z (here
    0.842), 5.2.4 and 5.3.1 (+0.76, +0.50, +0.13) (here 0.762, 0.510, 0.146); 5.0.1 with the object moved by
    this offset renders the 5.1.2 image within noise. EEVEE does not shift. Names hash as Cycles does on x86
    (non-ASCII bytes sign-extended)."""
    from mathutils import Vector

    if VERSION < (5, 1, 0):
        return Vector((0.0, 0.0, 0.0))
    name_hash = 0
    for byte in obj.name.encode("utf-8"):
        name_hash = (name_hash * 37 + (byte - 256 if byte > 127 else byte)) & 0xFFFFFFFF  # Cycles' hash_string
    if VERSION < (5, 2, 0):
        h = (_lookup3(name_hash),) * 3
    else:
        h = tuple(_lookup3(name_hash, axis) for axis in range(3))
    return obj.matrix_world.to_3x3() @ Vector([value / 0xFFFFFFFF * 0.001 for value in h])


def path_options():
    """The options of a file-path property that may hold a path relative to the .blend ("//render.png"):
    {'PATH_SUPPORTS_BLEND_RELATIVE'} from 4.5 (without it 5.0+ warn "does not support blend relative '//'
    prefix" when such a path is set), none in 4.2, which has no such option and takes "//" everywhere."""
    return {"PATH_SUPPORTS_BLEND_RELATIVE"} if VERSION >= (4, 5, 0) else set()


def grid_render_shift_voxels():
    """(x, y, z) voxels by which Cycles and EEVEE render a grid's voxels away from the centres its transform gives
    them: (0.5, 0.5, 0.5) before 5.0, none from 5.0. Measured with a two-channel stack of Gaussian blobs against
    core.reference_channels (tests/blender/test_channels_blender.py): the bpy 4.2.23 and 4.5.18 wheels' Cycles
    within RMSE 0.0196 of the reference unshifted and 0.0033 with the reference moved by (0.5, 0.5, 0.5) voxel
    (every other half-voxel shift 0.007–0.011), 5.0.1 and 5.3.1 0.0032 unshifted; the same with OpenVDB's own
    writer (4.5) and the built-in one (4.2, and 5.3 with VOXEL_OPTICS_VDB=builtin), so it is Blender's reading,
    not the file. The engine and the OSL ray-marcher read the values themselves and do not shift. The extension
    writes every grid's transform that far back (core.vdb.write_vdb's ``render_shift_voxels``, in the cache
    files' names), so Blender draws each voxel where the engine, OSL and the reference put it: the matrix's
    images against 5.3's then went from 0.17 to 0.096 (Cycles) and 0.11 to 1e-3 (EEVEE) on 4.2 and 4.5, and from
    0.19 to 0.096 and 0.06 to 1e-3 in Debian's 4.3.2 (relative RMSE, tests/binary/test_smoke_in_binary.py), so 4.3
    draws them there too."""
    return (0.5, 0.5, 0.5) if VERSION < (5, 0, 0) else (0.0, 0.0, 0.0)


def cycles_volume_reach():
    """(low, high): how many voxels past the first and last voxel centres Cycles' volume reaches on every axis, for
    core.reference.render(outside=…, reach=…); None where no such box describes it (before 5.1).

    Cycles renders a volume inside a mesh it builds around the grid's active voxels, dilated by one voxel, in
    index space with OpenVDB's voxel centres as the mesh's corners (intern/cycles/scene/volume.cpp,
    VolumeMeshBuilder); past the blend toward the background it reads the background. 5.1+ builds the mesh
    voxel by voxel: index −1 … n + 1 (core.reference.CYCLES_REACH). 4.2–5.0 built it from whole 8³ leaf nodes,
    and what it covers is no box around the grid: under a constant-opacity TF a 16 × 16 × 12 grid was 24 voxels
    deep over part of its footprint and 16 over the rest, and the footprint ran past the camera's 24 voxels
    (tests/blender/test_modes_analytic.py, 4.2.23 and 5.0.1). There the background shows wherever it has
    opacity, and the boundary-rule comparisons hold from 5.1 on."""
    if VERSION >= (5, 1, 0):
        from .core.reference import CYCLES_REACH

        return CYCLES_REACH
    return None


def _lookup3(kx, ky=None):
    """Cycles' hash_uint(kx) or hash_uint2(kx, ky) (Bob Jenkins' lookup3 ``final``), as an unsigned 32-bit int."""
    mask = 0xFFFFFFFF

    def rot(x, k):
        return ((x << k) | (x >> (32 - k))) & mask

    a = b = c = (0xDEADBEEF + ((1 if ky is None else 2) << 2) + 13) & mask
    if ky is not None:
        b = (b + ky) & mask
    a = (a + kx) & mask
    for x, y, k in (
        ("c", "b", 14),
        ("a", "c", 11),
        ("b", "a", 25),
        ("c", "b", 16),
        ("a", "c", 4),
        ("b", "a", 14),
        ("c", "b", 24),
    ):
        state = {"a": a, "b": b, "c": c}
        state[x] = ((state[x] ^ state[y]) - rot(state[y], k)) & mask
        a, b, c = state["a"], state["b"], state["c"]
    return c


def expose_bundled_modules():
    """Make Blender's bundled modules (openvdb, OpenImageIO, …) importable: ``bpy.utils.expose_bundled_modules``
    from 4.4 (it matters to the bpy module only); earlier builds put them on sys.path themselves."""
    expose = getattr(bpy.utils, "expose_bundled_modules", None)
    if expose is not None:
        expose()


def blf_draws_into_imbuf():
    """True where blf can draw text into an off-screen ImBuf (``blf.bind_imbuf``: 4.5+); elsewhere overlays use
    core.overlay's own text renderer."""
    import blf

    return hasattr(blf, "bind_imbuf")


def has_oiio():
    try:
        _deps.oiio()
    except ImportError:
        return False
    return True


# -- image files: OpenImageIO where Blender has its module, else Blender's own image API ----------------


def read_image(path):
    """(pixels (H, W, C) float32 with row 0 at the top, ``info``) of an image file, as stored (no colour
    conversion); ``info`` is what :func:`write_image` needs to write the same format back."""
    path = os.fspath(path)
    if has_oiio():
        return _oiio_read(path)
    return _bpy_read(path)


def write_image(path, pixels, info):
    """Write float ``pixels`` (H, W, C) to ``path`` in the format, channels and attributes of ``info``."""
    path = os.fspath(path)
    if info.get("oiio_spec") is not None:
        _oiio_write(path, pixels, info["oiio_spec"])
    else:
        _bpy_write(path, pixels, info)


def _oiio_read(path):
    oiio = _deps.oiio()
    image = oiio.ImageInput.open(path)
    if image is None:
        raise RuntimeError(f"cannot read {path}: {oiio.geterror()}")
    try:
        spec = oiio.ImageSpec(image.spec())
        pixels = image.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
    finally:
        image.close()
    if pixels is None:
        raise RuntimeError(f"cannot read the pixels of {path}: {oiio.geterror()}")
    return np.asarray(pixels, dtype=np.float32), {"oiio_spec": spec}


def _oiio_write(path, pixels, spec):
    oiio = _deps.oiio()
    out = oiio.ImageOutput.create(path)
    if out is None or not out.open(path, spec):
        raise RuntimeError(f"cannot write {path}: {oiio.geterror()}")
    try:
        if not out.write_image(np.ascontiguousarray(pixels, dtype=np.float32)):
            raise RuntimeError(f"cannot write the pixels of {path}: {out.geterror()}")
    finally:
        out.close()
    try:
        oiio.ImageCache(True).invalidate(path)
    except (AttributeError, TypeError, RuntimeError):
        pass


def _bpy_read(path):
    image = bpy.data.images.load(path, check_existing=False)
    try:
        width, height = image.size
        channels = image.channels
        if width == 0 or height == 0:
            raise RuntimeError(f"cannot read {path}: Blender loaded no pixels")
        flat = np.empty(width * height * channels, dtype=np.float32)
        image.pixels.foreach_get(flat)
        info = {
            "oiio_spec": None,
            "file_format": image.file_format,
            "channels": channels,
            "is_float": image.is_float,
            "depth": image.depth,
        }
    finally:
        bpy.data.images.remove(image)
    pixels = flat.reshape(height, width, channels)[::-1].copy()  # Blender's rows run bottom-up
    return pixels, info


def _bpy_write(path, pixels, info):
    height, width, channels = pixels.shape
    image = bpy.data.images.new(
        "voxel_optics_write", width, height, alpha=channels == 4, float_buffer=bool(info.get("is_float"))
    )
    try:
        if not info.get("is_float"):
            image.colorspace_settings.name = "Non-Color"  # pixels are already encoded: write them as they are
        rgba = np.ones((height, width, 4), dtype=np.float32)
        rgba[..., : min(channels, 4)] = pixels[..., :4]
        if channels == 1:
            rgba[..., 1] = rgba[..., 2] = rgba[..., 0]
        image.pixels.foreach_set(rgba[::-1].ravel())
        image.filepath_raw = path
        image.file_format = info.get("file_format") or "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)
