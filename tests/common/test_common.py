"""The shared vocabulary: the stream catalogue's checks, events' canonical bytes, registries."""

import sys

import numpy as np
import pytest

from common.events import Event
from common.registry import Registry
from common.streams import CATALOGUE, IR, WHEEL_CMD, StreamError, stream


def test_in_range_flags_non_finite_and_out_of_range_elements():
    value = np.array([0, 1023, 1024, -1, np.nan, np.inf, 500, 60], dtype=float)
    assert IR.in_range(value).tolist() == [True, True, False, False, False, False, True, True]
    assert WHEEL_CMD.in_range(np.array([127.0, -127.5])).tolist() == [True, False]


def test_check_shape_and_unknown_names_are_stream_errors():
    with pytest.raises(StreamError, match=r"agv/ir: expected shape \(8,\), got \(6,\)"):
        IR.check_shape(np.zeros(6))
    with pytest.raises(StreamError, match="unknown stream 'agv/nose'; streams: arm/wrench"):
        stream("agv/nose")
    with pytest.raises(StreamError, match="no stage 'raw'"):
        IR.topic("raw")
    assert [IR.topic(s) for s in IR.stages] == ["agv/ir/true", "agv/ir/observed", "agv/ir/masked", "agv/ir/flags",
                                                "agv/ir/expected", "agv/ir/expected_std"]
    with pytest.raises(StreamError, match="no stage 'expected'"):
        WHEEL_CMD.topic("expected")  # only a sensor a unit can predict has them


def test_every_stream_has_one_range_and_one_name_per_element():
    for name, s in CATALOGUE.items():
        assert s.name == name and len(s.channels) == s.size == len(s.low)
        assert all(lo < hi for lo, hi in zip(s.low, s.high))


def test_event_bytes_are_canonical_whatever_the_number_types():
    a = Event("faults/events", 5, "fault_start", "f", {"indices": np.array([2, 3]), "x": np.float64(0.5), "n": np.nan})
    b = Event("faults/events", 5, "fault_start", "f", {"x": 0.5, "n": float("nan"), "indices": [2, 3]})
    assert a.to_json() == b.to_json() == b'{"data":{"indices":[2,3],"n":"nan","x":0.5},"kind":"fault_start","source":"f","t_ns":5}'


def test_a_registry_refuses_a_second_item_under_one_name_and_lists_what_it_has():
    reg = Registry("widget")
    reg.register("b")(1)
    reg.add("a", 2)
    assert list(reg) == ["b", "a"] and reg.require("a") == "a"
    with pytest.raises(ValueError, match="widget 'a' is registered twice"):
        reg.add("a", 3)
    with pytest.raises(ValueError, match=r"widget 'c' is not available \(widgets: a, b\)"):
        reg.require("c")


def test_a_declared_entry_is_known_at_once_and_imported_on_its_first_lookup(tmp_path, monkeypatch):
    """An entry declared by ``module:attribute`` is listed and required without its module; the
    first lookup imports it, whose own ``@register`` under the name fills the entry."""
    reg = Registry("widget")
    (tmp_path / "widget_maker.py").write_text(
        "import sys\n"
        "reg = sys.modules['__registry_under_test__']\n"
        "@reg.register('made')\n"
        "def make():\n"
        "    return 'made'\n"
        "def other():\n"
        "    return 'other'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(sys.modules, "__registry_under_test__", reg)
    monkeypatch.delitem(sys.modules, "widget_maker", raising=False)
    reg.add("a", 1)
    reg.declare("made", "widget_maker:make")
    reg.declare("plain", "widget_maker:other")
    assert list(reg) == ["a", "made", "plain"] and reg.require("made") == "made" and "plain" in reg
    assert "widget_maker" not in sys.modules
    assert reg["made"]() == "made" and "widget_maker" in sys.modules
    assert reg.get("plain")() == "other" and dict(reg) == {"a": 1, "made": reg["made"], "plain": reg["plain"]}
    with pytest.raises(ValueError, match="widget 'made' is registered twice"):
        reg.add("made", lambda: None)  # only the declared item may fill the entry
    with pytest.raises(ValueError, match="widget 'a' is registered twice"):
        reg.declare("a", "widget_maker:other")
    with pytest.raises(ValueError, match="not a 'module:attribute' path"):
        reg.declare("b", "widget_maker.other")
