"""reward_evaluator: scores rollouts from the arms' results and the Kinect topics.

Service ``~/evaluate`` (symlearn_msgs/EvaluateRollout) takes the task and both
arms' RolloutResults and returns the RolloutReward (also published on
``~/rewards``):

* path tasks (``path_plane``, ``path_sphere``, ``path_cylinder``, ``valve``):
  eq. (10) on the *executed* end-effector paths, R = -100 Σ_t ‖x_ref - m_t‖²
  (valve: both grips against their rim paths);
* ``towel_fold``: R = R_acc + R_shape + R_wrinkle (eqs. 11-12) from the first
  colour + depth frame of ``/camera/color/image_raw`` and
  ``/camera/depth/image_raw`` (REP 118: rgb8 or bgr8; 32FC1 in metres or
  16UC1 in millimetres), paired by stamp, stamped at least
  ``settle_time`` after the rollout ended, and the commanded joint
  accelerations of both arms. The frames before and after are saved as PNG
  under ``<data_dir>/rollouts/``, and the colour frames from the rollout's
  start to the scoring frame as an MP4 video beside them (half size, at the
  camera's rate: it plays in sim time).

The camera subscriptions are reliable while their publishers are (the
simulated Kinect: no frame lost) and best effort once a publisher is (a
camera driver's sensor-data profile); see
:class:`~symlearn_ros.nodes.common.MatchedSubscription`.
"""

from __future__ import annotations

import bisect
import threading
from collections import deque
from pathlib import Path

import cv2
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from symlearn_msgs.msg import RolloutResult, RolloutReward
from symlearn_msgs.srv import EvaluateRollout
from symlearn_ros.experiments.path_tasks import make_path_task, perturb_surface
from symlearn_ros.nodes.common import (
    IMAGE_QOS,
    MatchedSubscription,
    Param,
    declare_parameters,
    points_to_array,
    run_node,
    time_to_ns,
)
from symlearn_ros.perception.towel_reward import fit_rectangle, r_wrinkle, segment_towel, towel_reward
from symlearn_ros.storage import confined_path, safe_name
from symlearn_ros.tasks import check_task
from symlearn_ros.video import write_mp4

PARAMS = [
    Param("data_dir", "symlearn_data", "data directory; rollout images go to <data_dir>/rollouts"),
    Param("settle_time", 1.0, "towel: sim seconds after the rollout's end before the scoring frame", range=(0.0, 60.0)),
    Param("image_timeout", 60.0, "towel: wall seconds to wait for the scoring frame", range=(0.0, 3600.0)),
    Param(
        "frame_window",
        4.0,
        "towel: sim seconds of colour + depth frames kept for scoring (the scoring frame must still be there when "
        "the learner asks: the sim runs on while a rollout's results travel)",
        range=(0.2, 60.0),
    ),
    Param("save_images", True, "towel: save the before/after colour frames and the video of every rollout"),
    Param(
        "true_surface_seed",
        -1,
        "path tasks: -1 scores against the task's design surface; >= 0 against its perturbation with this seed (the "
        "'unknown' case)",
        range=(-1, 2**31 - 1),
    ),
]

#: Colour thumbnails kept for "before" images (one per frame, ~12 s at 5 Hz).
THUMBNAILS = 60
#: Nanoseconds per second (frame stamps are compared in integer ns).
NS = 1_000_000_000


def _image_array(msg: Image) -> np.ndarray:
    """sensor_msgs/Image → colour (H, W, 3) uint8 RGB, or depth (H, W) float32 [m].

    The encodings of REP 118 that the simulated Kinect and camera drivers publish: colour rgb8 or bgr8,
    depth 32FC1 in metres or 16UC1 in millimetres (0: no reading, NaN here).
    """
    if msg.encoding in ("rgb8", "bgr8"):
        pixels = (
            np.frombuffer(msg.data, dtype=np.uint8)
            .reshape(msg.height, msg.step)[:, : 3 * msg.width]
            .reshape(msg.height, msg.width, 3)
        )
        return pixels if msg.encoding == "rgb8" else pixels[..., ::-1]
    if msg.encoding == "32FC1":
        row = np.frombuffer(msg.data, dtype=np.float32).reshape(msg.height, msg.step // 4)
        return row[:, : msg.width]
    if msg.encoding == "16UC1":
        millimetres = np.frombuffer(msg.data, dtype=np.uint16).reshape(msg.height, msg.step // 2)[:, : msg.width]
        return np.where(millimetres == 0, np.nan, millimetres * 1e-3).astype(np.float32)
    raise ValueError(f"unsupported image encoding {msg.encoding!r} (need rgb8 / bgr8 / 32FC1 / 16UC1)")


class StampedFrames:
    """Colour + depth frames (stamp [ns], rgb, depth) paired by stamp, in stamp order, the newest ``window``.

    The two images come on two topics, and a callback of one may run first: either half waits for the
    other (a depth image taken first was dropped, and the scoring frame was then the next one, with
    other depth noise), and a frame is not the first after a time while an earlier one lacks a half.
    """

    def __init__(self) -> None:
        self.frames: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self.pending: dict[int, dict[str, np.ndarray]] = {}  # a colour or depth image waiting for its other half

    def add(self, t: int, kind: str, image: np.ndarray, window: int) -> tuple[bool, list[int]]:
        """Add ``image`` ("rgb" or "depth") of stamp ``t``, keeping ``window`` [ns]: whether its frame is
        complete, and the stamps of halves given up (older than the window without their other half)."""
        halves = self.pending.setdefault(t, {})
        halves[kind] = image
        lost = [k for k in self.pending if k < t - window]
        for old in lost:
            del self.pending[old]
        if len(halves) < 2:
            return False, lost
        del self.pending[t]
        bisect.insort(self.frames, (t, halves["rgb"], halves["depth"]), key=lambda frame: frame[0])
        while self.frames[0][0] < self.frames[-1][0] - window:
            self.frames.popleft()
        return True, lost

    def first_after(self, t: int) -> tuple[int, np.ndarray, np.ndarray] | None:
        """The first frame stamped at or after ``t`` [ns], or None (none yet, or an earlier one lacks a half)."""
        frame = next((f for f in self.frames if f[0] >= t), None)
        return None if frame is None or any(t <= k < frame[0] for k in self.pending) else frame

    def missing_before(self, t: int) -> int | None:
        """The stamp [ns] of the frame before the one at ``t`` if frames between them are missing (a gap of more
        than 1.5 times the usual spacing: lost before they reached this buffer), else None."""
        stamps = [f[0] for f in self.frames]
        i = stamps.index(t)
        if i == 0 or len(stamps) < 3:
            return None
        return stamps[i - 1] if t - stamps[i - 1] > 1.5 * float(np.median(np.diff(stamps))) else None


class RewardEvaluator(Node):
    """Reward evaluator (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("reward_evaluator")
        self.p = declare_parameters(self, PARAMS)
        self.rollout_dir = Path(self.p["data_dir"]) / "rollouts"
        self.lock = threading.Lock()
        self.frame_arrived = threading.Condition(self.lock)
        # Stamps in integer ns: the scoring frame is the one at the rollout's end + settle_time, to the step.
        self.frames = StampedFrames()
        self.thumbnails: deque[tuple[int, np.ndarray]] = deque(maxlen=THUMBNAILS)
        self.K: np.ndarray | None = None
        self.tasks = {}
        image_group = MutuallyExclusiveCallbackGroup()
        self.camera = [
            MatchedSubscription(
                self, Image, "/camera/color/image_raw", lambda m: self._on_image(m, "rgb"), IMAGE_QOS, image_group
            ),
            MatchedSubscription(
                self, Image, "/camera/depth/image_raw", lambda m: self._on_image(m, "depth"), IMAGE_QOS, image_group
            ),
            MatchedSubscription(self, CameraInfo, "/camera/depth/camera_info", self._on_info, IMAGE_QOS, image_group),
        ]
        self.pub_reward = self.create_publisher(RolloutReward, "~/rewards", 10)
        self.create_service(EvaluateRollout, "~/evaluate", self._on_evaluate, callback_group=ReentrantCallbackGroup())
        self.get_logger().info("reward evaluator ready")

    # ------------------------------------------------------------ camera
    def _on_info(self, msg: CameraInfo) -> None:
        K = np.array(msg.k, dtype=float).reshape(3, 3)
        with self.lock:
            self.K = K
            self.frame_arrived.notify_all()

    def _on_image(self, msg: Image, kind: str) -> None:
        """A colour ("rgb") or depth ("depth") image: a colour one is also a thumbnail; see :class:`StampedFrames`."""
        t = time_to_ns(msg.header.stamp)
        try:
            image = _image_array(msg).copy()
        except ValueError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=10.0)
            return
        with self.lock:
            if kind == "rgb":
                small = (image.shape[1] // 2, image.shape[0] // 2)
                self.thumbnails.append((t, cv2.resize(image, small, interpolation=cv2.INTER_AREA)))
            complete, lost = self.frames.add(t, kind, image, round(self.p["frame_window"] * NS))
            if complete:
                self.frame_arrived.notify_all()
        for stamp in lost:
            self.get_logger().warning(f"the frame at t = {stamp / NS:.3f} s lost one of its images: not scored")

    def _frame_after(self, t: int) -> tuple[int, np.ndarray, np.ndarray]:
        """The first colour + depth frame stamped at or after sim time ``t`` [ns], waiting up to ``image_timeout``
        for it and for the camera info (its three topics arrive in any order: a frame may come before the first
        camera info)."""
        with self.frame_arrived:
            found = self.frame_arrived.wait_for(
                lambda: self.K is not None and self.frames.first_after(t), self.p["image_timeout"]
            )
            frame = found or None
            dropped = frame is not None and frame is self.frames.frames[0] and frame[0] > t + NS // 2
            gap = None if frame is None or dropped else self.frames.missing_before(frame[0])
        if gap is not None:
            self.get_logger().warning(
                f"frames between t = {gap / NS:.3f} s and {frame[0] / NS:.3f} s never arrived (the evaluator fell "
                "behind its camera queue?): scored the one after them (a run with this seed may not repeat)"
            )
        if frame is not None:
            if dropped:  # the frames at t had left the window before the learner asked
                self.get_logger().warning(
                    f"the frame at t = {t / NS:.2f} s was older than frame_window when asked for; scored the one at "
                    f"{frame[0] / NS:.2f} s (a run with this seed may not repeat)"
                )
            return frame
        if self.K is None:
            raise TimeoutError(f"no /camera/depth/camera_info received within {self.p['image_timeout']} s")
        raise TimeoutError(
            f"no camera frame stamped after t = {t / NS:.2f} s within {self.p['image_timeout']} s (is the towel "
            "scene loaded?)"
        )

    def _thumbnail_before(self, t: int) -> np.ndarray | None:
        with self.lock:
            before = [img for stamp, img in self.thumbnails if stamp <= t]
        return before[-1] if before else None

    def _write_video(self, rollout_id: str, start: int, end: int) -> None:
        """The thumbnails stamped in [start, end] [ns] as ``<rollout_id>.mp4``, at the rate they came."""
        with self.lock:
            # One frame per stamp: a frame that comes twice (a publisher sending it again) adds no time.
            shots = list({stamp: img for stamp, img in self.thumbnails if start <= stamp <= end}.items())
        if len(shots) < 2:
            return
        fps = NS / float(np.median(np.diff([stamp for stamp, _ in shots])))
        write_mp4(confined_path(self.rollout_dir, f"{rollout_id}.mp4"), [img for _, img in shots], fps)

    # ----------------------------------------------------------- scoring
    def _path_task(self, name: str):
        if name not in self.tasks:
            task = make_path_task(name)
            seed = self.p["true_surface_seed"]
            if seed >= 0:
                task = task.with_surface(perturb_surface(task.surface, task.anchor, np.random.default_rng(seed)))
            self.tasks[name] = task
        return self.tasks[name]

    def _score_path(
        self, task_name: str, left: RolloutResult, right: RolloutResult
    ) -> tuple[float, dict[str, float], dict[str, float]]:
        task = self._path_task(task_name)
        xl, xr = points_to_array(left.executed_positions), points_to_array(right.executed_positions)
        if xl.shape != (task.n_steps, 3) or xr.shape != (task.n_steps, 3):
            raise ValueError(
                f"{task_name} needs {task.n_steps} executed positions per arm, got {len(xl)} and {len(xr)}"
            )
        value = float(task.reward(xl, xr))
        mid = 0.5 * (xl + xr)
        rms = (
            float(np.sqrt(np.mean(np.sum((mid - task.reference) ** 2, axis=1))))
            if task.objective == "midpoint"
            else float("nan")
        )
        return value, {task.objective: value}, {"midpoint_rms_error": rms}

    def _score_towel(
        self, left: RolloutResult, right: RolloutResult, rollout_id: str
    ) -> tuple[float, dict[str, float], dict[str, float]]:
        n = len(left.joint_accelerations) // 7
        if n == 0 or len(right.joint_accelerations) != 7 * n:
            raise ValueError("towel_fold needs the joint accelerations of both arms, with the same number of samples")
        acc = np.hstack([np.reshape(left.joint_accelerations, (n, 7)), np.reshape(right.joint_accelerations, (n, 7))])
        start = time_to_ns(left.start_time)
        end = start + round((n - 1) * left.dt * NS)
        stamp, rgb, depth = self._frame_after(end + round(self.p["settle_time"] * NS))
        total, terms = towel_reward(rgb, depth, self.K, acc)
        mask = segment_towel(rgb)
        fit = fit_rectangle(mask, depth, self.K)
        metrics = {
            "side_a": fit.a,
            "side_b": fit.b,
            "fill_ratio": fit.ratio,
            "wrinkle_slope": -r_wrinkle(depth, mask, self.K, wrinkle_weight=1.0),
            "frame_time": stamp / NS,
        }
        if self.p["save_images"]:
            self.rollout_dir.mkdir(parents=True, exist_ok=True)
            before = self._thumbnail_before(start)
            if before is not None:
                cv2.imwrite(
                    str(confined_path(self.rollout_dir, f"{rollout_id}_before.png")),
                    cv2.cvtColor(before, cv2.COLOR_RGB2BGR),
                )
            cv2.imwrite(
                str(confined_path(self.rollout_dir, f"{rollout_id}_after.png")), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            )
            self._write_video(rollout_id, start, stamp)
        return float(total), terms, metrics

    def _on_evaluate(
        self, request: EvaluateRollout.Request, response: EvaluateRollout.Response
    ) -> EvaluateRollout.Response:
        r = response.reward
        r.rollout_id, r.task = request.left.rollout_id, request.task
        r.header.stamp = request.left.start_time
        try:
            task = check_task(request.task)
            safe_name(r.rollout_id, "rollout_id")
            if request.right.rollout_id != r.rollout_id:
                raise ValueError(
                    f"left and right results belong to different rollouts ({r.rollout_id!r} vs "
                    f"{request.right.rollout_id!r})"
                )
            if not (request.left.success and request.right.success):
                raise ValueError(
                    f"the rollout failed: left: {request.left.message or 'ok'}; right: {request.right.message or 'ok'}"
                )
            if task == "towel_fold":
                reward, terms, metrics = self._score_towel(request.left, request.right, r.rollout_id)
            else:
                reward, terms, metrics = self._score_path(task, request.left, request.right)
            r.reward = reward
            r.term_names, r.term_values = list(terms), [float(v) for v in terms.values()]
            r.metric_names, r.metric_values = list(metrics), [float(v) for v in metrics.values()]
            if not np.isfinite(r.reward):
                raise ValueError(f"the reward is not finite ({r.reward})")
            r.success, r.message = True, "ok"
            details = [f"{k} {v:.4g}" for k, v in terms.items()] + [f"{k} {v:.10g}" for k, v in metrics.items()]
            self.get_logger().info(f"rollout {r.rollout_id!r}: reward {r.reward:.4f} ({', '.join(details)})")
        except (ValueError, TimeoutError) as exc:
            r.success, r.message, r.reward = False, str(exc), float("nan")
            self.get_logger().warning(f"rollout {r.rollout_id!r} not scored: {exc}")
        except Exception as exc:
            r.success, r.message, r.reward = False, f"scoring failed: {type(exc).__name__}: {exc}", float("nan")
            self.get_logger().error(f"rollout {r.rollout_id!r} not scored: {r.message}")
        self.pub_reward.publish(r)
        return response


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros reward_evaluator``)."""
    return run_node(RewardEvaluator, "reward_evaluator", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())
