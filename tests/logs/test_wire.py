"""The hand-made protobuf encoders give what the protobuf library parses back exactly."""

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet

from common.streams import CATALOGUE
from logs.topics import stream_schema
from logs.wire import FlatEncoder, TransformsEncoder


def _message_class(stream, flags):
    name, data = stream_schema(stream, flags)
    pool = descriptor_pool.DescriptorPool()
    for fd in FileDescriptorSet.FromString(data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


@pytest.mark.parametrize("name", sorted(CATALOGUE))
def test_stream_values_and_flags_parse_back(name):
    s = CATALOGUE[name]
    rng = np.random.default_rng(1)
    value = rng.normal(0, 1e3, s.size)
    value[0] = 0.0  # an explicit zero reads back as zero
    msg = _message_class(s, False).FromString(FlatEncoder(s.size, "double").encode(value))
    assert [getattr(msg, c) for c in s.channels] == value.tolist()
    flags = rng.random(s.size) < 0.5
    msg = _message_class(s, True).FromString(FlatEncoder(s.size, "bool").encode(flags))
    assert [getattr(msg, c) for c in s.channels] == flags.tolist()


@pytest.mark.parametrize("t_ns", [0, 7, 999_999_999, 1_000_000_000, 3_500_000_001, 200 * 10**9 + 5])
def test_frame_transforms_parse_back(t_ns):
    frames = ["agv", "arm/panda_link1", "parts/a-much-longer-frame-name-than-the-others"]
    poses = np.random.default_rng(2).normal(size=(3, 7))
    msg = FrameTransforms.FromString(TransformsEncoder(frames).encode(t_ns, poses))
    assert [t.child_frame_id for t in msg.transforms] == frames
    for tr, row in zip(msg.transforms, poses):
        assert tr.parent_frame_id == "world"
        assert tr.timestamp.ToNanoseconds() == t_ns
        got = [tr.translation.x, tr.translation.y, tr.translation.z, tr.rotation.x, tr.rotation.y, tr.rotation.z,
               tr.rotation.w]
        assert got == row.tolist()


def test_long_streams_and_odd_channel_names_encode_too():
    """A stream of more than 15 channels (two-byte tags) with names that are not identifiers."""
    from common.streams import Stream

    s = Stream(name="cell/long", kind="sensor", shape=(20,), unit="u", frame="f", period_ms=10.0,
               low=(0.0,) * 20, high=(1.0,) * 20, channels=tuple(f"{i}-x" for i in range(19)) + ("0-x",),
               description="d")
    value = np.linspace(-1, 1, 20)
    msg = _message_class(s, False).FromString(FlatEncoder(20, "double").encode(value))
    fields = [f.name for f in msg.DESCRIPTOR.fields]
    assert fields[0] == "c0_x" and len(set(fields)) == 20
    assert [getattr(msg, f) for f in fields] == value.tolist()
    flags = value > 0
    msg = _message_class(s, True).FromString(FlatEncoder(20, "bool").encode(flags))
    assert [getattr(msg, f) for f in fields] == flags.tolist()

