"""Protobuf wire encoding for the log's hot path, by hand, byte-compatible with the schemas.

The log writes thousands of small messages per wall second; building them through message
objects costs more than the tick (a 16-frame ``foxglove.FrameTransforms`` takes about 96 µs
that way, 13 µs here: ``bench/logging_cost.py``). These encoders write the same wire format from pre-built templates:
the fixed bytes (field tags, lengths, frame names) are laid out once, and each message only
fills in its numbers. Every encoder is checked against the protobuf library's own parser in
the tests (``tests/logs``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FlatEncoder", "TransformsEncoder", "encode_array", "varint"]

_FIXED64 = 1
_VARINT = 0
_LEN = 2


def varint(n: int) -> bytes:
    """Base-128 varint of a non-negative int."""
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _tag(field: int, wire: int) -> bytes:
    return varint(field << 3 | wire)


def _len_field(field: int, payload: bytes) -> bytes:
    return _tag(field, _LEN) + varint(len(payload)) + payload


class FlatEncoder:
    """A message of ``n`` scalar fields numbered 1..n, all ``double`` or all ``bool``.

    Every field is written, zeros included (valid proto3: a parser reads an explicit zero as
    the default). ``encode(value)`` takes any array of ``n`` elements. Up to 15 fields every
    tag is one byte and the numbers are filled into a template with one numpy assignment;
    beyond, the fields are joined one by one (slower, the same format).

    Args:
        n: number of fields (>= 1).
        kind: ``double`` (fixed64) or ``bool`` (varint 0/1).
    """

    def __init__(self, n: int, kind: str) -> None:
        if n < 1:
            raise ValueError(f"a flat message has at least one field, got {n}")
        if kind == "double":
            wire, width, dtype = _FIXED64, 8, "<f8"
        elif kind == "bool":
            wire, width, dtype = _VARINT, 1, "u1"
        else:
            raise ValueError(f"kind must be double or bool, got {kind!r}")
        self.n = n
        self._wire, self._width, self._dtype = wire, width, dtype
        if n > 15:
            self.size = None
            self._tags = [_tag(i + 1, wire) for i in range(n)]
            self.encode = self._encode_long
            return
        self.size = n * (1 + width)
        """Bytes of every message (None beyond 15 fields, where the layout is not one stride)."""
        self._buf = bytearray(self.size)
        self._view = self.lay_out(self._buf, 0)

    def lay_out(self, buffer: bytearray, offset: int) -> np.ndarray | None:
        """Write the message's fixed bytes (the field tags) into ``buffer`` at ``offset`` and
        return the view of its numbers there, to fill in place (``view[:] = value``); None beyond
        15 fields."""
        if self.size is None:
            return None
        stride = 1 + self._width
        for i in range(self.n):
            buffer[offset + i * stride] = (i + 1) << 3 | self._wire
        return np.ndarray((self.n,), dtype=self._dtype, buffer=buffer, offset=offset + 1, strides=(stride,))

    def encode(self, value: np.ndarray) -> bytes:
        self._view[:] = value.reshape(-1)
        return bytes(self._buf)

    def _encode_long(self, value: np.ndarray) -> bytes:
        raw = np.ascontiguousarray(value.reshape(-1), dtype=self._dtype).tobytes()
        w = self._width
        return b"".join(tag + raw[i * w:(i + 1) * w] for i, tag in enumerate(self._tags))


class TransformsEncoder:
    """``foxglove.FrameTransforms`` with one ``FrameTransform`` per frame, all under one parent.

    ``encode(t_ns, poses)`` takes ``poses`` of shape (n, 7): x y z (m) and the quaternion
    qx qy qz qw, in the order of ``frames``; every transform carries the timestamp ``t_ns``.
    """

    # FrameTransform: 1 timestamp, 2 parent_frame_id, 3 child_frame_id, 4 translation (Vector3
    # x y z = fields 1..3), 5 rotation (Quaternion x y z w = fields 1..4). The numbers of one
    # frame are 67 bytes: tag and length of the translation, three tagged doubles, tag and
    # length of the rotation, four tagged doubles.
    _WIDTH = 67

    def __init__(self, frames: tuple[str, ...] | list[str], parent: str = "world") -> None:
        self.frames = tuple(frames)
        n = len(self.frames)
        w = self._WIDTH
        one = (bytes([4 << 3 | _LEN, 27, 0x09]) + bytes(8) + b"\x11" + bytes(8) + b"\x19" + bytes(8)
               + bytes([5 << 3 | _LEN, 36, 0x09]) + bytes(8) + b"\x11" + bytes(8) + b"\x19" + bytes(8) + b"\x21" + bytes(8))
        assert len(one) == w
        self._buf = bytearray(one * n)
        self._trans = np.ndarray((n, 3), dtype="<f8", buffer=self._buf, offset=3, strides=(w, 9))
        self._rot = np.ndarray((n, 4), dtype="<f8", buffer=self._buf, offset=32, strides=(w, 9))
        parent_part = _len_field(2, parent.encode())
        self._ids = [parent_part + _len_field(3, f.encode()) for f in self.frames]
        self._slices = [(len(ids) + w, ids, slice(i * w, (i + 1) * w)) for i, ids in enumerate(self._ids)]
        self._heads: dict[int, list[bytes]] = {}

    def encode(self, t_ns: int, poses: np.ndarray) -> bytes:
        self._trans[:] = poses[:, :3]
        self._rot[:] = poses[:, 3:7]
        raw = bytes(self._buf)
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        ts_body = (b"\x08" + varint(sec) if sec else b"") + (b"\x10" + varint(nsec) if nsec else b"")
        ts = b"\x0a" + bytes((len(ts_body),)) + ts_body
        heads = self._heads.get(len(ts))
        if heads is None:  # the frames' length prefixes for this timestamp length, made once
            heads = self._heads[len(ts)] = [b"\x0a" + varint(fixed + len(ts)) for fixed, _, _ in self._slices]
        return b"".join([head + ts + ids + raw[cut] for head, (_, ids, cut) in zip(heads, self._slices)])


def encode_array(value: np.ndarray) -> bytes:
    """A ``celltwin.Array``: field 1 the values as packed doubles (C order), field 2 the shape
    as packed varints."""
    v = np.asarray(value, dtype="<f8")
    raw = np.ascontiguousarray(v).tobytes()
    shape = b"".join(varint(int(d)) for d in v.shape)
    out = b"\x0a" + varint(len(raw)) + raw
    return out + (b"\x12" + varint(len(shape)) + shape if shape else b"")

