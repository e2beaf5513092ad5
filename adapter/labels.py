"""A label map's table on its Volume (core.labels): stored as JSON, edited as the Classify panel's label rows.

``settings.label_table_json`` holds the table (empty: not a label map). The volume's stored transfer function is
the table's step function over the label *values*; the Voxel Optics engine and OSL renumber the labels and sample
the nearest voxel (:func:`engine_inputs`), Cycles and EEVEE draw the labels from indicator grids
(:func:`indicator_labels`, core.labels.indicator_grids), so that none of them draws a colour no label there has.
The panel's rows (``voxel_optics_classify.labels``) are a copy of the table: an edit of a row writes the table
back (:func:`store_rows`), which the engine's viewport follows at once.
"""

import json

from ..core import labels as core_labels


def is_label_map(obj):
    return bool(obj.data.voxel_optics.label_table_json)


def table(obj):
    """The volume's LabelTable, or None when it is not a label map."""
    text = obj.data.voxel_optics.label_table_json
    return core_labels.LabelTable.from_json(json.loads(text)) if text else None


def store_table(obj, label_table, rows=True):
    """Make ``label_table`` the volume's: its JSON, the step transfer function over the values, and (``rows``)
    the panel's rows."""
    settings = obj.data.voxel_optics
    settings.label_table_json = json.dumps(label_table.to_json())
    tf = core_labels.transfer_function(label_table, on="VALUE")
    settings.transfer_function_json = json.dumps(tf.to_dict())
    classify = obj.data.voxel_optics_classify
    classify.preset = "CUSTOM"
    classify.automatic_choice = f"Label map: {len(label_table)} labels ({label_table.source})"
    classify.automatic_rule = ""
    if rows:
        sync_rows(obj)


_SYNCING = False


def sync_rows(obj):
    """The panel's rows from the stored table (no edit callbacks while they are written)."""
    global _SYNCING
    found = table(obj)
    rows = obj.data.voxel_optics_classify.labels
    _SYNCING = True
    try:
        rows.clear()
        for value in found.values() if found is not None else ():
            label = found[value]
            row = rows.add()
            row.value, row.name, row.colour = label.value, label.name, label.colour
            row.opacity, row.visible = label.opacity, label.visible
    finally:
        _SYNCING = False


def store_rows(obj):
    """A row was edited: the table from the rows, stored (no-op while :func:`sync_rows` writes them)."""
    if _SYNCING or not is_label_map(obj):
        return False
    old = table(obj)
    labels = {
        row.value: core_labels.Label(row.value, row.name, tuple(row.colour), float(row.opacity), bool(row.visible))
        for row in obj.data.voxel_optics_classify.labels
    }
    store_table(obj, core_labels.LabelTable(labels, old.source), rows=False)
    return True


def engine_inputs(obj, data):
    """(indices, transfer function over them) the engine renders for label map ``obj`` with values ``data``."""
    found = table(obj)
    indices, _ = core_labels.indexed(data, found)
    return indices, core_labels.transfer_function(found)


def indicator_labels(obj):
    """(value, index) of each label Cycles and EEVEE draw from indicator grids (core.labels.drawn_indices), or None
    when ``obj`` is not a label map or draws more than core.labels.MAX_INDICATOR_LABELS labels (then they read the
    values through the table's step function)."""
    found = table(obj)
    if found is None:
        return None
    drawn = core_labels.drawn_indices(found)
    return drawn if len(drawn) <= core_labels.MAX_INDICATOR_LABELS else None


def indicator_material(obj, prepared_report):
    """(TF over the indices, number of indicator groups) that nodes.modes.build_material draws a label map with,
    the groups read from the prepared grids' report."""
    groups = sum(1 for name in prepared_report.get("grids", ()) if name.startswith("vo_labels_"))
    return core_labels.transfer_function(table(obj), on="INDEX"), groups
