"""Demonstrations over ROS: the recorder's ``~/get`` (GetDemo) and the learner's source of demonstrations.

A learner need not share a file system with the recorder (they, and the
robots, may run on different hosts): with ``demo_source`` ``recorder``
(:class:`RecorderDemos`) it asks ``/demo_recorder/list`` for a task's
demonstrations and ``/demo_recorder/get`` for each one's ``demo.npz``
arrays, and turns them into :class:`~symlearn_ros.demos.TaskDemos` with the
same checks and resampling as a :class:`~symlearn_ros.demos.DemoStore`
(:func:`~symlearn_ros.demos.collect_task_demos`): the same demonstrations
give the same arrays, bit for bit, and the same skip messages. With
``files`` the learner reads ``<data_dir>/demos`` itself.

:func:`fill_demo_response` (recorder) and :func:`response_arrays` (learner)
translate between a ``demo.npz``'s entries and a GetDemo response: each
numeric array is a Float64MultiArray whose layout dims carry its shape.
"""

from __future__ import annotations

import array
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.callback_groups import CallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from symlearn_msgs.srv import GetDemo, ListDemos
from symlearn_ros.demos import (
    DEMO_ARRAYS,
    DEMO_FORMAT,
    DEMO_VERSION,
    DemoSource,
    DemoStore,
    TaskDemos,
    collect_task_demos,
)
from symlearn_ros.nodes.common import wait_future

#: The recorder's node, whose services the learner calls.
RECORDER = "/demo_recorder"
#: Wall seconds before an unanswered request to the recorder is first sent again (see call_read_service).
FIRST_RESEND = 1.0
#: Labels of each array's layout dims (an array of another rank gets dim<i> for the others).
DIM_LABELS = {
    "t": ("samples",),
    "q": ("samples", "joints"),
    "ee_left": ("samples", "xyz"),
    "ee_right": ("samples", "xyz"),
    "quat_left": ("samples", "xyzw"),
    "quat_right": ("samples", "xyzw"),
}


def array_message(key: str, value: np.ndarray) -> Float64MultiArray:
    """``value`` (any shape) as a Float64MultiArray: row-major data, one labelled dim per axis.

    Raises
    ------
    ValueError
        If ``value`` is not numeric.
    """
    try:
        values = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"array {key!r} is not numeric ({np.asarray(value).dtype})") from exc
    labels = DIM_LABELS.get(key, ())
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(
            label=labels[i] if i < len(labels) else f"dim{i}",
            size=size,
            stride=int(np.prod(values.shape[i:], dtype=np.int64)),
        )
        for i, size in enumerate(values.shape)
    ]
    msg.data = array.array("d", values.tobytes())
    return msg


def fill_demo_response(response: GetDemo.Response, task: str, data: dict[str, np.ndarray]) -> GetDemo.Response:
    """Put the task and the ``demo.npz`` entries ``data`` (see :data:`~symlearn_ros.demos.DEMO_ARRAYS`) into
    ``response``; ``success`` is left to the caller.

    Raises
    ------
    ValueError
        If an array is not numeric (``response`` is then left unchanged).
    """
    names = [key for key in DEMO_ARRAYS if key in data]
    arrays = [array_message(key, data[key]) for key in names]
    response.task = task
    response.array_names, response.arrays = names, arrays
    response.joint_names = [str(n) for n in np.asarray(data.get("joint_names", [])).reshape(-1)]
    return response


def response_arrays(response: GetDemo.Response, name: str) -> dict[str, np.ndarray]:
    """The ``demo.npz`` entries of demonstration ``name`` from a successful GetDemo response.

    Returns
    -------
    dict of str to numpy.ndarray
        ``format``, ``version``, ``name``, ``task``, ``joint_names`` (J,) and each array sent, of its shape.

    Raises
    ------
    ValueError
        If an array's layout does not match its data.
    """
    data = {
        "format": np.array(DEMO_FORMAT),
        "version": np.array(DEMO_VERSION),
        "name": np.array(name),
        "task": np.array(response.task),
        "joint_names": np.array(list(response.joint_names), dtype=str),
    }
    if len(response.array_names) != len(response.arrays):
        raise ValueError(f"demo {name!r}: {len(response.array_names)} array names for {len(response.arrays)} arrays")
    for key, msg in zip(response.array_names, response.arrays):
        shape = tuple(int(d.size) for d in msg.layout.dim)
        values = np.asarray(msg.data, dtype=np.float64)
        if msg.layout.data_offset or int(np.prod(shape, dtype=np.int64)) != values.size:
            raise ValueError(f"demo {name!r} array {key!r}: layout {shape} for {values.size} values")
        data[key] = values.reshape(shape)
    return data


class RecorderDemos:
    """:class:`~symlearn_ros.demos.DemoSource` over ROS: the recorder's ``~/list`` and ``~/get``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node the clients are created on (spun by a multi-threaded executor, not by the caller's thread).
    timeout : float
        Wall seconds to wait for each service to be available and to answer.
    group : rclpy.callback_groups.CallbackGroup
        Callback group of the clients.
    recorder : str
        The recorder node's name.
    """

    def __init__(self, node: Node, timeout: float, group: CallbackGroup, recorder: str = RECORDER) -> None:
        self.timeout = timeout
        self.list_service, self.get_service = f"{recorder}/list", f"{recorder}/get"
        self.list_client = node.create_client(ListDemos, self.list_service, callback_group=group)
        self.get_client = node.create_client(GetDemo, self.get_service, callback_group=group)

    def load_task(self, task: str, n_steps: int) -> TaskDemos:
        """The recorder's usable demonstrations of ``task``, resampled to ``n_steps`` (as DemoStore's).

        Raises
        ------
        ValueError
            If the recorder does not answer within the time-out (naming the service), or fewer than 2
            demonstrations are usable.
        """
        listed = call_read_service(self.list_client, ListDemos.Request(task=task), self.list_service, self.timeout)
        demos: list[tuple[str, dict[str, np.ndarray] | str]] = []
        for name in listed.names:
            got = call_read_service(self.get_client, GetDemo.Request(name=name), self.get_service, self.timeout)
            try:
                demos.append((name, response_arrays(got, name) if got.success else got.message))
            except ValueError as exc:
                demos.append((name, str(exc)))
        return collect_task_demos(task, demos, n_steps)


def call_read_service(client: Client, request: Any, service: str, timeout: float) -> Any:
    """The response of ``service`` to the read-only ``request``; ValueError naming the service if none comes
    within ``timeout`` wall seconds.

    A request sent while the only server matched is a killed recorder's (DDS notices a killed process
    only after its lease, ~20 s; a restarted recorder may not be matched yet) reaches no one and is never
    delivered to the new one. A read may be repeated, so an unanswered request is sent again after
    :data:`FIRST_RESEND` s, then after twice as long each time, until the time-out.
    """
    hint = f"is {service.rsplit('/', 1)[0]} running on this ROS domain? (or set the learner's demo_source to files)"
    deadline = time.monotonic() + timeout
    if not client.wait_for_service(timeout_sec=timeout):
        raise ValueError(f"{service} is not available after {timeout:g} s: {hint}")
    wait, sent = FIRST_RESEND, 0
    while True:
        remaining = max(deadline - time.monotonic(), 0.0)
        sent += 1
        try:
            return wait_future(client.call_async(request), min(wait, remaining), service, ValueError)
        except ValueError as exc:
            if wait >= remaining:
                raise ValueError(f"{exc} (sent {sent} times in {timeout:g} s): {hint}") from exc
        wait *= 2.0


def demo_source(kind: str, node: Node, data_dir: Path, timeout: float, group: CallbackGroup) -> DemoSource:
    """The learner's demonstrations: ``recorder`` (:class:`RecorderDemos`) or ``files`` (``data_dir``'s store)."""
    return DemoStore(data_dir) if kind == "files" else RecorderDemos(node, timeout, group)
