"""Builds one shader node group per transfer function: data value → colour and thickness, through an exact LUT image.

The group `VO TF <volume>` (one per volume) has an input `Value` (the data's own units, e.g. HU) and outputs `Color`
(linear RGB) and `Thickness`, the optical thickness per reference length −ln(1 − α) = σ·Δ0 (computed
in float64 when the LUT is made, and interpolated linearly between texels as every renderer does). It
maps the value onto the LUT's texel centres, which sit on the TF's first and last control points and
evenly between (texel_centred_range), so Blender's linear image interpolation reproduces the
piecewise-linear function between texel centres and clamps beyond its ends as the TF does, with no
32-stop limit of a ColorRamp. Rebuilt in place when the function changes, its sockets kept (materials that
use it keep their links).

EEVEE samples "Linear" images with mipmaps, and the screen-space derivatives that choose the mip
level are meaningless inside a volume shader: the LUT then shows as stripes (seen here). For
EEVEE the lookup is "Closest" on a 4096-texel LUT (error at most half a texel of the window);
Cycles reads the same LUT with exact linear interpolation.
"""

import bpy
import numpy as np

LUT_SIZE = 4096
INTERPOLATION = {"CYCLES": "Linear", "EEVEE": "Closest"}
EXTINCTION_GROUP = "VO Extinction"


def group_name(owner):
    """The TF group of one volume (its Volume datablock's name): each volume has its own, so that applying a
    mode to one never rebuilds another's (two volumes with a preset of one name once shared a group, and each
    rebuild broke the other's material)."""
    return f"VO TF {owner}"


def _lut_image(name, rgba):
    """A packed float image, one row of RGBA texels, read raw (Non-Color, channel-packed alpha)."""
    image = bpy.data.images.get(name)
    n = rgba.shape[0]
    if image is not None and (image.size[0] != n or image.size[1] != 1):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width=n, height=1, alpha=True, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    image.alpha_mode = "CHANNEL_PACKED"
    image.pixels.foreach_set(np.ascontiguousarray(rgba, dtype=np.float32).ravel())
    image.update()
    image.pack()
    return image


def _rebuild(tree, sockets):
    """Empty ``tree`` of nodes and give it exactly ``sockets`` ((name, in_out, type, default or None), in order),
    keeping the sockets it already has: a material's links to a group node stay valid across rebuilds (clearing
    the interface dropped them, and reset the node's unlinked inputs)."""
    tree.nodes.clear()
    wanted = [(name, in_out, kind) for name, in_out, kind, _ in sockets]
    have = [(i.name, i.in_out, i.socket_type) for i in tree.interface.items_tree if i.item_type == "SOCKET"]
    if sorted(have) != sorted(wanted):  # (Blender lists a group's outputs before its inputs)
        tree.interface.clear()
        for name, in_out, kind, default in sockets:
            socket = tree.interface.new_socket(name, in_out=in_out, socket_type=kind)
            if default is not None:
                socket.default_value = default


def _tf_group(name):
    """The node group ``name``, emptied, with a TF group's sockets: Value in; Color and Thickness out."""
    tree = bpy.data.node_groups.get(name) or bpy.data.node_groups.new(name, "ShaderNodeTree")
    _rebuild(
        tree,
        [
            ("Value", "INPUT", "NodeSocketFloat", None),
            ("Color", "OUTPUT", "NodeSocketColor", None),
            ("Thickness", "OUTPUT", "NodeSocketFloat", None),
        ],
    )
    return tree


def texel_centred_range(value_range, n):
    """The LUT range whose n texel centres fall on lo, lo + h, …, hi exactly (h = (hi − lo)/(n − 1)).

    With it, texel 0 is the TF at its first control point and clamping beyond the ends reproduces
    the TF's own clamping; a LUT over [lo, hi] itself would put texel 0 half a texel inside, and a
    TF that rises steeply at lo would leak that texel's opacity into all values below lo.
    """
    lo, hi = value_range
    if hi <= lo:
        hi = lo + 1.0
    half = 0.5 * (hi - lo) / (n - 1)
    return lo - half, hi + half


def build_transfer_group(tf, engine="CYCLES", lut_size=LUT_SIZE, owner=None):
    """Create or rebuild `VO TF <owner>` (the volume's datablock name; default the TF's name) for `engine` (its
    LUT interpolation); returns the node group."""
    tree = _tf_group(group_name(owner if owner is not None else tf.name))
    lo, hi, rgba = tf.lut(lut_size, value_range=texel_centred_range(tf.value_range, lut_size), thickness=True)
    image = _lut_image(f"VO LUT {owner if owner is not None else tf.name}", rgba)

    nodes, links = tree.nodes, tree.links
    group_in = nodes.new("NodeGroupInput")
    group_out = nodes.new("NodeGroupOutput")
    to_unit = nodes.new("ShaderNodeMapRange")
    to_unit.clamp = True
    to_unit.inputs["From Min"].default_value = lo
    to_unit.inputs["From Max"].default_value = hi if hi > lo else lo + 1.0
    to_uv = nodes.new("ShaderNodeCombineXYZ")
    to_uv.inputs["Y"].default_value = 0.5
    lut = nodes.new("ShaderNodeTexImage")
    lut.image = image
    lut.interpolation = INTERPOLATION[engine]
    lut.extension = "EXTEND"
    links.new(group_in.outputs["Value"], to_unit.inputs["Value"])
    links.new(to_unit.outputs["Result"], to_uv.inputs["X"])
    links.new(to_uv.outputs["Vector"], lut.inputs["Vector"])
    links.new(lut.outputs["Color"], group_out.inputs["Color"])
    links.new(lut.outputs["Alpha"], group_out.inputs["Thickness"])
    for x, node in enumerate((group_in, to_unit, to_uv, lut, group_out)):
        node.location = (x * 220, 0)
    return tree


def build_label_group(index_tf, groups, engine, owner):
    """Create or rebuild `VO TF <owner>` for a label map in Cycles and EEVEE; returns the node group.

    It reads the ``groups`` indicator grids of core.labels.indicator_grids (named core.labels.indicator_name): where
    a group's x exceeds ½, the colour and thickness of the label whose index its y holds, through ``index_tf``
    (core.labels.transfer_function over the indices, a LUT group of its own); 0 where no group does. At most one
    group claims a point and y is exact there, so no colour between two labels is drawn. The ``Value`` input is
    unused, kept so that a material links this group as it links a LUT group."""
    lut_tree = build_transfer_group(index_tf, engine, owner=f"{owner} labels")
    tree = _tf_group(group_name(owner))
    tree.nodes.new("NodeGroupInput").location = (-800, 200)
    group_out = tree.nodes.new("NodeGroupOutput")
    colour_sum = thickness_sum = None
    for group in range(groups):
        y = -group * 240
        inside, lut = _claimed_label(tree, group, lut_tree, y)
        own_thickness = _math(tree, "MULTIPLY", inside, lut.outputs["Thickness"], (-200, y))
        own_colour = _math(tree, "SCALE", lut.outputs["Color"], inside, (-200, y - 100), vector=True)
        thickness_sum = _summed(tree, thickness_sum, own_thickness, "ShaderNodeMath", (0, y))
        colour_sum = _summed(tree, colour_sum, own_colour, "ShaderNodeVectorMath", (0, y - 100))
    group_out.location = (200, 0)
    if thickness_sum is not None:
        tree.links.new(thickness_sum, group_out.inputs["Thickness"])
        tree.links.new(colour_sum, group_out.inputs["Color"])
    return tree


def _claimed_label(tree, group, lut_tree, y):
    """(1 where indicator grid ``group`` claims the point — its x above ½ — else 0, the LUT group ``lut_tree`` read
    at its y: the label's index there) for :func:`build_label_group` and :func:`build_labelled_group`."""
    from ..core.labels import indicator_name

    indicator = tree.nodes.new("ShaderNodeAttribute")
    indicator.attribute_name = indicator_name(group)
    indicator.location = (-800, y)
    parts = tree.nodes.new("ShaderNodeSeparateXYZ")
    parts.location = (-600, y)
    tree.links.new(indicator.outputs["Vector"], parts.inputs[0])
    inside = _math(tree, "GREATER_THAN", parts.outputs["X"], 0.5, (-400, y))
    lut = tree.nodes.new("ShaderNodeGroup")
    lut.node_tree = lut_tree
    lut.location = (-400, y - 100)
    tree.links.new(parts.outputs["Y"], lut.inputs["Value"])
    return inside, lut


def _math(tree, operation, a, b, location, vector=False):
    """A Math (or Vector Math) node ``operation`` of a and b (each a socket or a number); its output socket."""
    node = tree.nodes.new("ShaderNodeVectorMath" if vector else "ShaderNodeMath")
    node.operation = operation
    node.location = location
    inputs = (node.inputs[0], node.inputs["Scale"] if vector and operation == "SCALE" else node.inputs[1])
    for socket, value in zip(inputs, (a, b)):
        if isinstance(value, (int, float)):
            socket.default_value = value
        else:
            tree.links.new(value, socket)
    return node.outputs["Vector" if vector else 0]


def build_labelled_group(intensity_tf, index_tf, groups, strength, unlabelled_keep, engine, owner):
    """Create or rebuild `VO TF <owner>` for an intensity coloured by a label map (core.labelled) in Cycles and
    EEVEE; returns the node group.

    The ``Value`` through the intensity's LUT group gives c_I and τ_I. Each of the ``groups`` indicator grids
    (core.labels.indicator_grids of the label map, in this volume's prepared file) claims a point where its x
    exceeds ½, and its y then names the label exactly: ``index_tf`` (core.labelled.index_tf) gives that label's
    colour and its keep (thickness 1 shown, 0 hidden). Out: τ = τ_I · keep (keep = ``unlabelled_keep`` where no
    group claims the point) and c = c_I · (1 − k·claimed) + k · c_label, k = ``strength``."""
    intensity_lut = build_transfer_group(intensity_tf, engine, owner=f"{owner} intensity")
    label_lut = build_transfer_group(index_tf, engine, owner=f"{owner} labels")
    tree = _tf_group(group_name(owner))
    nodes, links = tree.nodes, tree.links
    group_in = nodes.new("NodeGroupInput")
    group_in.location = (-800, 300)
    group_out = nodes.new("NodeGroupOutput")
    intensity = nodes.new("ShaderNodeGroup")
    intensity.node_tree = intensity_lut
    intensity.location = (-600, 300)
    links.new(group_in.outputs["Value"], intensity.inputs["Value"])
    claimed = keep = colour = None
    for group in range(groups):
        y = -group * 240
        inside, lut = _claimed_label(tree, group, label_lut, y)
        own_keep = _math(tree, "MULTIPLY", inside, lut.outputs["Thickness"], (-200, y))
        own_colour = _math(tree, "SCALE", lut.outputs["Color"], inside, (-200, y - 100), vector=True)
        claimed = _summed(tree, claimed, inside, "ShaderNodeMath", (0, y + 60))
        keep = _summed(tree, keep, own_keep, "ShaderNodeMath", (0, y))
        colour = _summed(tree, colour, own_colour, "ShaderNodeVectorMath", (0, y - 100))
    if claimed is None:  # no label has voxels: the unlabelled rule everywhere
        kept = unlabelled_keep
        tinted = intensity.outputs["Color"]
    else:
        rest = _math(tree, "SUBTRACT", 1.0, claimed, (200, 200))
        kept = _math(tree, "MULTIPLY_ADD", rest, float(unlabelled_keep), (400, 200))
        links.new(keep, kept.node.inputs[2])
        own = _math(tree, "MULTIPLY_ADD", claimed, -float(strength), (200, 100))
        own.node.inputs[2].default_value = 1.0
        base = _math(tree, "SCALE", intensity.outputs["Color"], own, (400, 100), vector=True)
        label = _math(tree, "SCALE", colour, float(strength), (400, 0), vector=True)
        tinted = _math(tree, "ADD", base, label, (600, 50), vector=True)
    thickness = _math(tree, "MULTIPLY", intensity.outputs["Thickness"], kept, (800, 200))
    group_out.location = (1000, 100)
    links.new(thickness, group_out.inputs["Thickness"])
    links.new(tinted, group_out.inputs["Color"])
    return tree


def build_channels_group(channels, offsets, grid_names, engine, owner):
    """Create or rebuild `VO TF <owner>` for a multichannel volume in Cycles and EEVEE; returns the node group.

    Per visible channel c: its grid (``grid_names[c]``, an Attribute node) + ``offsets[c]`` through the channel's
    own LUT group (`VO TF <owner> c<c>`), its thickness rescaled to the first channel's reference length. Out: the
    summed thickness (σ = Σ σ_c once VO Extinction divides by that length) and the σ-weighted mean colour
    Σ τ_c·c_c / Σ τ_c, so that an Emission of strength σ emits Σ σ_c·c_c — the additive model of core.channels.
    The ``Value`` input is unused, kept so that a material links this group as it links a LUT group."""
    tree = _tf_group(group_name(owner))
    nodes, links = tree.nodes, tree.links
    nodes.new("NodeGroupInput").location = (-800, 200)
    group_out = nodes.new("NodeGroupOutput")
    reference = channels.tfs[0].unit_distance_voxels
    weighted = thickness_sum = None
    for c in channels.shown:
        y = -c * 260
        grid = nodes.new("ShaderNodeAttribute")
        grid.attribute_name = grid_names[c]
        grid.location = (-800, y)
        value = nodes.new("ShaderNodeMath")
        value.operation = "ADD"
        value.inputs[1].default_value = float(offsets[c])
        value.location = (-600, y)
        links.new(grid.outputs["Fac"], value.inputs[0])
        lut = nodes.new("ShaderNodeGroup")
        lut.node_tree = build_transfer_group(channels.tfs[c], engine, owner=f"{owner} c{c}")
        lut.location = (-400, y)
        links.new(value.outputs[0], lut.inputs["Value"])
        thickness = nodes.new("ShaderNodeMath")
        thickness.operation = "MULTIPLY"
        thickness.inputs[1].default_value = reference / channels.tfs[c].unit_distance_voxels
        thickness.location = (-200, y)
        links.new(lut.outputs["Thickness"], thickness.inputs[0])
        emitted = nodes.new("ShaderNodeVectorMath")
        emitted.operation = "SCALE"
        emitted.location = (-200, y - 120)
        links.new(lut.outputs["Color"], emitted.inputs[0])
        links.new(thickness.outputs[0], emitted.inputs["Scale"])
        thickness_sum = _summed(tree, thickness_sum, thickness.outputs[0], "ShaderNodeMath", (0, y))
        weighted = _summed(tree, weighted, emitted.outputs["Vector"], "ShaderNodeVectorMath", (0, y - 120))
    group_out.location = (600, 0)
    if thickness_sum is None:
        return tree  # (no channel shown: nothing absorbs or emits)
    guard = nodes.new("ShaderNodeMath")
    guard.operation = "MAXIMUM"
    guard.inputs[1].default_value = 1e-12
    guard.location = (200, 100)
    links.new(thickness_sum, guard.inputs[0])
    mean = nodes.new("ShaderNodeVectorMath")
    mean.operation = "DIVIDE"
    mean.location = (400, -100)
    links.new(weighted, mean.inputs[0])
    links.new(guard.outputs[0], mean.inputs[1])
    links.new(thickness_sum, group_out.inputs["Thickness"])
    links.new(mean.outputs["Vector"], group_out.inputs["Color"])
    return tree


def _summed(tree, total, term, kind, location):
    """``total`` + ``term`` (an ADD node of ``kind``), or ``term`` when there is no total yet."""
    if total is None:
        return term
    node = tree.nodes.new(kind)
    node.operation = "ADD"
    node.location = location
    tree.links.new(total, node.inputs[0])
    tree.links.new(term, node.inputs[1])
    return node.outputs[0]


def build_extinction_group():
    """`VO Extinction`: σ = thickness / Δ0 × scale (optical thickness per reference length → σ per scene unit)."""
    tree = bpy.data.node_groups.get(EXTINCTION_GROUP)
    if tree is None:
        tree = bpy.data.node_groups.new(EXTINCTION_GROUP, "ShaderNodeTree")
    _rebuild(  # (shared by every volume's material: its sockets stay, so the others' links do too)
        tree,
        [
            ("Thickness", "INPUT", "NodeSocketFloat", None),
            ("Reference Length", "INPUT", "NodeSocketFloat", 1.0),
            ("Scale", "INPUT", "NodeSocketFloat", 1.0),
            ("Extinction", "OUTPUT", "NodeSocketFloat", None),
        ],
    )
    nodes, links = tree.nodes, tree.links
    group_in, group_out = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    per_length = nodes.new("ShaderNodeMath")
    per_length.operation = "DIVIDE"
    links.new(group_in.outputs["Thickness"], per_length.inputs[0])
    links.new(group_in.outputs["Reference Length"], per_length.inputs[1])
    scaled = nodes.new("ShaderNodeMath")
    scaled.operation = "MULTIPLY"
    links.new(per_length.outputs[0], scaled.inputs[0])
    links.new(group_in.outputs["Scale"], scaled.inputs[1])
    links.new(scaled.outputs[0], group_out.inputs["Extinction"])
    return tree
