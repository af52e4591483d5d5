"""The Foxglove layout that opens a celltwin log ready to read (``logs/foxglove_layout.json``).

The layout is built here from the stream catalogue and the log's topics, and shipped as the
JSON this module writes (``python -m logs.layout``, which rewrites the file); a test checks that
the shipped file is what :func:`layout` gives and that every topic and message path it names is
in a bundled mission's log, so the layout cannot drift from the log.

Tabs:

- **Cell**: the 3D view (the cell's bodies on :data:`logs.topics.SCENE` moved by
  :data:`logs.topics.TF`, the AGV's desired path, the IR rays on :data:`logs.topics.IR_RAYS`);
  beside it the mission's own steps (Log panel on ``mission/events``), the fault, grasp and
  predictor events along the timeline (State Transitions of their kind and source), and the
  latest fault and predictor event in full (Raw Messages).
- one tab per group of streams (the IR ring; the wrist wrench; the arm's joint commands; the
  AGV's wheel commands and encoders): a plot per channel with the stream's ``true``,
  ``observed`` and ``masked`` values (and, for the IR ring, the reading a localised AGV
  ``expected``), and the masker's ``flags`` of every channel as State Transitions.

A message path is ``<topic>.<field>``, the field being the channel's protobuf field
(:func:`logs.topics.field_names`); Foxglove reads a topic name without a leading slash as it is.
Times are the messages' log times (``receiveTime``), which are the simulated times.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from common.streams import ENCODERS, FAULT_EVENTS, GRASP_EVENTS, IR, JOINT_CMD, MISSION_EVENTS, PREDICTOR_EVENTS, \
    WHEEL_CMD, WRENCH, Stream
from logs.topics import IR_RAYS, SCENE, TF, field_names

__all__ = ["LAYOUT_FILE", "TABS", "layout", "layout_path", "message_paths", "write"]

LAYOUT_FILE = "foxglove_layout.json"
"""The layout's file name, package data of :mod:`logs`."""
TABS: tuple[tuple[str, tuple[Stream, ...]], ...] = (
    ("IR ring", (IR,)),
    ("Wrist wrench", (WRENCH,)),
    ("Arm joint commands", (JOINT_CMD,)),
    ("Wheels and encoders", (WHEEL_CMD, ENCODERS)),
)
"""The stream tabs: a title and the streams plotted in it."""
_VALUE_STAGES = ("true", "observed", "masked")
_EXTRA_STAGES = {IR.name: ("expected",)}
"""Stages plotted beside the value stages for a stream (written only by some missions)."""


def _plot(title: str, paths: list[tuple[str, str]]) -> dict:
    return {
        "paths": [{"value": value, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
                  for value, label in paths],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
        "foxglovePanelTitle": title,
    }


def _transitions(title: str, paths: list[tuple[str, str]]) -> dict:
    return {
        "paths": [{"value": value, "label": label, "timestampMethod": "receiveTime"} for value, label in paths],
        "isSynced": True,
        "foxglovePanelTitle": title,
    }


def _split(ids: list, direction: str, other: str | None = None, columns: int | None = None) -> str | dict:
    """A mosaic tree of ``ids``: one after another along ``direction``, or, with ``columns``, in
    rows of at most that many along ``other``."""
    if columns is not None and len(ids) > columns:
        rows = [ids[i:i + columns] for i in range(0, len(ids), columns)]
        return _split([_split(r, other) for r in rows], direction)
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    return {"first": _split(ids[:half], direction), "second": _split(ids[half:], direction),
            "direction": direction, "splitPercentage": round(100 * half / len(ids), 3)}


def _key(stream: Stream) -> str:
    return stream.name.replace("/", "_")


def _stream_panels(stream: Stream, config: dict) -> tuple[list[str], str]:
    """The plots of one stream (one per channel) and the id of its flags panel."""
    plots = []
    stages = _VALUE_STAGES + _EXTRA_STAGES.get(stream.name, ())
    for channel, field in zip(stream.channels, field_names(stream)):
        pid = f"Plot!{_key(stream)}_{field}"
        config[pid] = _plot(f"{stream.name} {channel} ({stream.unit})",
                            [(f"{stream.topic(stage)}.{field}", stage) for stage in stages])
        plots.append(pid)
    fid = f"StateTransitions!{_key(stream)}_flags"
    config[fid] = _transitions(f"{stream.topic('flags')}: flagged channels",
                               [(f"{stream.topic('flags')}.{field}", channel)
                                for channel, field in zip(stream.channels, field_names(stream))])
    return plots, fid


def layout() -> dict:
    """The layout, as Foxglove's "Import layout from file" reads it."""
    config: dict[str, dict] = {}
    config["3D!cell"] = {
        "cameraState": {"perspective": True, "distance": 2.6, "phi": 55.0, "thetaOffset": 30.0,
                        "target": [0.0, -0.5, 0.0], "targetOffset": [0.0, 0.0, 0.0],
                        "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.01, "far": 100.0},
        "followMode": "follow-none",
        "followTf": "world",
        "scene": {"enableStats": False, "transforms": {"showLabel": False, "axisScale": 0.3}},
        "transforms": {},
        "topics": {SCENE: {"visible": True}, IR_RAYS: {"visible": True}},
        "layers": {"grid": {"visible": True, "frameLocked": True, "label": "Grid", "instanceId": "grid",
                            "layerId": "foxglove.Grid", "frameId": "world", "size": 4, "divisions": 40,
                            "lineWidth": 1, "color": "#248eff40", "position": [0, 0, 0], "rotation": [0, 0, 0],
                            "order": 1}},
        "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
                    "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
                    "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939},
        "imageMode": {},
        "foxglovePanelTitle": f"cell: {SCENE}, {TF}, {IR_RAYS}",
    }
    config["RosOut!mission"] = {"searchTerms": [], "minLogLevel": 1, "topicToRender": MISSION_EVENTS,
                                "foxglovePanelTitle": f"{MISSION_EVENTS}: the run's steps"}
    config["StateTransitions!events"] = _transitions("events along the run", [
        (f"{FAULT_EVENTS}.kind", "fault kind"), (f"{FAULT_EVENTS}.source", "fault"),
        (f"{GRASP_EVENTS}.kind", "grasp"), (f"{PREDICTOR_EVENTS}.kind", "predictor"),
        (f"{PREDICTOR_EVENTS}.source", "predictor source"),
    ])
    for key, topic in (("faults", FAULT_EVENTS), ("predictor", PREDICTOR_EVENTS)):
        config[f"RawMessages!{key}"] = {"topicPath": topic, "diffEnabled": False, "diffMethod": "custom",
                                        "diffTopicPath": "", "showFullMessageForDiff": False, "expansion": "all",
                                        "foxglovePanelTitle": f"{topic}: the latest"}
    side = _split(["RosOut!mission", "StateTransitions!events", _split(["RawMessages!faults",
                                                                        "RawMessages!predictor"], "row")], "column")
    tabs = [{"title": "Cell", "layout": {"first": "3D!cell", "second": side, "direction": "row",
                                         "splitPercentage": 60}}]
    for title, streams in TABS:
        parts = []
        for stream in streams:
            plots, flags = _stream_panels(stream, config)
            parts.append({"first": _split(plots, "column", "row", columns=4), "second": flags,
                          "direction": "column", "splitPercentage": 80})
        tabs.append({"title": title, "layout": _split(parts, "row")})
    config["Tab!main"] = {"activeTabIdx": 0, "tabs": tabs}
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": "Tab!main"}


def message_paths(data: dict) -> list[tuple[str, str | None]]:
    """Every ``(topic, field or None)`` a layout's panels read, in the order they name them."""
    out: list[tuple[str, str | None]] = []

    def add(path: str) -> None:
        topic, _, field = path.partition(".")
        if (topic, field or None) not in out:
            out.append((topic, field or None))

    for pid, panel in data["configById"].items():
        kind = pid.split("!", 1)[0]
        if kind == "3D":
            for topic in panel.get("topics", {}):
                add(topic)
        elif kind == "RosOut":
            add(panel["topicToRender"])
        elif kind == "RawMessages":
            add(panel["topicPath"])
        elif kind in ("Plot", "StateTransitions"):
            for p in panel["paths"]:
                add(p["value"])
    return out


def layout_path() -> Path:
    """The shipped layout file."""
    return Path(str(resources.files("logs") / LAYOUT_FILE))


def write(path: Path | None = None) -> Path:
    """Write :func:`layout` as JSON (to the shipped file by default); returns the path."""
    path = path or layout_path()
    path.write_text(json.dumps(layout(), indent=2) + "\n")
    return path


if __name__ == "__main__":
    print(write())
