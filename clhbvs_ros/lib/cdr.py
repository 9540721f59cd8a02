"""CDR, the bytes of ROS 2 messages: every (de)serialisation the package does by hand.

rclpy converts every message between C and Python objects; on the 1 kHz path and for the
camera's images that costs more than the work itself, so the nodes take and publish those
messages as serialized bytes with the code here (plain Python + numpy, no rclpy; the tests
check it against rclpy's own serialisation). Layout: a 4-byte encapsulation header (``00
01``: little-endian CDR, ``00 00``: big-endian) followed by the fields, each aligned to its
size relative to the end of that header. Three parts:

1. ``sensor_msgs/JointState`` in, ``std_msgs/Float64MultiArray`` out: the controller's
   1 kHz path (a bare echo node at 1 kHz, EventsExecutor: round trip p50 0.50 ms with
   message objects, 0.35 ms raw), and :class:`JointSelector`, the one place that maps a
   JointState's names to our joints.
2. ``sensor_msgs/Image`` without copies: rclpy turns an Image's ``data`` into an
   ``array.array`` and back on every publish and take (8.6 ms to serialize a 640x480 rgb8
   image from the message object, 1.5 ms to deserialize it). The bridge publishes each
   frame as bytes built from the rendered pixels (:class:`ImageSerializer`: one copy, into
   the message); feature_node reads the pixels in place (:func:`parse_image`: a view into
   the received bytes).
3. Where a serialized message ends in the canonical CDR rosbags writes
   (:func:`canonical_length`, the recorder). rosbags rejects more than 3 bytes after the end
   of a message; rclpy's ``serialize_message`` sizes its buffer with the type support's
   estimate, which counts the alignment padding of empty sequences, so a message with empty
   arrays gets stray trailing bytes (a JointState with empty arrays: 44 bytes instead of
   36). ``canonical_length(typestore, typename)`` generates, once per type, a function that
   walks the bytes without decoding them (sequence counts and string lengths only, in
   rosbags' alignment rules: each field aligned to its size from the start of the payload,
   the elements of an empty sequence not aligned, every string ends with its NUL) and
   returns the length in that layout: ``len(raw)`` for canonical bytes, less with stray
   trailing bytes, None when the bytes do not hold the message. The recorder cuts the rest
   and normalises such a message through the typestore, which also proves it decodes.
"""

from collections import namedtuple
import struct

import numpy as np


class CdrError(ValueError):
    """A serialized message that cannot be parsed; the message says where."""


_MAX_COUNT = 10000            # sequences longer than this are rejected, not allocated


def _align(offset, n):
    return (offset + n - 1) & ~(n - 1)


def _payload(buf):
    """(endianness char for struct, payload after the encapsulation header) of ``buf``."""
    buf = memoryview(buf)
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise CdrError("not a CDR message (bad encapsulation header)")
    return ("<" if buf[1] == 1 else ">"), buf[4:]


def _float64_sequence(p, e, pos, what):
    """Read a ``float64[]`` at payload offset ``pos``; return (read-only array, next offset).

    ``what`` names the field in errors. Raises struct.error when the count is cut off.
    """
    pos = _align(pos, 4)
    (count,) = struct.unpack_from(e + "I", p, pos)
    if count > _MAX_COUNT:
        raise CdrError(f"{what} count {count} is implausible")
    pos += 4
    if count:
        pos = _align(pos, 8)
    if pos + 8 * count > len(p):
        raise CdrError(f"{what} runs past the end of the message")
    return np.frombuffer(p, dtype=e + "f8", count=count, offset=pos), pos + 8 * count


def parse_stamp(buf):
    """(sec, nanosec) of a serialized message whose first field is a std_msgs/Header."""
    e, p = _payload(buf)
    try:
        return struct.unpack_from(e + "iI", p, 0)
    except struct.error:
        raise CdrError("message is truncated") from None


def parse_joint_state(buf):
    """Parse a serialized ``sensor_msgs/JointState``.

    Returns ``(sec, nanosec, names_blob, position, velocity)``: the stamp, the raw bytes
    of the name sequence (compare them to skip decoding unchanged names, see
    :func:`decode_names`), and float64 arrays (read-only views into ``buf``). Raises
    CdrError naming what is wrong.
    """
    return _parse_joint_state(buf)[:5]


def _parse_joint_state(buf):
    """parse_joint_state's values and the layout of the message (JointStateReader)."""
    e, p = _payload(buf)
    try:
        sec, nanosec, flen = struct.unpack_from(e + "iII", p, 0)
        pos = _align(12 + flen, 4)
        names_start = pos
        (count,) = struct.unpack_from(e + "I", p, pos)
        if count > _MAX_COUNT:
            raise CdrError(f"joint state name count {count} is implausible")
        pos += 4
        for _ in range(count):
            pos = _align(pos, 4)
            (length,) = struct.unpack_from(e + "I", p, pos)
            pos += 4 + length
        if pos > len(p):
            raise CdrError("joint state names run past the end of the message")
        names_blob = bytes(p[names_start:pos])
        names_end = pos
        position, pos = _float64_sequence(p, e, pos, "joint state position")
        position_at = pos - 8 * position.size
        velocity_count_at = _align(pos, 4)
        velocity, pos = _float64_sequence(p, e, pos, "joint state velocity")
        velocity_at = pos - 8 * velocity.size
    except struct.error:
        raise CdrError("joint state message is truncated") from None
    # payload offsets of the position count, the position data, the velocity count, the
    # velocity data
    layout = (_align(names_end, 4), position_at, velocity_count_at, velocity_at)
    return sec, nanosec, names_blob, position, velocity, layout


class JointStateReader:
    """:func:`parse_joint_state` for a stream whose messages share their layout, fast.

    The layout of the last message read (little-endian, its size, frame id, names and
    array lengths) is remembered; a message that has the same bytes there is read at the
    known offsets without walking the name strings (the 1 kHz path of controller_node).
    Anything else goes through :func:`parse_joint_state`; the results are the same.
    """

    def __init__(self):
        self._fast = None

    def read(self, buf):
        """Return ``(sec, nanosec, names_blob, position, velocity)``; raise CdrError."""
        f = self._fast
        if f is not None:
            size, key, key_end, vc_at, vc, pos_at, n_pos, vel_at, n_vel, blob = f
            if len(buf) == size and buf[12:key_end] == key and \
                    buf[vc_at:vc_at + 4] == vc and buf[:2] == b"\x00\x01":
                sec, nanosec = _STAMP.unpack_from(buf, 4)
                return (sec, nanosec, blob,
                        np.frombuffer(buf, dtype="<f8", count=n_pos, offset=pos_at),
                        np.frombuffer(buf, dtype="<f8", count=n_vel, offset=vel_at))
        sec, nanosec, blob, position, velocity, layout = _parse_joint_state(buf)
        self._fast = None
        if is_little_endian(buf):
            pc, pd, vc, vd = (4 + x for x in layout)             # offsets in buf
            # the key: frame id, names (with their padding) and the position count
            self._fast = (len(buf), bytes(buf[12:pc + 4]), pc + 4, vc, bytes(buf[vc:vc + 4]),
                          pd, position.size, vd, velocity.size, blob)
        return sec, nanosec, blob, position, velocity


_STAMP = struct.Struct("<iI")


def decode_names(names_blob, little_endian=True):
    """Decode the name sequence bytes returned by :func:`parse_joint_state`."""
    e = "<" if little_endian else ">"
    (count,) = struct.unpack_from(e + "I", names_blob, 0)
    # offsets in the blob are relative to its start, which is 4-aligned in the message
    pos, names = 4, []
    for _ in range(count):
        pos = _align(pos, 4)
        (length,) = struct.unpack_from(e + "I", names_blob, pos)
        raw = names_blob[pos + 4:pos + 4 + length]
        if length == 0 or len(raw) != length or raw[-1] != 0:
            raise CdrError("joint state name is not a terminated string")
        names.append(raw[:-1].decode("utf-8", errors="replace"))
        pos += 4 + length
    return names


def is_little_endian(buf):
    """Return True when the serialized message is little-endian CDR."""
    return bytes(buf[:2]) == b"\x00\x01"


def float64_multiarray(values):
    """Serialize ``std_msgs/Float64MultiArray`` with an empty layout and ``values``.

    Little-endian CDR: header, dim count 0, data_offset 0, data count, padding to 8,
    the doubles.
    """
    data = np.ascontiguousarray(values, dtype="<f8")
    head = struct.pack("<4sIII", b"\x00\x01\x00\x00", 0, 0, data.size)
    if data.size == 0:
        return head
    return head + b"\x00\x00\x00\x00" + data.tobytes()       # 12 -> 16: aligned to 8


def parse_float64_multiarray(buf):
    """Parse a serialized ``std_msgs/Float64MultiArray``; return its data (float64 array).

    The layout's dimensions are skipped. Raises CdrError naming what is wrong.
    """
    e, p = _payload(buf)
    try:
        (n_dims,) = struct.unpack_from(e + "I", p, 0)
        if n_dims > _MAX_COUNT:
            raise CdrError(f"layout dimension count {n_dims} is implausible")
        pos = 4
        for _ in range(n_dims):              # label (string), size, stride (uint32)
            (length,) = struct.unpack_from(e + "I", p, pos)
            pos = _align(pos + 4 + length, 4) + 8
        pos = _align(pos, 4) + 4              # data_offset
        data, _ = _float64_sequence(p, e, pos, "data")
    except struct.error:
        raise CdrError("message is truncated") from None
    return data


def _string(s, offset):
    """CDR bytes of a string starting at payload ``offset`` (4-aligned), with padding."""
    raw = s.encode("utf-8") + b"\x00"
    out = struct.pack("<I", len(raw)) + raw
    end = offset + len(out)
    return out + b"\x00" * (_align(end, 4) - end)


class JointStateSerializer:
    """Serialize ``sensor_msgs/JointState`` with fixed names and frame id, fast.

    Everything but the stamp and the three arrays is built once. ``n`` values per array
    (position, velocity, effort), or ``sizes`` = their three lengths; little-endian CDR.
    """

    def __init__(self, names, frame_id="", sizes=None):
        self.n = len(names)
        self.sizes = (self.n,) * 3 if sizes is None else tuple(int(k) for k in sizes)
        body = _string(frame_id, 8)
        off = 8 + len(body)
        body += struct.pack("<I", self.n)
        off += 4
        for name in names:
            s = _string(name, off)
            body += s
            off += len(s)
        self._prefix = body                       # after the stamp, before the arrays
        # each array: count (4-aligned), padding to 8 when not empty, its doubles
        self._heads = []
        for k in self.sizes:
            pad = _align(off, 4) - off
            head = b"\x00" * pad + struct.pack("<I", k)
            off += pad + 4
            pad = (_align(off, 8) - off) if k else 0
            self._heads.append(head + b"\x00" * pad)
            off += pad + 8 * k

    def serialize(self, sec, nanosec, position, velocity=(), effort=()):
        """Return the message bytes for this stamp and these arrays (of ``sizes``)."""
        parts = [b"\x00\x01\x00\x00", struct.pack("<iI", sec, nanosec), self._prefix]
        for head, values, k in zip(self._heads, (position, velocity, effort), self.sizes):
            a = np.ascontiguousarray(values, dtype="<f8")
            if a.size != k:
                raise ValueError(f"expected {k} values, got {a.size}")
            parts += (head, a.tobytes())
        return b"".join(parts)


class Vector3Serializer:
    """Serialize a stamped message of three doubles with a fixed frame id, fast.

    ``geometry_msgs/Vector3Stamped`` and ``geometry_msgs/PointStamped`` share this layout
    (a std_msgs/Header, then x, y, z); little-endian CDR.
    """

    def __init__(self, frame_id=""):
        head = _string(frame_id, 8)
        off = 8 + len(head)
        self._prefix = head + b"\x00" * (_align(off, 8) - off)

    def serialize(self, sec, nanosec, x, y, z):
        """Return the message bytes for this stamp and x, y, z."""
        return b"".join((_LE_HEADER, _STAMP.pack(sec, nanosec), self._prefix,
                         _XYZ.pack(x, y, z)))


_LE_HEADER = b"\x00\x01\x00\x00"
_XYZ = struct.Struct("<3d")


def clock(sec, nanosec):
    """Serialize ``rosgraph_msgs/Clock``."""
    return struct.pack("<4siI", b"\x00\x01\x00\x00", sec, nanosec)


class JointNamesError(ValueError):
    """A JointState whose names do not give our joints once each; ``missing`` and ``names``."""

    def __init__(self, message, missing=(), names=()):
        super().__init__(message)
        self.missing = list(missing)
        self.names = list(names)


class JointSelector:
    """Where our joints are in a JointState's arrays, found again whenever the names change.

    ``update(raw, blob)`` takes a serialized JointState and its names' bytes (as
    :func:`parse_joint_state` returns them) and returns ``take``: a slice when our joints
    are contiguous and in order (the usual case), else an index array; ``n_names`` is the
    number of names of that message. Raises :class:`JointNamesError` for a duplicated or a
    missing name. The names are decoded only when their bytes differ from the last ones.
    """

    def __init__(self, joint_names):
        self.joint_names = list(joint_names)
        self.take = None
        self.n_names = -1
        self._blob = None

    def update(self, raw, blob):
        """Return ``take`` for this message (see the class docstring)."""
        if blob != self._blob:
            self._blob = None
            names = decode_names(blob, is_little_endian(raw))
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise JointNamesError(f"joint state names {', '.join(dup)} more than once",
                                      names=names)
            missing = [n for n in self.joint_names if n not in names]
            if missing:
                raise JointNamesError(f"joint state lacks {', '.join(missing)}",
                                      missing=missing, names=names)
            index = [names.index(n) for n in self.joint_names]
            i0 = index[0]
            self.take = slice(i0, i0 + len(index)) \
                if index == list(range(i0, i0 + len(index))) else np.array(index, dtype=np.intp)
            self.n_names = len(names)
            self._blob = blob
        return self.take


# -- sensor_msgs/Image ------------------------------------------------------------------

#: A parsed image: the header's stamp and frame id, the fields, and ``data`` (a read-only
#: memoryview into the serialized message).
ImageView = namedtuple("ImageView", "sec nanosec frame_id height width encoding "
                                    "is_bigendian step data")

_MAX_STRING = 4096            # frame ids and encodings longer than this are rejected


class ImageSerializer:
    """Serialize ``sensor_msgs/Image`` of a fixed frame id, size and encoding.

    Everything but the stamp and the pixels is built once (little-endian CDR).
    """

    def __init__(self, frame_id, height, width, encoding, step):
        body = _string(frame_id, 8)
        off = 8 + len(body)
        body += struct.pack("<II", height, width)
        off += 8
        raw = encoding.encode("utf-8") + b"\x00"
        # the encoding string, is_bigendian (uint8) right after it, step aligned to 4
        body += struct.pack("<I", len(raw)) + raw + b"\x00"
        off += 4 + len(raw) + 1
        pad = _align(off, 4) - off
        body += b"\x00" * pad
        off += pad
        body += struct.pack("<I", step)
        self._prefix = body                       # after the stamp, before the data count
        self.size = step * height

    def serialize(self, sec, nanosec, data):
        """Return the message bytes for this stamp and ``data`` (bytes-like, step x height)."""
        data = memoryview(data).cast("B")
        if data.nbytes != self.size:
            raise ValueError(f"expected {self.size} bytes of image data, got {data.nbytes}")
        return b"".join((b"\x00\x01\x00\x00", struct.pack("<iI", sec, nanosec), self._prefix,
                         struct.pack("<I", self.size), data))


def _read_string(p, e, pos, what):
    pos = _align(pos, 4)
    (length,) = struct.unpack_from(e + "I", p, pos)
    if length == 0 or length > _MAX_STRING or pos + 4 + length > len(p):
        raise CdrError(f"image {what} is not a terminated string")
    raw = bytes(p[pos + 4:pos + 4 + length])
    if raw[-1] != 0:
        raise CdrError(f"image {what} is not a terminated string")
    return raw[:-1].decode("utf-8", errors="replace"), pos + 4 + length


def parse_image(buf):
    """Parse a serialized ``sensor_msgs/Image`` into an :class:`ImageView`.

    ``data`` is a view into ``buf`` (no copy). Raises CdrError naming what is wrong.
    """
    e, p = _payload(buf)
    try:
        sec, nanosec = struct.unpack_from(e + "iI", p, 0)
        frame_id, pos = _read_string(p, e, 8, "frame_id")
        pos = _align(pos, 4)
        height, width = struct.unpack_from(e + "II", p, pos)
        encoding, pos = _read_string(p, e, pos + 8, "encoding")
        is_bigendian = p[pos]
        pos = _align(pos + 1, 4)
        step, count = struct.unpack_from(e + "II", p, pos)
        pos += 8
    except (struct.error, IndexError):
        raise CdrError("image message is truncated") from None
    if pos + count > len(p):
        raise CdrError(f"image data ({count} bytes) runs past the end of the message")
    return ImageView(sec, nanosec, frame_id, height, width, encoding, is_bigendian, step,
                     p[pos:pos + count].toreadonly())


# -- canonical length (the recorder) ---------------------------------------------------

_SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
          "int32": 4, "uint32": 4, "float32": 4, "int64": 8, "uint64": 8, "float64": 8}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4      # rosbags.interfaces.Nodetype values


class _Unsupported(Exception):
    pass


class _Gen:
    """Emit straight-line Python for one message type (nested types inlined)."""

    def __init__(self, typestore):
        self.ts = typestore
        self.lines = []
        self.n = 0

    def var(self, stem):
        self.n += 1
        return f"{stem}{self.n}"

    def emit(self, ind, line):
        self.lines.append("    " * ind + line)

    def align(self, ind, a):
        if a > 1:
            self.emit(ind, f"p = (p + {a - 1}) & -{a}")

    def string(self, ind):
        self.align(ind, 4)
        n = self.var("s")
        self.emit(ind, f"{n} = U32(b, p + 4)[0]")
        self.emit(ind, f"p += 4 + {n}")
        # an empty string is one NUL (length 1); the NUL is the last byte of the string
        self.emit(ind, f"if {n} < 1 or p > L or b[p + 3] != 0: return None")

    def base(self, ind, name):
        if name == "string":
            self.string(ind)
            return
        size = _SIZES.get(name)
        if size is None:
            raise _Unsupported(name)
        self.align(ind, size)
        self.emit(ind, f"p += {size}")

    def entry(self, ind, desc):
        kind = int(desc[0])
        if kind == _BASE:
            self.base(ind, desc[1][0])
        elif kind == _NAME:
            fields = self.ts.get_msgdef(desc[1]).fields
            for _, sub in fields:
                self.entry(ind, sub)
        elif kind == _ARRAY:
            sub, length = desc[1]
            if int(sub[0]) == _BASE and sub[1][0] != "string":
                size = _SIZES.get(sub[1][0])
                if size is None:
                    raise _Unsupported(sub[1][0])
                self.align(ind, size)
                self.emit(ind, f"p += {size * length}")
            else:
                i = self.var("i")
                self.emit(ind, f"for {i} in range({length}):")
                self.entry(ind + 1, sub)
        elif kind == _SEQUENCE:
            sub = desc[1][0]
            self.align(ind, 4)
            n = self.var("n")
            self.emit(ind, f"{n} = U32(b, p + 4)[0]")
            self.emit(ind, "p += 4")
            self.emit(ind, f"if {n} > L - p: return None")      # each element >= 1 byte
            if int(sub[0]) == _BASE and sub[1][0] != "string":
                size = _SIZES.get(sub[1][0])
                if size is None:
                    raise _Unsupported(sub[1][0])
                if size > 1:                 # rosbags aligns the elements only if any
                    self.emit(ind, f"if {n}: p = (p + {size - 1}) & -{size}")
                self.emit(ind, f"p += {size} * {n}")
            else:
                i = self.var("i")
                self.emit(ind, f"for {i} in range({n}):")
                self.entry(ind + 1, sub)
                self.emit(ind + 1, "if p > L: return None")
        else:
            raise _Unsupported(str(desc))


_CACHE = {}


def canonical_length(typestore, typename):
    """Return ``length(raw) -> int | None`` for ``typename`` (None if a field is unsupported)."""
    key = (id(typestore), typename)
    if key in _CACHE:
        return _CACHE[key]
    msgdef = typestore.get_msgdef(typename)
    if msgdef.size_cdr:                         # fixed size
        expected = 4 + msgdef.size_cdr

        def length(raw, expected=expected):
            if len(raw) < expected or raw[0] != 0 or raw[1] != 1:
                return None
            return expected
        _CACHE[key] = length
        return length
    g = _Gen(typestore)
    try:
        for _, desc in msgdef.fields:
            g.entry(1, desc)
    except _Unsupported:
        _CACHE[key] = None
        return None
    src = ["def length(b):",
           "    if len(b) < 4 or b[0] != 0 or b[1] != 1: return None",
           "    L = len(b) - 4",                 # payload length; p: payload offset
           "    p = 0",
           "    try:",
           *["    " + line for line in g.lines],
           "    except (struct.error, IndexError):",
           "        return None",
           "    return p + 4 if p <= L else None"]
    scope = {"U32": struct.Struct("<I").unpack_from, "struct": struct}
    exec(compile("\n".join(src), f"<cdr_layout {typename}>", "exec"), scope)  # noqa: S102
    _CACHE[key] = scope["length"]
    return scope["length"]
