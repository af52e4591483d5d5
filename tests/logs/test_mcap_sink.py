"""The MCAP sink: a run's records round-trip through the file; the file reads with the schemas it
carries alone (protobuf descriptors, Foxglove's definitions, JSON Schema) and mcap's plain reader;
chunks cover at most one simulated second; metadata, attachment and digest."""

import json

import numpy as np
import pytest
import yaml
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader

from common.events import Event
from common.streams import CATALOGUE, ENCODERS, EVENT_TOPICS, FAULT_EVENTS, IR, MISSION_EVENTS, STAGES
from logs.mcap_sink import McapSink
from logs.reader import open_log
from logs.sink import SINKS, DigestSink, RunInfo, TeeSink
from logs.topics import IR_RAYS, POSES, SCENE, TF
from missions.runner import mission_yaml


def _plain(path):
    """Every message of the file as (schema, channel, message), read with mcap's plain reader."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        return list(reader.iter_messages(log_time_order=False)), reader.get_summary(), \
            {m.name: m.metadata for m in reader.iter_metadata()}, list(reader.iter_attachments())


def _classes(schema):
    pool = descriptor_pool.DescriptorPool()
    files = {fd.name: fd for fd in FileDescriptorSet.FromString(schema.data).file}
    added = set()

    def add(name):
        if name in added:
            return
        for dep in files[name].dependency:
            add(dep)
        pool.Add(files[name])
        added.add(name)

    for name in files:
        add(name)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def test_the_mcap_sink_is_registered():
    assert isinstance(SINKS["mcap"]("x.mcap"), McapSink)


def test_every_value_and_event_reads_back_with_the_files_own_schemas(small_run):
    """Independent of the writer and of any generated code: every protobuf message, Foxglove's
    included (frame transforms, the scene with its embedded models, the IR rays, the Log of the
    mission events), decoded with a class built from the FileDescriptorSet stored in the file,
    as Foxglove decodes it; events with plain JSON against their JSON Schema."""
    messages, summary, _, _ = _plain(small_run.path)
    classes = {}
    got_values, got_events, tf, scenes, rays = [], [], [], [], []
    for schema, channel, message in messages:
        topic = channel.topic
        if schema.encoding == "protobuf":
            assert channel.message_encoding == "protobuf"
            cls = classes.get(schema.id) or classes.setdefault(schema.id, _classes(schema))
            msg = cls.FromString(message.data)
            assert not len(UnknownFieldSet(msg)), f"{topic}: fields the schema does not declare"
        if topic == TF:
            assert schema.name == "foxglove.FrameTransforms"
            tf.append((message.log_time, msg))
        elif topic == SCENE:
            assert schema.name == "foxglove.SceneUpdate"
            scenes.append(msg)
        elif topic == IR_RAYS:
            assert schema.name == "foxglove.SceneUpdate"
            rays.append((message.log_time, msg))
        elif topic == MISSION_EVENTS:
            assert schema.name == "foxglove.Log"
            kind, _, data = msg.message.partition(" ")
            assert msg.timestamp.seconds * 10**9 + msg.timestamp.nanos == message.log_time
            got_events.append((topic, message.log_time, kind, msg.name, json.loads(data)))
        elif topic in EVENT_TOPICS:
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            required = json.loads(schema.data)["required"]
            event = json.loads(message.data)
            assert set(required) <= set(event)
            got_events.append((topic, event["t_ns"], event["kind"], event["source"], event["data"]))
        else:
            channels = json.loads(channel.metadata["fields"])
            got_values.append((topic, message.log_time, [getattr(msg, c) for c in channels]))
        assert message.log_time == message.publish_time
    rec = small_run.recording
    want_values = [(t, ns, v.reshape(-1).tolist()) for t, ns, v in rec.values if t != POSES]
    assert got_values == want_values
    want_events = [(e.topic, e.t_ns, e.kind, e.source, e.as_dict()["data"]) for e in rec.events]
    assert got_events == want_events
    assert any(e[0] == FAULT_EVENTS and e[2] == "fault_start" for e in got_events)
    # poses: one FrameTransforms per sample, the scene once, with the cell's bodies
    poses = [(ns, v) for t, ns, v in rec.values if t == POSES]
    assert len(tf) == len(poses) > 2
    for (ns, msg), (want_ns, value) in zip(tf, poses):
        assert ns == want_ns
        assert [[t.translation.x, t.translation.y, t.translation.z, t.rotation.x, t.rotation.y, t.rotation.z,
                 t.rotation.w] for t in msg.transforms] == value.tolist()
    assert len(scenes) == 1
    ids = {e.id for e in scenes[0].entities}
    assert {"table", "parts/block1", "walls/0", "agv", "arm", "arm/panda_hand", "agv/desired_path"} <= ids
    frames = {t.child_frame_id for t in tf[0][1].transforms}
    assert all(e.frame_id in frames | {"world"} for e in scenes[0].entities)
    # the arm's links are its own meshes, embedded as GLB (spheres only for the fingers' pads)
    arm = [e for e in scenes[0].entities if e.id == "arm" or e.id.startswith("arm/")]
    models = [m for e in arm for m in e.models]
    assert len(models) == 11 and {e.id for e in arm if e.spheres} <= {"arm/panda_leftfinger", "arm/panda_rightfinger"}
    for m in models:
        assert m.media_type == "model/gltf-binary" and m.data[:4] == b"glTF" and not m.url
    # the IR rays: one SceneUpdate per IR reading, a line per sensor in the AGV's frame
    ir_times = [ns for t, ns, _ in rec.values if t == IR.topic("flags")]
    assert [ns for ns, _ in rays] == ir_times
    (entity,) = rays[0][1].entities
    assert entity.frame_id == "agv" and len(entity.lines) == 8 and all(len(line.points) == 2 for line in entity.lines)


def test_stream_channels_carry_the_catalogue(small_run):
    _, summary, _, _ = _plain(small_run.path)
    by_topic = {c.topic: c for c in summary.channels.values()}
    ir = by_topic[IR.topic("observed")].metadata
    assert ir["unit"] == IR.unit and json.loads(ir["channels"]) == list(IR.channels)
    assert json.loads(ir["shape"]) == [8] and ir["stage"] == "observed" and ir["stream"] == IR.name
    # every stage of every stream, and the expected IR readings of the AGV, which localises by default
    expected = {s.topic(stage) for s in CATALOGUE.values() for stage in STAGES}
    assert expected <= set(by_topic) and {IR.topic("expected"), IR.topic("expected_std")} <= set(by_topic)


def test_metadata_attachment_and_digest(small_run):
    _, summary, metadata, attachments = _plain(small_run.path)
    run, result = metadata["run"], metadata["result"]
    assert run["mission"] == "small" and run["seed"] == "5"
    assert json.loads(run["versions"])["mcap"] != "not installed"
    assert result["digest"] == small_run.summary.digest
    assert result["status"] == small_run.summary.status
    assert int(result["records"]) == small_run.summary.records
    (mission,) = [a for a in attachments if a.name == "mission.yaml"]
    placeless = small_run.mission.model_copy(update={"log": small_run.mission.log.model_copy(update={"path": None})})
    assert small_run.mission.log.path is not None
    assert mission.data.decode() == mission_yaml(placeless), "the mission as it ran, its log's path left out"
    assert yaml.safe_load(mission.data)["seed"] == 5


def test_the_recorded_mission_leaves_out_only_the_log_path():
    from logs.mcap_sink import placeless_mission

    text = "name: m\nlog:\n  sink: mcap\n  path: /some/where/long name.mcap\ntimeline: []\n"
    assert placeless_mission(text) == "name: m\nlog:\n  sink: mcap\n  path: null\ntimeline: []\n"
    assert placeless_mission("name: m\nlog:\n  sink: none\n  path: null\n") == "name: m\nlog:\n  sink: none\n  path: null\n"
    assert placeless_mission("name: m\n") == "name: m\n"


def test_chunks_cover_at_most_one_simulated_second(small_run):
    _, summary, _, _ = _plain(small_run.path)
    chunks = summary.chunk_indexes
    assert len(chunks) >= 3, "2.5 s of simulated time make at least three chunks"
    for c in chunks:
        assert c.compression == "zstd"
        assert c.message_start_time // 10**9 == c.message_end_time // 10**9, "a chunk stays inside one second"


def test_the_fast_message_path_writes_what_mcaps_writer_writes(tmp_path):
    paths = []
    for fast in (True, False):
        rng = np.random.default_rng(0)
        sink = McapSink(tmp_path / f"{fast}.mcap", fast=fast)
        sink.open(RunInfo("m", 1, 1000, "name: m\n", {"x": "1"}))
        for i in range(3000):
            t = i * 7_000_000
            sink.write(IR.topic(("true", "observed", "masked")[i % 3]), t, rng.normal(size=8))
            sink.write(IR.topic("flags"), t, rng.random(8) < 0.3)
            sink.write(ENCODERS.topic("observed"), t, rng.normal(size=2))
            if i % 500 == 0:
                sink.event(Event(FAULT_EVENTS, t, "fault_start", "f", {"i": i}))
        sink.close("completed")
        paths.append(sink.path)
    assert sink._fast is None
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_an_event_is_encoded_once_for_the_digest_and_the_log_and_each_keeps_its_own(tmp_path):
    """The log takes an event's JSON from the digest beside it in the tee; an event the digest
    did not take last (the digest after the log in the tee) is encoded afresh."""
    one = Event(FAULT_EVENTS, 5, "fault_start", "f", {"indices": np.array([1, 2]), "x": 0.5})
    two = Event(FAULT_EVENTS, 6, "fault_end", "f", {"failed_values": 3})
    digest = DigestSink()
    digest.event(one)
    assert digest.event_json(one) == one.to_json() and digest.event_json(two) == two.to_json()
    for order in ("digest first", "log first"):
        log, digest = McapSink(tmp_path / f"{order}.mcap"), DigestSink()
        tee = TeeSink(digest, log) if order == "digest first" else TeeSink(log, digest)
        tee.open(RunInfo("m", 1, 1000))
        for event in (one, two, one):
            tee.event(event)
        tee.close("completed")
        events = [(e.kind, e.data) for e in open_log(log.path).events(FAULT_EVENTS)]
        start = ("fault_start", {"indices": [1, 2], "x": 0.5})
        assert events == [start, start, ("fault_end", {"failed_values": 3})], order  # in log time order


def test_a_closed_log_reads_back_through_the_reader(small_run):
    log = open_log(small_run.path)
    info = log.info()
    assert info.metadata["result"]["status"] == small_run.summary.status
    t, values = log.stream(IR.topic("observed"))
    want = [(ns, v) for topic, ns, v in small_run.recording.values if topic == IR.topic("observed")]
    assert t.tolist() == [ns for ns, _ in want]
    assert np.array_equal(values, np.array([v for _, v in want]))
    flags_t, flags = log.stream(IR.topic("flags"))
    assert flags.dtype == bool and flags.shape == (len(t), 8)
    assert log.scene()["frames"][0] and len(log.poses()[1]) == len(log.scene()["frames"])


def test_topics_outside_the_catalogue_are_kept_not_refused(tmp_path):
    sink = McapSink(tmp_path / "x.mcap")
    sink.open(RunInfo("m", 1, 1000))
    value = np.arange(6.0).reshape(2, 3)
    sink.write("agv/lidar/true", 5, value)
    sink.event(Event("cell/notes", 6, "note", "me", {"a": 1}))
    with pytest.raises(ValueError, match="before the scene"):
        sink.write(POSES, 0, np.zeros((1, 7)))
    sink.close("error")
    log = open_log(tmp_path / "x.mcap")
    assert log.info().metadata["result"]["status"] == "error"
    t, got = log.stream("agv/lidar/true")
    assert t.tolist() == [5] and got.tolist() == [value.reshape(-1).tolist()]
    assert [(e.kind, e.data) for e in log.events("cell/notes")] == [("note", {"a": 1})]
