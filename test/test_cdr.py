"""The controller's direct CDR path against rclpy's own serialisation."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from clhbvs_ros.lib.cdr import (CdrError, decode_names, float64_multiarray, is_little_endian,
                                parse_joint_state, parse_stamp)


def _joint_state(rng, n_names, frame_id, n_pos, n_vel, n_eff):
    m = JointState()
    m.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    m.header.stamp.nanosec = int(rng.integers(0, 10**9))
    m.header.frame_id = frame_id
    m.name = [f"fr3_joint{i}" + "x" * int(rng.integers(0, 5)) for i in range(n_names)]
    m.position = rng.normal(size=n_pos).tolist()
    m.velocity = rng.normal(size=n_vel).tolist()
    m.effort = rng.normal(size=n_eff).tolist()
    return m


@pytest.mark.parametrize("frame_id", ["", "a", "base", "panda_link0_long_name"])
def test_parse_joint_state_matches_rclpy(frame_id):
    rng = np.random.default_rng(len(frame_id))
    for n_names, n_pos, n_vel, n_eff in ((7, 7, 7, 7), (9, 9, 9, 0), (7, 7, 0, 0),
                                         (0, 0, 0, 0), (3, 5, 2, 1)):
        m = _joint_state(rng, n_names, frame_id, n_pos, n_vel, n_eff)
        buf = serialize_message(m)
        sec, nsec, blob, pos, vel = parse_joint_state(buf)
        assert (sec, nsec) == (m.header.stamp.sec, m.header.stamp.nanosec)
        assert parse_stamp(buf) == (sec, nsec)
        assert decode_names(blob, is_little_endian(buf)) == list(m.name)
        np.testing.assert_array_equal(pos, np.array(m.position))
        np.testing.assert_array_equal(vel, np.array(m.velocity))


def test_float64_multiarray_deserializes_with_rclpy():
    for n in (7, 1, 0):
        values = np.arange(n) * 1.5 - 3.0
        msg = deserialize_message(float64_multiarray(values), Float64MultiArray)
        assert list(msg.data) == values.tolist()
        assert list(msg.layout.dim) == [] and msg.layout.data_offset == 0


def test_bad_buffers_raise_a_clear_error():
    m = _joint_state(np.random.default_rng(0), 7, "base", 7, 7, 7)
    buf = serialize_message(m)
    for cut in (0, 3, 10, 40, 150, len(buf) - 70):      # (effort is not read)
        with pytest.raises(CdrError):
            parse_joint_state(buf[:cut])
    with pytest.raises(CdrError, match="encapsulation"):
        parse_joint_state(b"\x07\x07" + buf[2:])
    with pytest.raises(CdrError, match="truncated"):
        parse_stamp(buf[:8])
    bad = bytearray(buf)
    bad[24:28] = (10**6).to_bytes(4, "little")   # the name count (after "base\\0" + padding)
    with pytest.raises(CdrError):
        parse_joint_state(bytes(bad))


def test_joint_state_serializer_and_clock_deserialize_with_rclpy():
    from rosgraph_msgs.msg import Clock
    from clhbvs_ros.lib.cdr import clock, JointStateSerializer
    rng = np.random.default_rng(5)
    for frame_id, names in (("", [f"panda_joint{i}" for i in range(1, 8)]),
                            ("base_link", ["a", "bb", "ccc"]), ("x", [])):
        ser = JointStateSerializer(names, frame_id)
        n = len(names)
        q, dq, eff = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
        msg = deserialize_message(ser.serialize(12, 345, q, dq, eff), JointState)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345)
        assert msg.header.frame_id == frame_id and list(msg.name) == names
        assert list(msg.position) == q.tolist() and list(msg.velocity) == dq.tolist()
        assert list(msg.effort) == eff.tolist()
    c = deserialize_message(clock(7, 8), Clock)
    assert (c.clock.sec, c.clock.nanosec) == (7, 8)


def test_parse_float64_multiarray_matches_rclpy():
    from std_msgs.msg import MultiArrayDimension
    from clhbvs_ros.lib.cdr import parse_float64_multiarray
    for dims, n in (([], 7), ([("joints", 7, 7)], 7), ([("a", 2, 6), ("bcd", 3, 3)], 6),
                    ([], 0)):
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label=lab, size=s, stride=st)
                        for lab, s, st in dims]
        m.layout.data_offset = 0
        m.data = (np.arange(n) * 0.25).tolist()
        buf = serialize_message(m)
        np.testing.assert_array_equal(parse_float64_multiarray(buf), np.arange(n) * 0.25)
    with pytest.raises(CdrError):
        parse_float64_multiarray(serialize_message(m)[:6] + b"\x07\x00\x00\x00")


def test_joint_state_reader_equals_parse_joint_state_on_a_changing_stream():
    """The fast path (layout of the last message) gives what the full parse gives."""
    from clhbvs_ros.lib.cdr import JointStateReader
    rng = np.random.default_rng(11)
    reader = JointStateReader()
    layouts = [(7, "", 7, 7, 7), (7, "", 7, 7, 0), (9, "base", 9, 9, 9), (3, "", 5, 2, 1),
               (0, "", 0, 0, 0), (7, "", 7, 0, 7)]
    fast = 0
    for k in range(300):
        n_names, frame_id, n_pos, n_vel, n_eff = layouts[(k // 7) % len(layouts)]
        m = _joint_state(np.random.default_rng(k // 7), n_names, frame_id, n_pos, n_vel,
                         n_eff)                        # the same names for 7 messages
        m.header.stamp.sec, m.header.stamp.nanosec = k, 1000 * k
        m.position = rng.normal(size=n_pos).tolist()
        m.velocity = rng.normal(size=n_vel).tolist()
        buf = serialize_message(m)
        if k % 50 == 49:                                  # not CDR: both refuse it
            with pytest.raises(CdrError):
                reader.read(b"\x07\x07" + buf[2:])
            continue
        fast += reader._fast is not None and len(buf) == reader._fast[0]
        got, want = reader.read(buf), parse_joint_state(buf)
        assert got[:3] == want[:3] == (k, 1000 * k, want[2])
        for a, b in zip(got[3:], want[3:]):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype
    assert fast > 200                                     # the fast path was taken


def test_diagnostics_serializers_deserialize_with_rclpy():
    """Vector3Stamped, PointStamped and the scalars JointState read back exactly by rclpy.

    (Not compared byte for byte with rclpy's own serialisation: that leaves its padding
    bytes uninitialised; ours are zeros.)
    """
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from clhbvs_ros.lib.cdr import JointStateSerializer, Vector3Serializer
    rng = np.random.default_rng(3)
    for frame_id in ("", "a", "panda_link0", "fr3_link0_x"):
        ser = Vector3Serializer(frame_id)
        for kind in (Vector3Stamped, PointStamped):
            x, y, z = rng.normal(size=3).tolist()
            buf = ser.serialize(17, 999999999, x, y, z)
            m = deserialize_message(buf, kind)
            v = m.vector if kind is Vector3Stamped else m.point
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (17, 999999999)
            assert m.header.frame_id == frame_id and (v.x, v.y, v.z) == (x, y, z)
            assert parse_stamp(buf) == (17, 999999999)
    names = ["alpha", "z_hat", "lambda_min", "tick_us"]
    for sizes in ((4, 0, 0), (4, 4, 4), (4, 0, 4)):
        arrays = [rng.normal(size=k) for k in sizes]
        m = deserialize_message(JointStateSerializer(names, "", sizes).serialize(5, 6, *arrays),
                                JointState)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (5, 6)
        assert list(m.name) == names and m.header.frame_id == ""
        for got, want in zip((m.position, m.velocity, m.effort), arrays):
            assert list(got) == want.tolist()
