"""A lean wait-and-take loop for the lockstep control path.

The rclpy executors rebuild their wait set and walk every entity of every node
on each ``spin_once``; at a 500 Hz control rate with three processes in
lockstep that overhead, not DDS, dominates (measured here: ~1,250 cycles/s
through ``SingleThreadedExecutor`` versus ~3,150 cycles/s with this loop for
the same sim -> two executors -> sim round trip). The control-path
subscriptions therefore live on a small hidden node (name starting with
``_``, hidden from graph listings as ROS 2 convention has it) that no
executor spins; a dedicated thread waits on them with :class:`FastTake`.
Services, actions and parameters stay on the public node and its executor.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription


class FastTake:
    """Wait on a fixed set of subscriptions and take every ready message.

    Parameters
    ----------
    node : rclpy.node.Node
        The node owning ``subscriptions`` (it must not be added to an executor).
    subscriptions : sequence of rclpy.subscription.Subscription
        Subscriptions whose callbacks are never called; messages are returned.
    """

    def __init__(self, node: Node, subscriptions: Sequence[Subscription]) -> None:
        self._subs = list(subscriptions)
        self._context = node.context
        self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0, self._context.handle)

    def take(self, timeout: float) -> list[tuple[int, Any]]:
        """Wait up to ``timeout`` seconds; return ``(index, message)`` pairs.

        All messages queued on a ready subscription are returned in arrival
        order; an empty list means the time-out passed.
        """
        ws = self._wait_set
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(timeout * 1e9))
        ready = ws.get_ready_entities("subscription")
        out: list[tuple[int, Any]] = []
        for i, sub in enumerate(self._subs):
            if sub.handle.pointer not in ready:
                continue
            while True:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                out.append((i, taken[0]))
        return out
