"""The renderers a volume can be set to, one backend each: core/modes.py says what each offers, its apply() here
builds the volume's material (or the engine's inputs) and sets exactly the render settings the mode needs.

    apply_mode(context, obj, "MIP", "OSL", "STANDARD")    # → the report dict the operators show

A backend is looked up by name (:func:`get`), in the shape of io_mesh_uv_layout's ``get_exporter()``; a new
renderer registers here with its Renderer record in core/modes.py. Each refuses what it does not offer with a
:class:`ModeError` that names what it offers and who offers the rest.
"""

import functools
from dataclasses import dataclass

import bpy

from .. import compat
from ..core import modes as registry
from ..core import vdb as core_vdb
from ..engine import kernel
from ..nodes import eevee_proxy, osl_material
from ..nodes import modes as native
from ..nodes.modes import ModeError
from . import channels as channel_rows
from . import grid_files, labelled, staging
from . import labels as label_rows
from . import transfer2d as two_d
from .methods import check_method
from .paths import cache_dir
from .scene_camera import core_camera
from .volume_object import (
    cutting_planes,
    describe_transfer_function,
    grid_path,
    optical_tf,
    prepare_grids,
    transfer_function,
    use_prepared,
    use_values_only,
    voxel_optics_volumes,
)

OSL_STEP_VOXELS = {"DRAFT": 2.0, "STANDARD": 1.0, "FINAL": 0.5}


@dataclass(frozen=True)
class ModeRequest:
    """What a user asks of a volume: its optical mode and the settings that go with it."""

    mode: str
    quality: str = "STANDARD"
    classification: str = "POST"
    phase: str = "HENYEY_GREENSTEIN"
    anisotropy: float = 0.0
    jitter: bool = True
    eevee_shadows: bool = False
    prepared: object = None  # volume_object.prepare_grids' result, when a worker thread made it (Cycles, EEVEE)


class Backend:
    """One renderer: ``check`` refuses what it does not offer, ``apply`` sets the volume and scene up for it."""

    noun = ""

    def __init__(self, name):
        self.offers = registry.RENDERER_BY_NAME[name]

    @property
    def name(self):
        return self.offers.name

    def check(self, request):
        offers = self.offers
        if request.mode not in offers.modes:
            raise ModeError(
                f"{self.noun} renders {', '.join(offers.modes)}; found {request.mode!r}"
                f"{_offered_by(request.mode, 'modes')}"
            )
        if request.classification not in offers.classifications:
            raise ModeError(
                f"{self.noun} classifies {', '.join(offers.classifications)}; found "
                f"{request.classification!r}{_offered_by(request.classification, 'classifications')}"
            )
        if request.mode == "LIT" and request.phase not in offers.phases:
            raise ModeError(
                f"{self.noun} scatters with {', '.join(offers.phases)}; found {request.phase!r}"
                f"{_offered_by(request.phase, 'phases')}"
            )

    def apply(self, context, obj, request):  # pragma: no cover - every backend defines it
        raise NotImplementedError


def _offered_by(name, field):
    others = [BACKENDS[r.name].noun for r in registry.RENDERERS if name in getattr(r, field)]
    return f" ({name} needs {' or '.join(others)})" if others else ""


class NativeBackend(Backend):
    """Cycles' or EEVEE's own volume: a node material over grids prepared for the scene."""

    def __init__(self, name, noun):
        super().__init__(name)
        self.noun = noun

    def apply(self, context, obj, request):
        scene, mode = context.scene, request.mode
        tf = transfer_function(obj)
        osl_material.remove_osl(obj, context.scene)
        if mode == "LIT" and scene.camera is not None and not any(ob.type == "LIGHT" for ob in scene.objects):
            staging.build_light_rig(scene, obj, "THREE_POINT")  # key, fill and back, placed from the camera's view
        camera = core_camera(scene) if scene.camera is not None else None
        drawn = label_rows.indicator_labels(obj)  # a label map: its labels from indicator grids
        colouring = labelled.indicator_request(obj)  # another label map colours it: that one's indicator grids
        label_source = None
        if colouring is not None:
            drawn, label_source = colouring
        multichannel = channel_rows.material_inputs(obj) if channel_rows.is_multichannel(obj) else None
        if multichannel is not None:  # every channel's grid, as imported (no TF-aware sparsity of one field)
            use_values_only(obj)
            prepared = {"prepared": False, "why": "a multichannel volume renders its imported channels"}
        else:
            prepared = use_prepared(
                obj,
                tf,
                mode,
                cache_dir(context),
                camera=camera,
                quality=request.quality,
                classification=request.classification,
                computed=request.prepared,
                labels=drawn,
                label_source=label_source,
            )
        material = native.build_material(
            obj,
            tf,
            mode,
            cutting_planes(scene),
            engine=self.name,
            phase=request.phase,
            anisotropy=request.anisotropy,
            preclassified=request.classification == "PRE",
            labels=None if drawn is None or colouring is not None else label_rows.indicator_material(obj, prepared),
            channels=multichannel,
            labelled=None if colouring is None else labelled.material_inputs(obj, tf, prepared),
        )
        if self.name == "EEVEE" and compat.eevee_needs_mesh_proxy():
            eevee_proxy.show_proxy(obj, material)  # 4.3's EEVEE mis-draws Volume objects, not their grids on a mesh
        else:
            eevee_proxy.remove_proxy(obj)
        report = native.apply_render_settings(
            scene, obj, mode, self.name, request.quality, eevee_shadows=request.eevee_shadows
        )
        report["classification"] = request.classification
        report["prepared_grids"] = prepared
        return report


class OSLBackend(Backend):
    """Cycles with the OSL ray-marcher: a box mesh whose shader marches the volume's own values."""

    noun = "the OSL ray-marcher"

    def check(self, request):
        if not compat.cycles_has_osl():
            raise ModeError(osl_material.osl_supported(None)[1])  # says why without reading the scene
        super().check(request)

    def apply(self, context, obj, request):
        scene, mode, quality = context.scene, request.mode, request.quality
        eevee_proxy.remove_proxy(obj)
        path = grid_files.frame_values_path(obj, scene.frame_current)  # (a time series: this frame's file)
        channels, shown = {}, True
        if channel_rows.is_multichannel(obj):  # the first visible channel as the value grid, the others in slots
            values, tf, extra, independent = channel_rows.osl_inputs(obj, path, mode)
            channels = dict(channels=extra, channels_independent=independent)
            shown = values is not None
            if not shown:  # every channel hidden: the box stays, hidden from renders
                values, tf = channel_rows.values(obj, path)[..., 0], transfer_function(obj)
        else:
            values, tf = osl_inputs(obj, path or grid_files.values_paths(obj)[0])
        osl_material.build_osl_material(
            obj,
            tf,
            mode,
            cutting_planes(scene),
            step_voxels=OSL_STEP_VOXELS[quality],
            classification=request.classification,
            jitter=request.jitter,
            cache_dir=cache_dir(context),
            volume_data=values,
            nearest=label_rows.is_label_map(obj),
            **channels,
        )
        bpy.data.materials[osl_material.material_name(obj.name)]["voxel_optics_osl_file"] = path or ""
        box = bpy.data.objects[osl_material.box_name(obj.name)]
        box.hide_render = path is None or not shown  # Clip: nothing this frame; no channel shown
        report = native.apply_render_settings(scene, obj, "XRAY" if mode == "XRAY" else "EMISSION", "CYCLES", quality)
        report.update(osl_material.apply_osl_render_settings(scene))
        report.update(
            engine="OSL", mode=mode, classification=request.classification, step_voxels=OSL_STEP_VOXELS[quality]
        )
        report["device_note"] = osl_material.osl_supported(scene)[1]
        return report


def osl_inputs(obj, path):
    """(values, transfer function) OSL marches for ``obj`` from the values file ``path``: the values with the
    Opacity Scale applied to the TF, as the native materials apply it; a label map renumbered (adapter.labels)."""
    values, tf = core_vdb.read_vdb(path, grid_name="density").data, optical_tf(obj)
    if two_d.is_2d(obj):  # a 2D transfer function: the shader's thickness table over value × gradient
        tf = two_d.optical_2d(obj)
    if label_rows.is_label_map(obj):  # renumbered labels sampled nearest, as the engine draws them
        values, index_tf = label_rows.engine_inputs(obj, values)
        tf = index_tf.scaled(obj.data.voxel_optics.opacity_scale)
    return values, tf


def follow_series_osl(scene):
    """A new frame: each time series rendered by OSL gets the atlases of the file this frame shows (Blender's
    sequence rule, core.sequence), its box hidden where the series shows nothing; the shader is not rebuilt."""
    for obj in voxel_optics_volumes(scene):
        material = bpy.data.materials.get(osl_material.material_name(obj.name))
        box = bpy.data.objects.get(osl_material.box_name(obj.name))
        if not obj.data.is_sequence or material is None or box is None:
            continue
        path = grid_files.frame_values_path(obj, scene.frame_current)
        box.hide_render = path is None
        if path is None or material.get("voxel_optics_osl_file") == path:
            continue
        values, tf = osl_inputs(obj, path)
        osl_material.update_osl_values(obj.name, values, tf, obj.data.voxel_optics.voxel_size)
        material["voxel_optics_osl_file"] = path


class EngineBackend(Backend):
    """The Voxel Optics render engine: it reads the volume's imported values itself (engine/blender.py)."""

    noun = "the Voxel Optics engine"

    def apply(self, context, obj, request):
        scene = context.scene
        eevee_proxy.remove_proxy(obj)
        osl_material.remove_osl(obj, context.scene)
        use_values_only(obj)
        report = native.apply_render_settings(
            scene, obj, "XRAY" if request.mode == "XRAY" else "EMISSION", "CYCLES", request.quality
        )
        scene.render.engine = "VOXEL_OPTICS"
        return {
            "mode": request.mode,
            "engine": self.name,
            "quality": request.quality,
            "classification": request.classification,
            "view_transform": report["view_transform"],
            "kernel": "numba" if kernel.available() else "missing",
        }


BACKENDS = {
    backend.name: backend
    for backend in (
        NativeBackend("CYCLES", "Cycles"),
        NativeBackend("EEVEE", "EEVEE"),
        OSLBackend("OSL"),
        EngineBackend("VOXEL_OPTICS"),
    )
}
assert set(BACKENDS) == set(registry.RENDERER_BY_NAME), "every renderer of core/modes.py has a backend"


def get(name):
    """The backend called ``name`` (CYCLES, EEVEE, OSL, VOXEL_OPTICS)."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise ModeError(f"engine must be one of {', '.join(BACKENDS)}, found {name!r}") from None


def prepare_inputs(context, obj, mode, engine, quality, classification):
    """What Apply Mode's long part needs, read from the scene now, as a call a worker thread can make without bpy
    (volume_object.prepare_grids: level of detail, sparsity, the mode's grids, written to the cache); None when
    the renderer prepares nothing that takes long (OSL, the engine, a 4D sequence)."""
    if engine not in ("CYCLES", "EEVEE") or obj.data.is_sequence or channel_rows.is_multichannel(obj):
        return None
    camera = core_camera(context.scene) if context.scene.camera is not None else None
    settings = obj.data.voxel_optics
    arguments = (grid_path(obj), transfer_function(obj), mode, cache_dir(context), settings.voxel_size, camera)
    drawn, label_source = labelled.indicator_request(obj) or (label_rows.indicator_labels(obj), None)
    return functools.partial(prepare_grids, *arguments, quality, classification, drawn, label_source)


def check_volume(obj, mode, engine, classification, method="AUTO"):
    """A ModeError, before any work, for what the volume's own classification rules out on ``engine``: a
    multichannel volume's modes and renderers (adapter.channels), a 2D transfer function's (adapter.transfer2d),
    and what a method other than ray casting cannot render (:func:`check_method`)."""
    channel_rows.check(obj, mode, engine, classification)
    two_d.check(obj, engine, classification)
    labelled.check(obj, mode, engine, classification)
    check_method(obj, mode, engine, classification, method)


def applied_key(mode, engine, quality, classification, method="AUTO"):
    """What the Mode panel compares with its settings to say whether Apply Mode is still to be pressed (the
    method only when not Automatic, so that what files saved before it say still matches)."""
    return "|".join((mode, engine, quality, classification) + ((method,) if method != "AUTO" else ()))


def apply_mode(
    context,
    obj,
    mode,
    engine,
    quality="STANDARD",
    classification="POST",
    phase="HENYEY_GREENSTEIN",
    anisotropy=0.0,
    jitter=True,
    eevee_shadows=False,
    prepared=None,
    method="AUTO",
):
    """Set ``obj`` to ``mode`` on ``engine`` by ``method`` (core.modes.METHODS): material and exactly the render
    settings it needs; the report dict. ``prepared``: the grids :func:`prepare_inputs`' work made in a worker thread
    (Cycles and EEVEE)."""
    backend = get(engine)
    request = ModeRequest(mode, quality, classification, phase, anisotropy, jitter, eevee_shadows, prepared)
    backend.check(request)
    check_volume(obj, mode, engine, classification, method)
    report = backend.apply(context, obj, request)
    obj.data.voxel_optics.method = method
    obj.data.voxel_optics.applied = applied_key(mode, engine, quality, classification, method)
    report["method"] = registry.method_used(engine, method)
    classify = obj.data.voxel_optics_classify
    if channel_rows.is_multichannel(obj):  # one transfer function per channel: the rows say them
        report["transfer_function"] = channel_rows.describe(obj)
        return report
    described = describe_transfer_function(transfer_function(obj))
    automatic = classify.preset == "AUTOMATIC" and described == classify.automatic_choice  # (a script may set it)
    chosen = "automatic" if automatic else "preset" if classify.preset not in ("AUTOMATIC", "CUSTOM") else "custom"
    report["transfer_function"] = f"{described} ({chosen})"
    if automatic and classify.automatic_rule:
        report["transfer_function_rule"] = classify.automatic_rule
    return report
