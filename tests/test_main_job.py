"""The main job: its learning check (last iteration against START's confidence interval) and its report folder."""

import argparse

import numpy as np
import pytest

from sim_bridge.main_job import learning_check, run


def _history(*iterations):
    return [{"rewards": list(r)} for r in iterations]


def test_a_run_learned_when_its_last_iteration_beats_start_by_more_than_starts_ci_half_width():
    start = [-3.0, -4.0, -5.0, -4.0, -4.0]
    check = learning_check(_history(start, [-3.5] * 5, [-2.0, -2.5, -2.0, -2.2, -2.1]))
    half = 2.776 * np.std(start, ddof=1) / np.sqrt(5)  # Student t, 4 degrees of freedom
    assert check["start"] == pytest.approx(-4.0) and check["start_half_width"] == pytest.approx(half, rel=1e-3)
    assert check["gain"] == pytest.approx(-2.16 + 4.0) and check["learned"]
    # Inside START's interval: no evidence of learning.
    assert not learning_check(_history(start, [-3.5, -3.2, -3.8, -3.4, -3.6]))["learned"]


def test_rollouts_not_executed_are_counted_per_iteration_and_left_out_of_the_means():
    nan = float("nan")
    check = learning_check(_history([-4.0] * 9 + [nan], [-2.0, nan, -2.0, -2.0, nan, -2.0, -2.0, -2.0, -2.0, -2.0]))
    assert check["worst_not_executed"] == pytest.approx(0.2) and not check["executed_ok"]
    assert check["end"] == pytest.approx(-2.0)
    assert learning_check(_history([-4.0] * 9 + [nan], [-2.0] * 10))["executed_ok"]  # 1 in 10 is allowed


def test_a_report_folder_with_an_earlier_jobs_demonstrations_is_refused_before_any_node_starts(tmp_path, capsys):
    """The learner learns from every demonstration of the task in its data folder: a reused --out would mix
    an earlier job's demonstrations into this one's (5 became 10), and the report would not say so."""
    (tmp_path / "data" / "demos" / "towel_fold_000").mkdir(parents=True)
    code = run(argparse.Namespace(out=str(tmp_path), quick=True, seed=0))
    assert code == 2
    err = capsys.readouterr().err
    assert "already holds demonstrations" in err and str(tmp_path / "data" / "demos") in err
    assert not (tmp_path / "logs").exists()  # no node was started
