"""The log's topics and schemas, declared in one place.

Every topic of a celltwin MCAP file, with its schema and message encoding:

- each stream stage of the catalogue (``agv/ir/true``, ``.../observed``, ``.../masked``,
  ``.../flags``): protobuf, one message per stream (``celltwin.streams.AgvIr``) whose fields
  are the stream's channels in order (``double``; ``bool`` for the flags stage,
  ``celltwin.streams.AgvIrFlags``); the channel's metadata carries the catalogue entry (unit,
  shape, frame, channels, period, valid range, description);
- the event topics of :data:`common.streams.EVENT_TOPICS` but the mission's: JSON with a
  JSON Schema, the event's canonical bytes (:meth:`common.events.Event.to_json`);
- :data:`common.streams.MISSION_EVENTS`: ``foxglove.Log`` (``name`` the source, ``message``
  the kind and the data as JSON), so the run's own steps show in Foxglove's Log panel;
- :data:`TF`: ``foxglove.FrameTransforms``, the poses of the robots' and bodies' frames;
- :data:`SCENE`: ``foxglove.SceneUpdate``, the cell's bodies attached to those frames;
- :data:`IR_RAYS`: ``foxglove.SceneUpdate``, the AGV's IR rays at every reading, coloured by
  whether each sensor is flagged and whether a fault is on it (:mod:`logs.scene`).

What the Twin hands the sink for poses is :data:`POSES`, an (n, 7) array per sample, whose
rows are named by the scene event (see :mod:`cell.poses`).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2
from mcap_protobuf.schema import build_file_descriptor_set

from common.streams import CATALOGUE, EVENT_TOPICS, MISSION_EVENTS, Stream

__all__ = [
    "ARRAY_SCHEMA",
    "EVENT_SCHEMA",
    "IR_RAYS",
    "POSES",
    "SCENE",
    "SCENE_KIND",
    "TF",
    "TopicSpec",
    "array_topic",
    "event_topics",
    "field_names",
    "foxglove_schema",
    "stream_schema",
    "stream_topics",
]

POSES = "cell/poses"
"""What the pose probe writes to the sink: (n, 7) poses (x y z m, qx qy qz qw) of the scene's frames."""
TF = "cell/tf"
"""Log topic of the frames' poses (``foxglove.FrameTransforms``)."""
SCENE = "cell/scene"
"""Log topic of the cell's bodies (``foxglove.SceneUpdate``)."""
IR_RAYS = "cell/ir_rays"
"""Log topic of the AGV's IR rays, one ``foxglove.SceneUpdate`` per IR reading."""
SCENE_KIND = "scene"
"""Kind of the mission event that describes the scene (frames and bodies) at the start of a run."""
WORLD_FRAME = "world"

EVENT_SCHEMA = {
    "title": "celltwin.Event",
    "description": "An event of a celltwin run: what happened (kind), who caused it (source), and its data.",
    "type": "object",
    "properties": {
        "t_ns": {"type": "integer", "description": "simulated time (ns)"},
        "kind": {"type": "string"},
        "source": {"type": "string"},
        "data": {"type": "object"},
    },
    "required": ["t_ns", "kind", "source", "data"],
    "additionalProperties": False,
}
"""JSON Schema of the event topics (the canonical JSON of :class:`common.events.Event`)."""


@dataclass(frozen=True)
class TopicSpec:
    """One log topic: its schema and how its messages are encoded.

    Attributes:
        topic: the topic name.
        schema_name: schema name (a protobuf message's full name, or the JSON Schema's title).
        schema_encoding: ``protobuf`` or ``jsonschema``.
        schema_data: a serialised ``FileDescriptorSet``, or the JSON Schema's bytes.
        message_encoding: ``protobuf`` or ``json``.
        metadata: the channel's metadata (strings).
    """

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    metadata: dict[str, str]


def _message_name(stream: Stream, flags: bool) -> str:
    base = "".join(part.capitalize() for part in stream.name.replace("/", "_").split("_"))
    return base + ("Flags" if flags else "")


def field_names(stream: Stream) -> list[str]:
    """The protobuf field name of each channel: the channel's name where it is an identifier,
    otherwise the name with every other character replaced by ``_`` (``c`` before a leading digit),
    numbered if two collide."""
    out: list[str] = []
    for i, channel in enumerate(stream.channels):
        name = re.sub(r"\W", "_", channel)
        if not name or name[0].isdigit():
            name = "c" + name
        if name in out:
            name = f"{name}_{i}"
        out.append(name)
    return out


def stream_schema(stream: Stream, flags: bool) -> tuple[str, bytes]:
    """(full name, serialised FileDescriptorSet) of a stream's message: one field per channel,
    numbered from 1, ``double`` (``bool`` for the flags stage)."""
    name = _message_name(stream, flags)
    file = descriptor_pb2.FileDescriptorProto(name=f"celltwin/streams/{name}.proto", package="celltwin.streams",
                                              syntax="proto3")
    message = file.message_type.add(name=name)
    kind = descriptor_pb2.FieldDescriptorProto.TYPE_BOOL if flags else descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
    for i, field in enumerate(field_names(stream), start=1):
        message.field.add(name=field, number=i, type=kind, label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    fds = descriptor_pb2.FileDescriptorSet(file=[file])
    return f"celltwin.streams.{name}", fds.SerializeToString()


def _stream_metadata(stream: Stream, stage: str) -> dict[str, str]:
    return {
        "stream": stream.name,
        "stage": stage,
        "kind": stream.kind,
        "unit": "true/false" if stage == "flags" else stream.unit,
        "shape": json.dumps(list(stream.shape)),
        "channels": json.dumps(list(stream.channels)),
        "fields": json.dumps(field_names(stream)),
        "frame": stream.frame,
        "period_ms": repr(stream.period_ms),
        "low": json.dumps(list(stream.low)),
        "high": json.dumps(list(stream.high)),
        "description": stream.description,
    }


def stream_topics() -> dict[str, TopicSpec]:
    """Every stage topic of every catalogue stream, by topic."""
    out = {}
    for stream in CATALOGUE.values():
        for stage in stream.stages:
            flags = stage == "flags"
            name, data = stream_schema(stream, flags)
            topic = stream.topic(stage)
            out[topic] = TopicSpec(topic, name, "protobuf", data, "protobuf", _stream_metadata(stream, stage))
    return out


ARRAY_SCHEMA = "celltwin.Array"
"""Schema of a value on a topic the catalogue does not declare: ``values`` (packed doubles, in
C order) and ``shape``."""


def array_topic(topic: str, value_shape: tuple[int, ...]) -> TopicSpec:
    """A topic outside the catalogue (a new stage, a new stream not declared yet): logged as
    :data:`ARRAY_SCHEMA` rather than refused, so a run is not stopped by its log."""
    file = descriptor_pb2.FileDescriptorProto(name="celltwin/Array.proto", package="celltwin", syntax="proto3")
    message = file.message_type.add(name="Array")
    repeated = descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED
    message.field.add(name="values", number=1, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE, label=repeated)
    message.field.add(name="shape", number=2, type=descriptor_pb2.FieldDescriptorProto.TYPE_UINT32, label=repeated)
    data = descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString()
    return TopicSpec(topic, ARRAY_SCHEMA, "protobuf", data, "protobuf",
                     {"content": "a value on a topic the catalogue does not declare",
                      "shape": json.dumps(list(value_shape))})


def foxglove_schema(message_class) -> tuple[str, bytes]:
    """(full name, serialised FileDescriptorSet) of one of Foxglove's well-known schemas."""
    return message_class.DESCRIPTOR.full_name, build_file_descriptor_set(message_class).SerializeToString()


def event_topics() -> dict[str, TopicSpec]:
    """The event topics, the pose topic and the scene topics, by topic."""
    schema = json.dumps(EVENT_SCHEMA, sort_keys=True).encode()
    out = {}
    for topic in EVENT_TOPICS:
        if topic == MISSION_EVENTS:
            name, data = foxglove_schema(Log)
            out[topic] = TopicSpec(topic, name, "protobuf", data, "protobuf", {"content": "mission events"})
        else:
            out[topic] = TopicSpec(topic, EVENT_SCHEMA["title"], "jsonschema", schema, "json", {"content": "events"})
    name, data = foxglove_schema(FrameTransforms)
    out[TF] = TopicSpec(TF, name, "protobuf", data, "protobuf", {"content": "frame poses", "parent": WORLD_FRAME})
    name, data = foxglove_schema(SceneUpdate)
    out[SCENE] = TopicSpec(SCENE, name, "protobuf", data, "protobuf", {"content": "cell bodies"})
    out[IR_RAYS] = TopicSpec(IR_RAYS, name, "protobuf", data, "protobuf",
                             {"content": "IR rays: green ok, amber flagged, blue faulted and flagged, "
                                         "red faulted and not flagged"})
    return out
