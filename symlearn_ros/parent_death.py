"""End a child process when its parent dies, however the parent dies (``prctl(PR_SET_PDEATHSIG)``, Linux).

Used by the nodes a launcher starts (:func:`symlearn_ros.nodes.common.die_with_launcher`) and by the worker
processes of a study (:func:`symlearn_ros.experiments.study.job_pool`): a parent ended by SIGKILL runs no
cleanup, and without this its children keep running, a study's workers at a core each. ROS-free.
"""

from __future__ import annotations

import ctypes
import os
import signal

#: ``prctl`` option that asks the kernel for a signal when the parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def end_with_parent(parent: int, who: str = "the parent process", sig: signal.Signals = signal.SIGTERM) -> None:
    """Have the kernel send ``sig`` to this process when ``parent`` dies.

    The kernel sends it when the parent's thread that started this process ends: start children from a
    thread that lives as long as they should (the main thread, or the one that owns a worker pool).

    Parameters
    ----------
    parent : int
        The pid this process's parent must have; checked after the request, since the parent may have died
        before it.
    who : str
        The parent in the message of the exit.
    sig : signal.Signals
        The signal to receive.

    Raises
    ------
    SystemExit
        If ``parent`` is gone already (this process has another parent).
    OSError
        If ``prctl`` fails.
    """
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:
        raise SystemExit(f"{who} (pid {parent}) is gone: not starting")
