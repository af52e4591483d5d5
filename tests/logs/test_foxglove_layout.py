"""The shipped Foxglove layout is valid JSON, is what the catalogue gives, and names only topics
and message paths that bundled missions' logs have, so it cannot drift from the log."""

import json

import pytest
import yaml
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader

from logs.layout import layout, layout_path, message_paths
from missions.files import bundled
from missions.runner import run_mission
from missions.schema import Mission

RUNS = {"shift": 2.0, "service_ir": 1.0, "grasp_campaign": 1.5}
"""Bundled missions run short for the check (s simulated): shift has every fault kind and the
service's verdicts within 2 s; service_ir localises the AGV (the IR ring's expected readings);
grasp_campaign stages its first grasp outcome at about 1 s."""


@pytest.fixture(scope="module")
def fields(tmp_path_factory) -> dict[str, set[str]]:
    """Topic -> the fields its messages have, over the short runs of :data:`RUNS`: a protobuf
    message's fields from the schema stored in the file, a JSON event's keys."""
    out: dict[str, set[str]] = {}
    for name, seconds in RUNS.items():
        path = tmp_path_factory.mktemp("layout") / f"{name}.mcap"
        data = yaml.safe_load(bundled(name).read_text())
        run_mission(Mission.model_validate({**data, "max_duration_s": seconds, "log": {"sink": "mcap", "path": str(path)}}))
        with open(path, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages():
                if channel.topic in out:
                    continue
                if schema.encoding == "protobuf":
                    pool = descriptor_pool.DescriptorPool()
                    for fd in FileDescriptorSet.FromString(schema.data).file:
                        pool.Add(fd)
                    descriptor = pool.FindMessageTypeByName(schema.name)
                    message_factory.GetMessageClass(descriptor).FromString(message.data)
                    out[channel.topic] = {f.name for f in descriptor.fields}
                else:
                    out[channel.topic] = set(json.loads(message.data))
    return out


def test_the_shipped_layout_is_json_and_what_the_catalogue_gives():
    text = layout_path().read_text()
    assert json.loads(text) == layout(), "logs/foxglove_layout.json is stale: python -m logs.layout rewrites it"


def test_every_panel_is_placed_and_every_placed_panel_configured():
    data = layout()
    config = data["configById"]

    def leaves(node):
        if isinstance(node, str):
            yield node
            if node.startswith("Tab!"):
                for tab in config[node]["tabs"]:
                    yield from leaves(tab["layout"])
        else:
            assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
            yield from leaves(node["first"])
            yield from leaves(node["second"])

    placed = list(leaves(data["layout"]))
    assert sorted(placed) == sorted(config), "each panel once in the tree, none configured and left out"
    kinds = {pid.split("!")[0] for pid in config}
    assert kinds == {"3D", "RosOut", "StateTransitions", "RawMessages", "Plot", "Tab"}


def test_every_topic_and_message_path_is_in_a_bundled_missions_log(fields):
    paths = message_paths(layout())
    assert ("cell/scene", None) in paths and ("cell/ir_rays", None) in paths and ("mission/events", None) in paths
    assert ("agv/ir/flags", "ir0") in paths and ("faults/events", "kind") in paths
    missing = [f"{topic}.{field}" if field else topic for topic, field in paths
               if topic not in fields or (field is not None and field not in fields[topic])]
    assert not missing, f"the layout names what the logs do not have: {missing}"
