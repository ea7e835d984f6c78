"""An rclpy ActionClient that is safe to use from threads other than the executor's.

rclpy's ``ActionClient.send_goal_async`` sends the request and only then
registers the future that the response completes; the executor thread can
take and dispatch the response in between, drop it as "unexpected goal
response" and leave the caller waiting forever (seen here: a learner thread
waited 30 s for a goal the executor had already accepted and run). The same
window exists for result and cancel requests. :class:`ThreadSafeActionClient`
closes it with one lock held around "send + register" and around the
dispatch of every response.
"""

from __future__ import annotations

import threading

from rclpy.action import ActionClient


class ThreadSafeActionClient(ActionClient):
    """Drop-in ``rclpy.action.ActionClient`` (same constructor)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._dispatch_lock = threading.RLock()

    def send_goal_async(self, goal, feedback_callback=None, goal_uuid=None):
        with self._dispatch_lock:
            return super().send_goal_async(goal, feedback_callback, goal_uuid)

    def _get_result_async(self, goal_handle):
        with self._dispatch_lock:
            return super()._get_result_async(goal_handle)

    def _cancel_goal_async(self, goal_handle):
        with self._dispatch_lock:
            return super()._cancel_goal_async(goal_handle)

    async def execute(self, taken_data):
        # The base implementation completes futures without awaiting anything
        # that would suspend, so holding a thread lock across it is safe.
        with self._dispatch_lock:
            return await super().execute(taken_data)
