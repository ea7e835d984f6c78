"""Demonstrations over ROS (issue 12): the recorder's ``~/get`` and a learner with a data folder of its own.

* GetDemo carries a ``demo.npz`` bit for bit (serialized as DDS sends it), and the learner's
  :class:`~symlearn_ros.nodes.demo_source.RecorderDemos` rebuilds the very TaskDemos, skip
  messages included, that ``DemoStore.load_task`` reads from the recorder's folder;
* over real DDS, a learner with an empty data folder B learns from a recorder with folder A:
  its run keeps a copy of the demos it used (A's arrays, bit for bit), its configuration is
  the one a learner reading A's files makes, B gets no ``demos/`` folder, and the run is
  stopped, resumed and completed (report included) with the recorder gone;
* an unknown or partial name gets success=false naming it; a learner whose recorder is absent
  refuses StartLearning naming the service; one with ``demo_source`` ``files`` does not need it.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from nodesys import node_system
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from reliability_helpers import wait_for, write_teacher_demos
from std_srvs.srv import Trigger

from symlearn_msgs.msg import LearningProgress
from symlearn_msgs.srv import GetDemo, LearningStatus, ListDemos, StartLearning
from symlearn_ros.demos import DEMO_ARRAYS, DemoStore, collect_task_demos, read_demo
from symlearn_ros.nodes.demo_source import call_read_service, fill_demo_response, response_arrays
from symlearn_ros.run import RunConfig, start_run
from symlearn_ros.tasks import task_spec

TASK = "path_plane"
N_STEPS = task_spec(TASK).n_steps
SERVICES = ("/learner/start_learning", "/demo_recorder/get", "/sim_bridge/reset", "/reward_evaluator/evaluate")


def recorded_folder(data: Path) -> DemoStore:
    """Four teacher demos of the planar path, and three the learner must skip: partial, damaged bag, short path."""
    write_teacher_demos(data, TASK, 4)
    store = DemoStore(data)
    store.begin(f"{TASK}_004").close()  # a recording that never finished
    for name, damage in ((f"{TASK}_005", "bag"), (f"{TASK}_006", "path")):
        shutil.copytree(store.root / f"{TASK}_001", store.root / name)
        arrays = {**read_demo(store.root / name / "demo.npz"), "name": np.array(name)}
        if damage == "bag":
            (store.root / name / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
        else:
            arrays["ee_left"] = arrays["ee_left"][:-7]
        np.savez(store.root / name / "demo.npz", **arrays)
    return store


def assert_same_arrays(got: dict, want: dict) -> None:
    """Same entries, dtypes, shapes and bytes (float64 bit for bit)."""
    assert sorted(got) == sorted(want)
    for key in want:
        assert got[key].dtype == want[key].dtype and got[key].shape == want[key].shape, key
        assert got[key].tobytes() == want[key].tobytes(), key


def test_get_demo_carries_the_arrays_bit_for_bit_and_rebuilds_the_same_task_demos(tmp_path):
    store = recorded_folder(tmp_path)
    demos = []
    for info in store.list(TASK):
        response = GetDemo.Response()
        try:
            fill_demo_response(response, *store.get(info.name))
            response.success = True
        except ValueError as exc:
            response.message = str(exc)
        got = deserialize_message(serialize_message(response), GetDemo.Response)  # as DDS carries it
        demos.append((info.name, response_arrays(got, info.name) if got.success else got.message))
        if got.success:
            assert_same_arrays(demos[-1][1], store.get(info.name)[1])
            assert [d.label for d in got.arrays[list(got.array_names).index("q")].layout.dim] == ["samples", "joints"]
    remote, local = collect_task_demos(TASK, demos, N_STEPS), store.load_task(TASK, N_STEPS)
    assert remote.names == local.names == [f"{TASK}_{i:03d}" for i in range(4)]
    assert remote.problems == local.problems and len(local.problems) == 3
    for key in ("left", "right", "quat_left", "quat_right"):
        assert getattr(remote, key).tobytes() == getattr(local, key).tobytes()
    assert sorted(remote.arrays) == remote.names and set(DEMO_ARRAYS) <= set(remote.arrays[f"{TASK}_000"])


def _status(client, run_id: str) -> LearningProgress | None:
    status = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=run_id), 30.0)
    return status.progress if status.found else None


def _wait_state(client, run_id: str, states: tuple[int, ...], timeout: float) -> LearningProgress:
    return wait_for(
        lambda: (p := _status(client, run_id)) is not None and p.state in states and p,
        timeout,
        f"run {run_id} to reach state {states}",
        1.0,
    )


@pytest.mark.timeout(900)
def test_a_learner_with_its_own_data_folder_learns_from_the_recorders_demos(tmp_path):
    folder_a, folder_b = tmp_path / "recorder_data", tmp_path / "learner_data"
    store = recorded_folder(folder_a)
    params = {
        "demo_recorder": {"data_dir": str(folder_a)},
        "learner": {"data_dir": str(folder_b), "demo_source": "recorder"},
    }
    request = StartLearning.Request(strategy="SL", task=TASK, surface="plane", n_updates=1, n_rollouts=2, seed=3)
    with node_system(tmp_path, params=params, wait_services=SERVICES) as (system, client):
        for name, why in ((f"{TASK}_999", "does not exist"), (f"{TASK}_004", "did not finish recording")):
            got = client.call(GetDemo, "/demo_recorder/get", GetDemo.Request(name=name))
            assert not got.success and repr(name) in got.message and why in got.message, got.message
            assert list(got.arrays) == []

        response = client.call(StartLearning, "/learner/start_learning", request, 120.0)
        assert response.accepted, response.message
        assert "4 demos used, 3 skipped" in response.message, response.message
        assert client.call(Trigger, "/learner/stop", Trigger.Request()).success
        stopped = _wait_state(client, response.run_id, (LearningProgress.STATE_STOPPED,), 300)
        assert stopped.update_index == 0 and not stopped.rewards

        system.kill("demo_recorder")  # resuming and reporting need the run's own copy only
        resumed = client.call(
            StartLearning, "/learner/start_learning", StartLearning.Request(resume_run_id=response.run_id), 60.0
        )
        assert resumed.accepted, resumed.message
        final = _wait_state(
            client, response.run_id, (LearningProgress.STATE_COMPLETED, LearningProgress.STATE_FAILED), 600
        )
        assert final.state == LearningProgress.STATE_COMPLETED, final.message
        assert system.dead() == ["demo_recorder"]

    run_dir = folder_b / "runs" / response.run_id
    assert (run_dir / "report.md").is_file()
    assert not (folder_b / "demos").exists(), "the learner made a demos folder of its own"
    state = json.loads((run_dir / "state.json").read_text())
    assert state["status"] == "completed"
    used = store.load_task(TASK, N_STEPS)
    assert sorted(p.name for p in (run_dir / "demos").iterdir()) == [f"{name}.npz" for name in used.names]
    for name in used.names:
        assert_same_arrays(read_demo(run_dir / "demos" / f"{name}.npz"), store.get(name)[1])
    # A learner reading folder A itself makes the same run.
    config = RunConfig("SL", TASK, "plane", 1, 2, 0, 0.0, 3)
    reference = start_run(tmp_path / "files_runs", config, used)
    for key in ("config", "demos", "demo_problems", "orientation_left", "orientation_right", "n_params"):
        assert state[key] == reference.state[key], key
    for arm in ("left", "right"):
        with np.load(run_dir / f"promp_{arm}.npz") as got, np.load(reference.run_dir / f"promp_{arm}.npz") as want:
            assert_same_arrays(dict(got), dict(want))


@pytest.mark.parametrize("source", ["recorder", "files"])
def test_without_a_recorder_a_recorder_learner_refuses_naming_the_service_a_files_one_starts(tmp_path, source):
    data = tmp_path / "data"
    if source == "files":
        write_teacher_demos(data, TASK, 4)
    params = {"learner": {"demo_source": source, "service_timeout": 2.0}}
    with node_system(tmp_path, ["learner"], params, wait_services=("/learner/start_learning",)) as (_system, client):
        request = StartLearning.Request(strategy="DL", task=TASK, n_updates=1, n_rollouts=2, seed=1)
        response = client.call(StartLearning, "/learner/start_learning", request, 60.0)
        if source == "recorder":
            assert not response.accepted and "/demo_recorder/list" in response.message, response.message
            assert "demo_source" in response.message
        else:
            assert response.accepted, response.message
            assert client.call(Trigger, "/learner/stop", Trigger.Request()).success
            assert len(list((data / "runs" / response.run_id / "demos").glob("*.npz"))) == 4


class StaleThenLiveClient:
    """A service client whose first ``lost`` requests reach no one (the killed server's endpoints), then answered."""

    def __init__(self, lost: int, answer: object) -> None:
        self.lost, self.answer, self.sent = lost, answer, 0

    def wait_for_service(self, timeout_sec: float) -> bool:
        return True  # a dead server's endpoints still count until its lease ends

    def call_async(self, _request: object) -> Future:
        self.sent += 1
        future = Future()
        if self.sent > self.lost:
            future.set_result(self.answer)
        return future


def test_a_request_that_reached_only_a_killed_recorder_is_sent_again_until_the_time_out():
    """Seen in a clean-clone CI run: the recorder was killed and restarted, and the learner's list request went
    to the dead one's endpoints only; it was never delivered to the new one, and learning was refused."""
    answer = ListDemos.Response(names=["a"])
    client = StaleThenLiveClient(lost=2, answer=answer)
    assert call_read_service(client, ListDemos.Request(), "/demo_recorder/list", 4.0) is answer and client.sent == 3
    never = StaleThenLiveClient(lost=10**6, answer=answer)
    with pytest.raises(ValueError, match=r"/demo_recorder/list.*sent 2 times in 2 s.*is /demo_recorder running"):
        call_read_service(never, ListDemos.Request(), "/demo_recorder/list", 2.0)
