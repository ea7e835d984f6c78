"""Serialized (CDR) forms of the two control-path messages, without Python message objects.

At 500 Hz in lockstep, building and converting rclpy message objects
(``sensor_msgs/JointState`` with 14 names, ``std_msgs/Float64MultiArray``)
costs more CPU than the control law itself. The control path therefore
publishes pre-laid-out CDR bytes (``Publisher.publish`` accepts ``bytes``) and
takes raw bytes (``raw=True`` subscriptions), reading the numbers with numpy
at fixed offsets. The layout is XCDR1 little endian as Fast DDS writes it: a
4-byte encapsulation header, then fields aligned to their size relative to
the end of that header. Every codec checks itself against
``rclpy.serialization.serialize_message`` when it is built, and the decoders
fall back to the ordinary deserializer for any message that does not have the
expected layout (another publisher, other joint names), so the fast path
never changes what a message means.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


class _Writer:
    """Appends CDR fields to a payload, recording where each array starts.

    ``significant`` marks the bytes that carry data; padding bytes do not (a
    sender may leave them uninitialized, so they are never compared).
    """

    def __init__(self) -> None:
        self.buf = bytearray()
        self.significant: list[bool] = []

    def _add(self, data: bytes, significant: bool = True) -> None:
        self.buf += data
        self.significant += [significant] * len(data)

    def pad(self, size: int) -> None:
        self._add(b"\x00" * (_align(len(self.buf), size) - len(self.buf)), significant=False)

    def u32(self, value: int) -> int:
        self.pad(4)
        at = len(self.buf)
        self._add(struct.pack("<I", value))
        return at

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.u32(len(data))
        self._add(data)

    def doubles(self, n: int) -> int:
        self.u32(n)
        self.pad(8)
        at = len(self.buf)
        self._add(b"\x00" * (8 * n))
        return at


class JointStateCodec:
    """``sensor_msgs/JointState`` with fixed names and empty frame_id, as CDR bytes.

    Parameters
    ----------
    names : sequence of str
        Joint names, in the order of the position/velocity/effort arrays.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)
        n = len(self.names)
        w = _Writer()
        self._stamp = w.u32(0)
        w.u32(0)
        w.string("")
        w.u32(n)
        for name in self.names:
            w.string(name)
        self._prefix_end = len(w.buf)
        self._pos = w.doubles(n)
        self._vel = w.doubles(n)
        self._eff = w.doubles(n)
        self._template = bytes(_ENCAPSULATION + w.buf)
        self._n = n
        self._size = len(self._template)
        # Everything from the frame_id to the last name, without padding: what identifies the layout.
        start = self._stamp + 8
        self._check = np.flatnonzero(w.significant[start : self._prefix_end]) + 4 + start
        self._expected = np.frombuffer(self._template, np.uint8)[self._check]
        probe = JointState(name=self.names, position=[1.0] * n, velocity=[2.0] * n, effort=[3.0] * n)
        probe.header.stamp.sec, probe.header.stamp.nanosec = 7, 9
        if (
            deserialize_message(self.encode(7, 9, probe.position, probe.velocity, probe.effort), JointState) != probe
            or len(serialize_message(probe)) != self._size
        ):
            raise RuntimeError("the JointState CDR layout does not match rclpy's serializer")

    def encode(self, sec: int, nanosec: int, position: object, velocity: object, effort: object) -> bytes:
        """The serialized message (stamp in s + ns; arrays of the joints' values)."""
        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, 4 + self._stamp, sec, nanosec)
        n = self._n
        for at, values in ((self._pos, position), (self._vel, velocity), (self._eff, effort)):
            buf[4 + at : 4 + at + 8 * n] = np.asarray(values, dtype="<f8").tobytes()
        return bytes(buf)

    def decode(self, raw: bytes) -> tuple[int, list[str], np.ndarray, np.ndarray]:
        """Stamp [ns], names, positions (n,) and velocities (n,) of a serialized JointState."""
        if len(raw) == self._size and np.array_equal(np.frombuffer(raw, np.uint8)[self._check], self._expected):
            sec, nanosec = struct.unpack_from("<iI", raw, 4 + self._stamp)
            pos = np.frombuffer(raw, "<f8", self._n, 4 + self._pos)
            vel = np.frombuffer(raw, "<f8", self._n, 4 + self._vel)
            return sec * 1_000_000_000 + nanosec, self.names, pos, vel
        msg = deserialize_message(raw, JointState)
        return (
            msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
            list(msg.name),
            np.asarray(msg.position),
            np.asarray(msg.velocity),
        )


class EffortCommandCodec:
    """``std_msgs/Float64MultiArray`` of n torques tagged with the joint state they answer, as CDR bytes.

    The one layout dimension (the joints: size and stride n) has the label ``state@<stamp ns>``, 19 digits:
    in lockstep the simulator waits for the answer to the state it published and drops answers to older
    ones, so that an executor that fell behind (a burst of states after a stall) cannot leave every later
    step a step behind. A controller that ignores layouts reads the torques as usual; a command without
    the tag (another publisher) answers whatever state is current.

    Parameters
    ----------
    n : int
        Number of values.
    """

    PREFIX = "state@"
    DIGITS = 19

    def __init__(self, n: int) -> None:
        w = _Writer()
        w.u32(1)  # layout.dim: one dimension
        self._label = len(w.buf) + 4 + 4 + len(self.PREFIX)  # after the string's length, in the payload
        w.string(self.PREFIX + "0" * self.DIGITS)
        w.u32(n)  # size
        w.u32(n)  # stride
        w.u32(0)  # layout.data_offset
        self._data = w.doubles(n)
        self._template = bytes(_ENCAPSULATION + w.buf)
        self._n = n
        significant = np.array(w.significant)
        significant[self._label - 4 : self._label - 4 + self.DIGITS] = False  # the digits vary
        self._check = np.flatnonzero(significant[: self._data]) + 4
        self._expected = np.frombuffer(self._template, np.uint8)[self._check]
        label = f"{self.PREFIX}{7:0{self.DIGITS}d}"
        probe = Float64MultiArray(data=[float(i) for i in range(n)])
        probe.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n)]
        if deserialize_message(self.encode(np.arange(n, dtype=float), 7), Float64MultiArray) != probe or len(
            serialize_message(probe)
        ) != len(self._template):
            raise RuntimeError("the Float64MultiArray CDR layout does not match rclpy's serializer")

    def encode(self, values: object, stamp_ns: int) -> bytes:
        """The serialized command: ``values`` (n,) answering the joint state stamped ``stamp_ns`` [ns]."""
        buf = bytearray(self._template)
        buf[self._label : self._label + self.DIGITS] = f"{stamp_ns:0{self.DIGITS}d}".encode()
        buf[4 + self._data :] = np.asarray(values, dtype="<f8").tobytes()
        return bytes(buf)

    def decode(self, raw: bytes) -> tuple[np.ndarray, int | None]:
        """The ``data`` of a serialized Float64MultiArray (any length and layout) and the stamp [ns] of the
        state it answers (None without the tag)."""
        if len(raw) == len(self._template) and np.array_equal(
            np.frombuffer(raw, np.uint8)[self._check], self._expected
        ):
            digits = raw[self._label : self._label + self.DIGITS]
            stamp = int(digits) if digits.isdigit() else None
            return np.frombuffer(raw, "<f8", self._n, 4 + self._data), stamp
        msg = deserialize_message(raw, Float64MultiArray)
        label = msg.layout.dim[0].label if len(msg.layout.dim) == 1 else ""
        tag = label[len(self.PREFIX) :]
        stamp = int(tag) if label.startswith(self.PREFIX) and tag.isdigit() else None
        return np.asarray(msg.data, dtype=float), stamp
