"""A Foxglove layout that opens a run archive with the report's plots.

Foxglove (and Lichtblick) import a layout as JSON: ``configById`` maps a panel id
``"Plot!<name>"`` to the panel's settings, ``layout`` arranges the ids in a mosaic tree
(``{"first", "second", "direction": "row" | "column", "splitPercentage"}``). A Plot
panel draws message paths ``/topic.field.subfield`` against the message log time,
which the archive sets to the simulated time (``xAxisVal: "timestamp"``), or against
another path (``xAxisVal: "custom"`` with ``xAxisPath``), used for the unicycle's path.

The paths are taken from the JSON schemas of a run file's channels, so the layout names
only fields the archive has, whichever channel layout wrote it (one ``/signals``
channel with a nested object per block, or one channel per block).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from .signals import LEGACY, UNITS

__all__ = ["message_path", "build_layout", "layout_paths", "read_schemas",
           "schema_signal_names", "PANELS"]

#: Panels per loop: (id, title, signals, x-axis signal or None for time).
PANELS: dict[str, list[tuple[str, str, tuple[str, ...], str | None]]] = {
    "arm": [
        ("positions", "Fig. 4: joint positions [rad]",
         ("reference.q_ref1", "plant.q1", "reference.q_ref2", "plant.q2"), None),
        ("velocities", "Fig. 5: joint velocities [rad/s]",
         ("reference.q_dot_ref1", "plant.q_dot1", "reference.q_dot_ref2", "plant.q_dot2"), None),
        ("observer", "Fig. 6: observer estimates of the velocities [rad/s]",
         ("plant.q_dot1", "controller.q_dot_hat1", "plant.q_dot2", "controller.q_dot_hat2"),
         None),
        ("torques", "Fig. 7: torques [N m]", ("controller.tau1", "controller.tau2"), None),
        ("q2", "Fig. 8: q2 against its reference [rad]",
         ("reference.q_ref2", "plant.q2"), None),
        ("integral", "integral of the position error e0 [rad s]",
         ("controller.e0_1", "controller.e0_2"), None),
    ],
    "unicycle": [
        ("path", "Fig. 1: path y(x) [m]", ("plant.y",), "plant.x"),
        ("position", "position and reference [m]",
         ("reference.x_ref", "plant.x", "reference.y_ref", "plant.y"), None),
        ("error", "Fig. 2: tracking errors [m]",
         ("controller.e_x", "controller.e_y", "plant.e_r"), None),
        ("inputs", "Fig. 3: inputs v [m/s], w [rad/s]", ("controller.v", "controller.w"), None),
    ],
}


def message_path(schemas: Mapping[str, Mapping[str, Any]], name: str) -> str | None:
    """The Foxglove message path of signal ``name`` in a run file, or None if absent.

    Parameters
    ----------
    schemas : mapping
        Topic -> JSON schema of its messages (:attr:`ArchivedRun.schemas`).
    name : str
        Canonical signal name (``"plant.q_dot1"``); a legacy name recorded instead
        (``"plant.q1_dot"``) is found too.
    """
    for archived in [name] + [old for old, new in LEGACY.items() if new == name]:
        block, _, field = archived.rpartition(".")
        for topic, schema in schemas.items():
            props = schema.get("properties", {})
            nested = props.get(block, {}).get("properties", {}) if block else {}
            if field in nested:                       # /signals.plant.q1
                return f"{topic}.{block}.{field}"
            if topic == "/" + block and field in props:   # /plant.q1
                return f"{topic}.{field}"
            if not block and field in props:
                return f"{topic}.{field}"
    return None


def read_schemas(path: str | Path) -> dict[str, dict[str, Any]]:
    """Topic -> JSON schema of a run file's channels, from its summary (no messages read)."""
    from mcap.reader import make_reader

    from ..common.files import open_regular

    with open_regular(path) as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        return {}
    return {ch.topic: json.loads(summary.schemas[ch.schema_id].data)
            for ch in summary.channels.values()}


def schema_signal_names(schemas: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The archived signal names that channel schemas describe (``"plant.q1"``)."""
    names = []
    for topic, schema in schemas.items():
        for field, sub in schema.get("properties", {}).items():
            if field == "t":
                continue
            if isinstance(sub, Mapping) and sub.get("type") == "object":
                names += [f"{field}.{f}" for f in sub.get("properties", {})]
            elif topic == "/signals":
                names.append(field)
            else:
                names.append(f"{topic.lstrip('/')}.{field}")
    return names


def _plot(title: str, paths: Sequence[tuple[str, str]], x_path: str | None) -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "title": title,
        "paths": [{"value": p, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
                  for p, label in paths],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "top",
        "showPlotValuesInLegend": False,
        "isSynced": x_path is None,
        "xAxisVal": "custom" if x_path else "timestamp",
        "sidebarDimension": 240,
    }
    if x_path:
        cfg["xAxisPath"] = {"value": x_path, "enabled": True}
    return cfg


def _stack(ids: Sequence[str], direction: str) -> Any:
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": _stack(ids[1:], direction), "direction": direction,
            "splitPercentage": round(100.0 / len(ids), 2)}


def build_layout(kind: str, schemas: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The layout of :data:`PANELS` ``[kind]`` for runs with these channel schemas.

    Signals a run did not record are left out; a panel left with none is dropped.
    Panels are arranged in two columns.
    """
    config: dict[str, Any] = {}
    for pid, title, names, x_name in PANELS[kind]:
        x_path = message_path(schemas, x_name) if x_name else None
        if x_name and x_path is None:
            continue
        paths = [(p, f"{n.partition('.')[2]} [{UNITS.get(n, '')}]")
                 for n in names if (p := message_path(schemas, n))]
        if paths:
            config[f"Plot!{pid}"] = _plot(title, paths, x_path)
    ids = list(config)
    half = (len(ids) + 1) // 2
    columns = [c for c in (ids[:half], ids[half:]) if c]
    tree = (_stack(columns[0], "column") if len(columns) == 1 else
            {"first": _stack(columns[0], "column"), "second": _stack(columns[1], "column"),
             "direction": "row", "splitPercentage": 50})
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0},
        "layout": tree,
    }


def layout_paths(layout: Mapping[str, Any]) -> list[str]:
    """Every message path a layout plots (its series and custom x axes)."""
    out = []
    for cfg in layout["configById"].values():
        out += [p["value"] for p in cfg.get("paths", [])]
        if "xAxisPath" in cfg:
            out.append(cfg["xAxisPath"]["value"])
    return out
