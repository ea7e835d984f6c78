"""Respawn of node processes that exit unexpectedly, with a back-off and a limit.

What ``launch_ros`` does with ``respawn=True`` and ``respawn_delay``, for the
processes of a :class:`symlearn_ros.launcher.NodeSystem`: a node that exits
while the system runs is started again after a delay that doubles with each
restart of that node within a time window; past ``max_restarts`` in the
window the system gives up and says why. Every exit is reported with its exit
code and the last lines of the node's log. It works on whatever labels the
system has, so several robot instances need nothing more.

The supervisor runs (:meth:`Supervisor.run`) in the thread that started the
system: the kernel's parent-death signal that ends the nodes with their
launcher follows the thread that started a process. Between two looks at the
nodes (:meth:`Supervisor.check`) it sleeps until a node exits or a restart is
due (:meth:`Supervisor.wait`, on the nodes' pidfds), with the thread's signal
handlers still running.
"""

from __future__ import annotations

import os
import select
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from symlearn_ros.launcher import NodeSystem


@dataclass(frozen=True)
class RespawnPolicy:
    """When a node that exited is started again.

    Parameters
    ----------
    max_restarts : int
        Restarts of one node allowed within ``window``; one more exit stops the system (0: never restart).
    window : float
        Sliding window [s] over which restarts are counted.
    first_delay : float
        Delay [s] before the first restart within the window; it doubles with each further one.
    max_delay : float
        Longest delay [s].
    """

    max_restarts: int = 5
    window: float = 60.0
    first_delay: float = 0.5
    max_delay: float = 8.0

    def delay(self, recent: int) -> float:
        """Delay [s] before a restart when the node was restarted ``recent`` times within the window."""
        return min(self.max_delay, self.first_delay * 2.0**recent)


#: ``symlearn up --no-respawn``: the first exit stops the system.
NO_RESPAWN = RespawnPolicy(max_restarts=0)


def describe_exit(code: int | None) -> str:
    """``exit code 1`` or ``killed by SIGKILL`` for a ``Popen.returncode``."""
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


@dataclass
class Supervisor:
    """Restarts the nodes of ``system`` that exit, following ``policy``.

    Parameters
    ----------
    system : NodeSystem
        A started node system.
    policy : RespawnPolicy
        Back-off and limit.
    log : callable
        Receives one message per exit and per restart.
    on_restart : callable, optional
        Called with the label of each node restarted (e.g. to rewrite the session file).
    """

    system: NodeSystem
    policy: RespawnPolicy = field(default_factory=RespawnPolicy)
    log: Callable[[str], None] = print
    on_restart: Callable[[str], None] | None = None
    restarts: dict[str, list[float]] = field(default_factory=dict)
    pending: dict[str, float] = field(default_factory=dict)

    def check(self, now: float | None = None) -> str | None:
        """Look at every node once: schedule the restart of each that exited, start those that are due.

        Returns
        -------
        str or None
            Why the system has to stop (a node exited once more than the policy allows), else None.
        """
        now = time.monotonic() if now is None else now
        for label, node in self.system.nodes.items():
            if label in self.pending:
                if now >= self.pending[label]:
                    del self.pending[label]
                    self.system.restart(label)
                    self.restarts.setdefault(label, []).append(now)
                    self.log(f"{label} restarted (pid {node.pid})")
                    if self.on_restart is not None:
                        self.on_restart(label)
                continue
            if node.alive():
                continue
            recent = [t for t in self.restarts.get(label, []) if now - t < self.policy.window]
            self.restarts[label] = recent
            how = describe_exit(node.process.returncode if node.process else None)
            tail = self.system.log_tail(label, 20)
            if len(recent) >= self.policy.max_restarts:
                limit = (
                    "respawn is off"
                    if self.policy.max_restarts == 0
                    else f"restarted {len(recent)} times within {self.policy.window:.0f} s already"
                )
                return f"{label} exited ({how}); {limit}: stopping. Last log lines:\n{tail}"
            delay = self.policy.delay(len(recent))
            self.pending[label] = now + delay
            self.log(
                f"{label} exited ({how}); restarting it in {delay:g} s "
                f"(restart {len(recent) + 1} of at most {self.policy.max_restarts} within {self.policy.window:.0f} "
                f"s). Last log lines:\n{tail}"
            )
        return None

    def wait(self) -> None:
        """Sleep until a running node exits or the next restart is due; return at once if a node exited unseen.

        A pidfd (``os.pidfd_open``) of each running node becomes readable when it exits, without reaping it: the
        exit code stays for :meth:`check`. Signals interrupt the wait, and what their handlers raise goes through.
        """
        now = time.monotonic()
        timeout = max(0.0, min(self.pending.values()) - now) if self.pending else None
        fds: list[int] = []
        try:
            for label, node in self.system.nodes.items():
                if label in self.pending:
                    continue
                if not node.alive():  # exited since the last check
                    return
                fds.append(os.pidfd_open(node.pid))  # type: ignore[arg-type]
            select.select(fds, [], [], timeout)
        finally:
            for fd in fds:
                os.close(fd)

    def run(self) -> str:
        """Restart the nodes that exit until one exits once more than the policy allows; returns why (:meth:`check`)."""
        while (reason := self.check()) is None:
            self.wait()
        return reason
