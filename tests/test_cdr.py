"""The control path's CDR codecs agree with rclpy's serializer, both ways."""

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from symlearn_ros.nodes.cdr import EffortCommandCodec
from symlearn_ros.nodes.common import MotionClock, ns_to_time, time_to_ns


def test_an_effort_command_carries_the_stamp_of_the_state_it_answers():
    codec = EffortCommandCodec(7)
    torques = np.linspace(-3.0, 3.0, 7)
    raw = codec.encode(torques, 1_798_069_413_069_920_235)
    msg = deserialize_message(raw, Float64MultiArray)  # what any ROS subscriber reads
    assert msg.data.tolist() == torques.tolist()
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [("state@1798069413069920235", 7, 7)]
    values, stamp = codec.decode(raw)
    assert values.tolist() == torques.tolist() and stamp == 1_798_069_413_069_920_235
    assert codec.decode(serialize_message(msg))[1] == stamp  # rclpy's own bytes: the same


@pytest.mark.parametrize(
    "dims",
    [[], [MultiArrayDimension(label="joints", size=7, stride=7)], [MultiArrayDimension(label="state@12x", size=7)]],
)
def test_a_command_without_the_tag_answers_no_particular_state(dims):
    msg = Float64MultiArray(data=[1.0, 2.0, 3.0])
    msg.layout.dim = dims
    values, stamp = EffortCommandCodec(7).decode(serialize_message(msg))
    assert values.tolist() == [1.0, 2.0, 3.0] and stamp is None


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_798_069_413_069_920_235 % 2**62])
def test_stamps_go_to_nanoseconds_and_back_exactly(ns):
    """The lockstep matches an answer to its state by integer nanoseconds: no conversion may round."""
    stamp = ns_to_time(ns)
    assert 0 <= stamp.nanosec < 1_000_000_000 and time_to_ns(stamp) == ns
    assert time_to_ns(Duration(sec=stamp.sec, nanosec=stamp.nanosec)) == ns
    clock = MotionClock()
    clock.move_origin(ns)
    assert time_to_ns(clock.to_msg(0.25)) == ns + 250_000_000 and clock.from_msg(clock.to_msg(0.25)) == 0.25
