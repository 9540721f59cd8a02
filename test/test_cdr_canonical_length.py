"""The recorder's cheap canonical-length walk (clhbvs_ros.lib.cdr) against rosbags.

Every message type of the ROS 2 Jazzy typestore, with random contents (empty and non-empty
sequences, strings of every length mod 4): the walk gives exactly the length of the bytes
rosbags writes, the same length with 1-8 stray trailing bytes, and None one byte short or
big-endian. rclpy's own serialize_message of a JointState with empty arrays (what a
publisher of serialized messages sends) has stray trailing bytes that rosbags rejects; cut
at the walk's length, they decode to the message.
"""

import random

import numpy as np
from rosbags.typesys import get_typestore, Stores

from clhbvs_ros.lib.cdr import canonical_length

TS = get_typestore(Stores.ROS2_JAZZY)
_NP = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
       "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
       "uint32": np.uint32, "float32": np.float32, "int64": np.int64, "uint64": np.uint64,
       "float64": np.float64}


def _value(r, desc):
    kind = int(desc[0])
    if kind == 1:
        name = desc[1][0]
        if name == "string":
            return "".join(r.choice("ab/_x") for _ in range(r.randint(0, 7)))
        if name == "bool":
            return bool(r.randint(0, 1))
        return r.random() if name.startswith("float") else r.randint(0, 100)
    if kind == 2:
        m = TS.get_msgdef(desc[1])
        return m.cls(*[_value(r, d) for _, d in m.fields])
    sub, n = desc[1] if kind == 3 else (desc[1][0], r.choice([0, 0, 1, 2, 3]))
    if int(sub[0]) == 1 and sub[1][0] != "string":
        return np.array([_value(r, sub) for _ in range(n)], dtype=_NP[sub[1][0]])
    return [_value(r, sub) for _ in range(n)]


def test_check_accepts_exactly_the_bytes_rosbags_writes_for_every_jazzy_type():
    r = random.Random(1)
    checked = 0
    for typename in sorted(TS.fielddefs):
        length = canonical_length(TS, typename)
        assert length is not None, typename
        m = TS.get_msgdef(typename)
        for _ in range(12):
            raw = bytes(TS.serialize_cdr(m.cls(*[_value(r, d) for _, d in m.fields]),
                                         typename))
            assert length(raw) == len(raw), (typename, raw.hex())
            for k in range(1, 9):
                assert length(raw + bytes(k)) == len(raw), (typename, k)
            assert length(raw[:-1]) is None, typename
            assert length(raw[:1] + b"\x00" + raw[2:]) is None, typename      # big-endian
            checked += 1
    assert checked >= 12 * 150, checked


def test_rclpy_serialize_message_of_empty_arrays_is_cut_to_bytes_that_decode():
    import pytest
    from rclpy.serialization import serialize_message
    from rosbags.serde import SerdeError
    from sensor_msgs.msg import JointState
    name = "sensor_msgs/msg/JointState"
    length = canonical_length(TS, name)
    msg = JointState()
    msg.name = ["a", "bb"]
    msg.position = [1.0, 2.0]                      # velocity, effort empty
    raw = serialize_message(msg)
    with pytest.raises(SerdeError):                # > 3 stray bytes: rosbags rejects them
        TS.deserialize_cdr(raw, name)
    n = length(raw)
    assert n < len(raw)
    back = TS.deserialize_cdr(raw[:n], name)
    assert list(back.name) == ["a", "bb"] and list(back.position) == [1.0, 2.0]
    assert len(back.velocity) == 0 and len(back.effort) == 0
    assert len(TS.serialize_cdr(back, name)) == n   # (rclpy leaves its padding bytes unset)
    full = JointState(name=["a"], position=[1.0], velocity=[2.0], effort=[3.0])
    assert length(serialize_message(full)) == len(serialize_message(full))
