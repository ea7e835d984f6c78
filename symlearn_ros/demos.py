"""Recorded kinesthetic demonstrations on disk.

One folder per demonstration under ``<data_dir>/demos/``::

    <name>/bag/            rosbag2 bag (MCAP storage, version 9): what the demonstration was made from
                           (recorded: /joint_states, /tf, /tf_static, /robot_description; imported:
                           the topics read from the source bag)
    <name>/demo.npz        arrays the learner reads: the motion only, see symlearn_ros.demo_motion

While a demonstration is being recorded it lives in ``.<name>.partial/``;
:meth:`DemoStore.finish` writes ``demo.npz`` atomically and renames the folder
in one step. A recording that never finished (recorder killed, stopped after
a few samples) therefore never looks like a demonstration: :meth:`DemoStore.list`
reports it as partial and :meth:`DemoStore.load_task` does not use it.

:func:`collect_task_demos` turns demonstrations' arrays into the learner's
:class:`TaskDemos`, wherever they come from: this store, the recorder's
``~/get`` service (a learner on another host) or a run's own copy.

The bag is written with the ``rosbags`` package (rosbag2's recorder is not
available with the wheels); ``rclpy.serialization.deserialize_message`` and
``ros2 bag`` read it.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError, Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore

from symlearn_ros.demo_motion import DemoArrays
from symlearn_ros.storage import confined_path, read_npz, safe_name, write_npz_atomic
from symlearn_ros.validation import finite_array

DEMO_FORMAT = "symlearn_ros.demo"
DEMO_VERSION = 1
#: Fewest samples a demonstration must have to be usable.
MIN_SAMPLES = 20
#: The numeric arrays of a ``demo.npz`` (its other entries are strings: format, name, task, joint_names; and version).
DEMO_ARRAYS = ("t", "q", "ee_left", "ee_right", "quat_left", "quat_right")

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def bag_problem(bag: Path) -> str:
    """Why the rosbag2 bag folder ``bag`` is unusable ("" if it looks complete).

    Opened with rosbags' reader, which reads no message: ``metadata.yaml`` parses
    and names the bag's files, each exists inside the folder and is MCAP with
    both magic markers and a readable summary (a recorder killed mid-write
    leaves neither the metadata nor the end of the file). Which topics it holds
    is not checked: an imported demonstration's bag may hold poses or TF only.
    """
    try:
        with Reader(Path(bag)):
            pass
    except FileNotFoundError:
        return "bag metadata is missing (no metadata.yaml)"
    except (ReaderError, OSError) as exc:
        return f"bag is unreadable: {str(exc).splitlines()[0]}"
    return ""


@dataclass
class DemoInfo:
    """What :meth:`DemoStore.list` reports about one demonstration."""

    name: str
    task: str
    n_samples: int
    duration: float
    bag_path: str
    partial: bool = False
    problem: str = ""


@dataclass
class TaskDemos:
    """The usable demonstrations of a task, resampled to a common phase.

    Attributes
    ----------
    left, right : numpy.ndarray, shape (K, n_steps, 3)
        End-effector paths [m].
    names : list of str
        The demonstrations used.
    problems : list of str
        One message per demonstration that was skipped and why.
    quat_left, quat_right : numpy.ndarray, shape (K, 4)
        End-effector orientation (x, y, z, w) at each demonstration's start.
    arrays : dict of str to dict of str to numpy.ndarray
        The ``demo.npz`` entries of each demonstration used, by name, as read (a run keeps a copy).
    """

    left: np.ndarray
    right: np.ndarray
    names: list[str]
    problems: list[str]
    quat_left: np.ndarray
    quat_right: np.ndarray
    arrays: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


class DemoSource(Protocol):
    """Where a learner gets a task's demonstrations: a :class:`DemoStore`, or the recorder over ROS."""

    def load_task(self, task: str, n_steps: int) -> TaskDemos:
        """The usable demonstrations of ``task`` resampled to ``n_steps``; ValueError if fewer than 2."""
        ...


class BagRecorder:
    """Streams serialized (CDR) messages into a rosbag2 MCAP bag, one connection per topic.

    A topic's connection is added with its first message, with the QoS its publishers offer (rosbag2
    plays a transient-local topic back as such only when the metadata says so).

    Parameters
    ----------
    path : Path
        Bag folder to create (must not exist).
    """

    def __init__(self, path: Path) -> None:
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}

    def __contains__(self, topic: str) -> bool:
        """Whether ``topic`` has its connection already."""
        return topic in self._connections

    def write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes, offered_qos: list[Qos] | None = None) -> None:
        """Append one message of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``) at ``stamp_ns`` [ns, sim time]."""
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=_TYPESTORE, offered_qos_profiles=offered_qos or ()
            )
        self._writer.write(connection, stamp_ns, data)

    def close(self) -> None:
        """Finish the bag (writes the MCAP summary and metadata.yaml)."""
        self._writer.close()


@dataclass
class DemoRecording:
    """A demonstration being recorded: every joint sample, cut and resampled when it is saved.

    Attributes
    ----------
    stamps : list of int
        Sample stamps [ns of sim time].
    positions : list of numpy.ndarray, each (n_joints,)
        Joint positions [rad].
    """

    name: str
    task: str
    joint_names: list[str]
    stamps: list[int] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)

    def add(self, stamp_ns: int, q: np.ndarray) -> None:
        """Append one sample (stamp in ns, q (n_joints,) rad)."""
        self.stamps.append(int(stamp_ns))
        self.positions.append(np.asarray(q, dtype=float).copy())


class DemoStore:
    """The demonstrations of a data directory.

    Parameters
    ----------
    data_dir : path
        Root data directory; demonstrations live in ``data_dir/demos``.
    """

    def __init__(self, data_dir: str | Path) -> None:
        self.root = Path(data_dir) / "demos"
        self.root.mkdir(parents=True, exist_ok=True)

    def partial_dir(self, name: str) -> Path:
        """Folder of a recording in progress.

        Raises
        ------
        ValueError
            If ``name`` is not a plain name or the folder is a symbolic link.
        """
        path = self.root / f".{safe_name(name, 'demo name')}.partial"
        if path.is_symlink():
            raise ValueError(f"{path} is a symbolic link; refusing to use it")
        return path

    def begin(self, name: str) -> BagRecorder:
        """Create the partial folder of a new recording and its bag.

        Raises
        ------
        ValueError
            If ``name`` is not a plain name or the demonstration exists already.
        """
        final = confined_path(self.root, name)
        if final.exists():
            raise ValueError(f"demo {name!r} exists already; delete it first")
        partial = self.partial_dir(name)
        if partial.exists():
            shutil.rmtree(partial)
        partial.mkdir(parents=True)
        return BagRecorder(partial / "bag")

    def finish(self, name: str, task: str, demo: DemoArrays, min_samples: int = MIN_SAMPLES) -> Path:
        """Write the arrays of a finished demonstration and publish it atomically.

        Parameters
        ----------
        name, task : str
            The demonstration (begun with :meth:`begin`) and its task.
        demo : DemoArrays
            Its motion.
        min_samples : int
            Demonstrations with fewer samples are rejected (and stay partial).

        Raises
        ------
        ValueError
            If the demonstration is too short, holds NaN or its times do not increase; the partial
            folder is kept so the user can inspect it.
        """
        n = demo.t.size
        if n < min_samples:
            raise ValueError(f"demo {name!r} has only {n} samples (at least {min_samples} needed); it was not saved")
        arrays = {
            "joint positions": demo.q,
            "left end-effector positions": demo.ee_left,
            "right end-effector positions": demo.ee_right,
            "left orientations": demo.quat_left,
            "right orientations": demo.quat_right,
        }
        for what, arr in arrays.items():
            if len(arr) != n or not np.all(np.isfinite(arr)):
                raise ValueError(f"demo {name!r} has NaN/inf or missing {what}; it was not saved")
        if np.any(np.diff(demo.t) <= 0):
            raise ValueError(f"demo {name!r} has non-increasing time stamps; it was not saved")
        partial = self.partial_dir(name)
        write_npz_atomic(
            partial / "demo.npz",
            format=np.array(DEMO_FORMAT),
            version=np.array(DEMO_VERSION),
            name=np.array(name),
            task=np.array(task),
            joint_names=np.array(demo.joint_names, dtype=str),
            t=np.asarray(demo.t, dtype=float),
            q=np.asarray(demo.q, dtype=float),
            ee_left=np.asarray(demo.ee_left, dtype=float),
            ee_right=np.asarray(demo.ee_right, dtype=float),
            quat_left=np.asarray(demo.quat_left, dtype=float),
            quat_right=np.asarray(demo.quat_right, dtype=float),
        )
        final = confined_path(self.root, name)
        partial.rename(final)
        return final

    def discard(self, name: str) -> None:
        """Remove the partial folder of an abandoned recording."""
        partial = self.partial_dir(name)
        if partial.exists():
            shutil.rmtree(partial)

    def delete(self, name: str) -> None:
        """Delete a demonstration (its bag and arrays).

        Raises
        ------
        ValueError
            If there is no such demonstration.
        """
        path = confined_path(self.root, name)
        if path.is_symlink() or not path.is_dir():
            raise ValueError(f"no demo named {name!r}" + (" (it is a symbolic link)" if path.is_symlink() else ""))
        shutil.rmtree(path)

    def next_name(self, task: str) -> str:
        """``<task>_<NNN>`` with the first free number."""
        safe_name(task, "task")
        used = {p.name.lstrip(".").removesuffix(".partial") for p in self.root.iterdir()}
        i = 0
        while f"{task}_{i:03d}" in used:
            i += 1
        return f"{task}_{i:03d}"

    def list(self, task: str = "") -> list[DemoInfo]:
        """Every demonstration (finished, partial or unreadable) of ``task`` (all if empty)."""
        out = []
        for path in sorted(self.root.iterdir()):
            info = self._info(path)
            if info is not None and (
                not task or (info.task == task if info.task else info.name.startswith(task + "_"))
            ):
                out.append(info)
        return out

    def _info(self, path: Path) -> DemoInfo | None:
        """What :meth:`list` reports about the entry ``path`` of the store (None: not a demonstration)."""
        if path.name.startswith(".") and path.name.endswith(".partial"):
            name = path.name[1:].removesuffix(".partial")
            return DemoInfo(name, "", 0, 0.0, str(path / "bag"), partial=True, problem="recording did not finish")
        if not path.is_dir():
            return None
        if path.is_symlink():  # never followed: it could lead out of the data directory
            return DemoInfo(path.name, "", 0, 0.0, "", problem="is a symbolic link; not used")
        try:
            data = self._read(path)
            t = np.asarray(data["t"], dtype=float).reshape(-1)
            info = DemoInfo(
                path.name, str(data["task"]), int(t.size), float(t[-1] - t[0]) if t.size else 0.0, str(path / "bag")
            )
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            what = (
                str(exc) if isinstance(exc, ValueError) else f"{path / 'demo.npz'} lacks or has a malformed field {exc}"
            )
            return DemoInfo(path.name, "", 0, 0.0, str(path / "bag"), problem=what)
        info.problem = bag_problem(path / "bag")  # a damaged recording is reported and not used
        return info

    def _read(self, path: Path) -> dict[str, np.ndarray]:
        return read_demo(path / "demo.npz")

    def load(self, name: str) -> dict[str, np.ndarray]:
        """Arrays of one demonstration (``t``, ``q``, ``ee_left``, ``ee_right``, ...).

        Raises
        ------
        ValueError
            If it does not exist, is partial, or its file is corrupt.
        """
        path = confined_path(self.root, name)
        if not path.is_dir():
            partial = self.partial_dir(name)
            raise ValueError(f"demo {name!r} " + ("did not finish recording" if partial.exists() else "does not exist"))
        return self._read(path)

    def get(self, name: str) -> tuple[str, dict[str, np.ndarray]]:
        """Task and ``demo.npz`` entries of a demonstration :meth:`list` reports as usable.

        Raises
        ------
        ValueError
            Naming the demonstration: it does not exist, did not finish recording, is a symbolic link, or its
            arrays or bag are unreadable.
        """
        info = self._info(self.root / safe_name(name, "demo name"))
        if info is None and self.partial_dir(name).exists():
            info = self._info(self.partial_dir(name))
        if info is None:
            raise ValueError(f"demo {name!r} does not exist")
        return info.task, self._usable(info)

    def _usable(self, info: DemoInfo) -> dict[str, np.ndarray]:
        """The ``demo.npz`` entries of a listed demonstration; ValueError naming it and why it is not usable."""
        if info.partial:
            raise ValueError(f"demo {info.name!r} did not finish recording")
        if info.problem:
            raise ValueError(f"demo {info.name!r} is unusable: {info.problem}")
        return self._read(self.root / info.name)

    def load_task(self, task: str, n_steps: int) -> TaskDemos:
        """The usable demonstrations of a task, resampled uniformly in phase (see :func:`collect_task_demos`).

        Raises
        ------
        ValueError
            If fewer than 2 usable demonstrations remain (the messages say why).
        """
        demos: list[tuple[str, Mapping[str, np.ndarray] | str]] = []
        for info in self.list(task):
            try:
                demos.append((info.name, self._usable(info)))
            except ValueError as exc:
                demos.append((info.name, str(exc)))
        return collect_task_demos(task, demos, n_steps)


def read_demo(path: Path) -> dict[str, np.ndarray]:
    """The entries of a ``demo.npz`` (or of a run's copy of one), its format and version checked.

    Raises
    ------
    ValueError
        If it is unreadable, not a symlearn demo, or of another version.
    """
    data = read_npz(path)
    if str(data.get("format", "")) != DEMO_FORMAT:
        raise ValueError(f"{path} is not a symlearn demo")
    if "version" not in data or data["version"].shape != () or int(data["version"]) != DEMO_VERSION:
        raise ValueError(f"{path} has version {data.get('version')!r}, expected {DEMO_VERSION}")
    return data


def save_demo_copies(folder: Path, demos: TaskDemos) -> None:
    """Write the ``demo.npz`` entries of each demonstration ``demos`` used to ``<folder>/<name>.npz`` (a run's copy).

    Raises
    ------
    ValueError
        If a name is not a plain file name.
    """
    for name, arrays in demos.arrays.items():
        folder.mkdir(parents=True, exist_ok=True)
        write_npz_atomic(confined_path(folder, f"{name}.npz"), **arrays)


def load_demo_copies(folder: Path, task: str, names: Iterable[str], n_steps: int) -> TaskDemos:
    """The :class:`TaskDemos` of the copies :func:`save_demo_copies` wrote (``names``, in that order).

    Raises
    ------
    ValueError
        If fewer than 2 of them are usable.
    """
    demos: list[tuple[str, Mapping[str, np.ndarray] | str]] = []
    for name in names:
        try:
            demos.append((name, read_demo(confined_path(folder, f"{name}.npz"))))
        except ValueError as exc:
            demos.append((name, str(exc)))
    return collect_task_demos(task, demos, n_steps)


def _resampled(name: str, data: Mapping[str, np.ndarray], n_steps: int) -> tuple[np.ndarray, ...]:
    """Left and right paths (n_steps, 3) resampled in phase and start orientations (4,) of a demonstration.

    Raises
    ------
    ValueError, KeyError, TypeError, IndexError
        If an array is missing, malformed, too short, not finite, or its times do not increase.
    """
    t = finite_array(data["t"], f"demo {name!r} times", ndim=1)
    left = finite_array(data["ee_left"], f"demo {name!r} left path", shape=(t.size, 3))
    right = finite_array(data["ee_right"], f"demo {name!r} right path", shape=(t.size, 3))
    if t.size < MIN_SAMPLES:
        raise ValueError(f"demo {name!r} has only {t.size} samples")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"demo {name!r} has non-increasing time stamps")
    quat = [
        finite_array(data[f"quat_{arm}"], f"demo {name!r} {arm} orientation", shape=(None, 4), min_len=1)[0]
        for arm in ("left", "right")
    ]
    if not all(abs(np.linalg.norm(qa) - 1.0) < 1e-3 for qa in quat):
        raise ValueError(f"demo {name!r} orientations are not unit quaternions")
    grid = np.linspace(t[0], t[-1], n_steps)
    left = np.stack([np.interp(grid, t, left[:, d]) for d in range(3)], axis=1)
    right = np.stack([np.interp(grid, t, right[:, d]) for d in range(3)], axis=1)
    return left, right, quat[0], quat[1]


def collect_task_demos(
    task: str, demos: Iterable[tuple[str, Mapping[str, np.ndarray] | str]], n_steps: int
) -> TaskDemos:
    """The usable demonstrations of a task, resampled uniformly in phase, wherever their arrays come from.

    Each demonstration's end-effector paths are resampled (linear interpolation in time) to ``n_steps``
    samples from its first to its last sample, so demonstrations of different durations share the phase
    [0, 1] the ProMPs use.

    Parameters
    ----------
    task : str
        The task (for the error message).
    demos : iterable of (str, mapping or str)
        Each demonstration's name and either its ``demo.npz`` entries (``t`` (N,), ``ee_left``/``ee_right``
        (N, 3), ``quat_left``/``quat_right`` (N, 4), ...) or why it cannot be used; checked and skipped here.
    n_steps : int
        Samples of the resampled paths.

    Returns
    -------
    TaskDemos

    Raises
    ------
    ValueError
        If fewer than 2 usable demonstrations remain (the messages say why).
    """
    used: list[tuple[str, Mapping[str, np.ndarray], tuple[np.ndarray, ...]]] = []
    problems = []
    for name, data in demos:
        if isinstance(data, str):
            problems.append(f"demo {name!r} skipped: {data}")
            continue
        try:
            used.append((name, data, _resampled(name, data, n_steps)))
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            why = exc if isinstance(exc, ValueError) else f"missing or malformed {exc}"
            problems.append(f"demo {name!r} skipped: {why}")
    if len(used) < 2:
        detail = "; ".join(problems) or "none recorded"
        raise ValueError(f"task {task!r} needs at least 2 usable demos, found {len(used)} ({detail})")
    left, right, quat_left, quat_right = (np.stack([u[2][i] for u in used]) for i in range(4))
    arrays = {name: dict(data) for name, data, _ in used}
    return TaskDemos(left, right, [u[0] for u in used], problems, quat_left, quat_right, arrays)
