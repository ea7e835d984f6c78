"""Path tasks and the Table I study: demonstrations, rewards, surfaces, determinism and outputs."""

import argparse
import json
from dataclasses import replace

import numpy as np
import pytest

from symlearn_ros.estimation import estimate_surface
from symlearn_ros.experiments import table1
from symlearn_ros.experiments.path_tasks import (
    TASK_NAMES,
    WORKSPACE,
    make_path_task,
    midpoint_reward,
    move_surface,
    perturb_surface,
    project_onto,
)
from symlearn_ros.experiments.study import seeded_rng
from symlearn_ros.surfaces import ComposedSymmetry, Cylinder, Plane, Sphere


def test_paper_tables_ship_table_one_as_printed():
    paper = table1.load_paper_tables()
    assert set(paper["table1"]) == {f"{g}_{k}" for g in ("plane", "sphere", "cylinder") for k in ("known", "unknown")}
    for key, methods in paper["table1"].items():
        assert set(methods) == {"DL", "SL" if key.endswith("_known") else "RSL"}
        for entry in methods.values():
            assert entry["at"] == list(table1.AT) and len(entry["mean"]) == len(entry["std"]) == 6
    assert paper["table1"]["plane_known"]["DL"]["mean"][0] == -104.8
    assert paper["table1"]["cylinder_unknown"]["RSL"]["mean"][5] == -0.1868
    assert paper["table2"]["towel_fold"]["RSL"]["std"][5] == 0.05


@pytest.mark.parametrize("name", TASK_NAMES)
def test_demos_are_in_the_workspace_and_only_roughly_symmetric(name):
    task = make_path_task(name)
    left, right = task.demos(5, np.random.default_rng(0))
    assert left.shape == right.shape == (5, 100, 3)
    both = np.concatenate([left, right]).reshape(-1, 3)
    assert np.all(both >= WORKSPACE[:, 0]) and np.all(both <= WORKSPACE[:, 1])
    assert np.all(left[..., 1] > 0) and np.all(right[..., 1] < 0)
    asym = np.sqrt(np.mean(np.sum((right - task.surface.reflect(left)) ** 2, axis=-1), axis=1))
    assert np.all(asym > 0.005) and np.all(asym < 0.05)
    again = task.demos(5, np.random.default_rng(0))
    np.testing.assert_array_equal(again[0], left)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_reward_is_zero_on_target_and_eq_10_off_target(name):
    task = make_path_task(name)
    if task.reference_right is None:
        left, right = task.reference + [0.0, 0.2, 0.0], task.reference - [0.0, 0.2, 0.0]
        offset = np.array([0.01, -0.02, 0.03])
        expected = -100.0 * task.n_steps * np.sum((offset / 2) ** 2)  # only the left hand moved
    else:
        left, right = task.reference, task.reference_right
        offset = np.array([0.01, -0.02, 0.03])
        expected = -0.5 * 100.0 * task.n_steps * np.sum(offset**2)
    assert task.reward(left, right) == pytest.approx(0.0, abs=1e-20)
    batch = np.stack([left, left + offset])
    rewards = task.reward(batch, np.stack([right, right]))
    assert rewards.shape == (2,)
    assert rewards[1] == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError, match="same shape"):
        midpoint_reward(left, right[:-1], task.reference)
    with pytest.raises(ValueError, match="NaN"):
        task.reward(left + np.nan, right)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_reference_lies_on_the_true_surface(name):
    task = make_path_task(name)
    moved = task.with_surface(perturb_surface(task.surface, task.anchor, np.random.default_rng(1)))
    for t in (task, moved):
        if t.reference_right is None:
            np.testing.assert_allclose(project_onto(t.surface, t.reference), t.reference, atol=1e-12)
        else:
            np.testing.assert_allclose(t.surface.reflect(t.reference), t.reference_right, atol=1e-12)
    assert not np.allclose(moved.targets[-1], task.targets[-1])
    with pytest.raises(ValueError, match="needs a"):
        task.with_surface(Sphere([0, 0, 0], 1.0) if task.surface_kind != "sphere" else Plane([0, 1, 0], 0))


@pytest.mark.parametrize(
    "surface",
    [
        Plane([0.1, 1.0, 0.2], 0.05),
        Sphere([0.6, -0.6, 0.0], 0.6),
        Cylinder([0.6, -0.6, 0.0], [0.1, 0.0, 1.0], 0.6),
        ComposedSymmetry([Plane([0, 1, 0], 0.0), Plane([1, 0, 0.3], -0.7)]),
    ],
)
def test_moving_a_surface_is_a_rigid_change_of_frame(surface):
    rng = np.random.default_rng(2)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + np.sin(0.2) * k + (1 - np.cos(0.2)) * k @ k
    anchor, shift = np.array([0.7, 0.0, 0.05]), np.array([0.02, -0.03, 0.01])
    moved = move_surface(surface, rot, shift, anchor)
    x = np.array([0.7, 0.25, 0.1]) + 0.05 * rng.normal(size=(20, 3))

    def motion(p: np.ndarray) -> np.ndarray:
        return (p - anchor) @ rot.T + anchor + shift

    np.testing.assert_allclose(moved.reflect(motion(x)), motion(surface.reflect(x)), atol=1e-12)


def test_composed_estimate_maps_the_left_demos_onto_the_right_ones():
    task = make_path_task("valve")
    left, right = task.demos(5, np.random.default_rng(3))
    surface, cov = estimate_surface("composed", left, right)
    assert isinstance(surface, ComposedSymmetry) and cov.shape == (8, 8)
    err = np.sqrt(np.mean(np.sum((surface.reflect(left.mean(0)) - right.mean(0)) ** 2, axis=1)))
    assert err < 0.02
    with pytest.raises(ValueError, match="kind must be"):
        estimate_surface("torus", left, right)


SMALL = table1.Config(scenarios=("plane_known", "valve_unknown"), seeds=2, updates=12, rollouts=4)


def test_scenarios_share_demos_and_true_surfaces_across_methods():
    known = table1.build_scenario(SMALL, "plane_known")
    assert all(t.surface == known.surface for t in known.tasks)
    assert known.surface == known.refinement.surface  # rho_0: the refined estimate ...
    raw = table1.build_scenario(replace(SMALL, refine=False), "plane_known")
    assert raw.refinement is None and raw.surface == known.refinement.initial  # ... or, not refined, the estimate
    unknown = table1.build_scenario(SMALL, "valve_unknown")
    again = table1.build_scenario(SMALL, "valve_unknown")
    assert unknown.tasks[0].surface != unknown.tasks[1].surface
    assert [t.surface for t in unknown.tasks] == [t.surface for t in again.tasks]
    np.testing.assert_array_equal(unknown.left_demos, again.left_demos)


def test_study_is_deterministic_and_independent_of_the_worker_count():
    one = table1.run_study(SMALL, workers=1, progress=False).results
    two = table1.run_study(SMALL, workers=2, progress=False).results
    assert [(r.key, r.method, r.m_step) for r in one] == SMALL.jobs()
    assert {r.m_step for r in one} == {"kl_split", "weighted_ml"}
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.policy, b.policy)
        np.testing.assert_array_equal(a.rollout, b.rollout)
    plane_dl = one[0]
    assert plane_dl.policy.shape == (13, 2)
    assert plane_dl.policy[0, 0] == plane_dl.policy[0, 1]  # START: same demos, same mean policy
    assert np.all(plane_dl.policy < 0)


def test_lockstep_groups_keep_a_scenario_together_and_give_each_job_its_own_bits():
    jobs = SMALL.jobs()
    groups = table1.job_groups(jobs, 2)
    assert sorted(j for g in groups for j in g) == sorted(jobs)
    assert all(
        len({key for key, _, _ in g} & {key for key, _, _ in other}) == 0 for g, other in zip(groups, groups[1:])
    )
    scenarios = {key: table1.build_scenario(SMALL, key) for key in SMALL.scenarios}
    lockstep = table1.run_jobs(SMALL, [(scenarios[k], method, m) for k, method, m in groups[0]])
    for (key, method, m_step), r in zip(groups[0], lockstep):  # the reference: the job learned on its own
        alone = table1.run_jobs(SMALL, [(scenarios[key], method, m_step)])[0]
        np.testing.assert_array_equal(r.policy, alone.policy)
        np.testing.assert_array_equal(r.rollout, alone.rollout)


def test_cli_writes_the_table_json_and_plots(tmp_path):
    code = table1.main(
        [
            "--out",
            str(tmp_path),
            "--scenarios",
            "plane_known",
            "--seeds",
            "2",
            "--updates",
            "12",
            "--rollouts",
            "4",
            "--workers",
            "1",
            "--quiet",
        ]
    )
    assert code == 0
    for name in (
        "table1.json",
        "table1.md",
        "rewards_plane_known.png",
        "trajectories_plane_known.png",
        "rewards_all.png",
    ):
        assert (tmp_path / name).stat().st_size > 0
    doc = json.loads((tmp_path / "table1.json").read_text())
    assert doc["protocol"] == {"n_basis": 10, "width": 0.02, "updates": 12, "rollouts": 4, "seeds": 2}
    assert doc["m_step"] == "kl_split"  # docs/design.md §7 keys hold the default M-step ...
    entry = doc["scenarios"]["plane_known"]["SL"]
    assert entry["at"] == [0, 10]
    assert len(entry["mean"]) == len(entry["std"]) == 2
    assert len(entry["curve_mean"]) == len(entry["curve_std"]) == 13
    assert set(doc["scenarios"]["plane_known"]) == {"DL", "SL"}
    other = doc["m_steps"]["weighted_ml"]  # ... and the other M-step has the same entries beside them
    assert set(other["scenarios"]["plane_known"]) == {"DL", "SL"} and other["scenarios"]["plane_known"]["SL"]["at"] == [
        0,
        10,
    ]
    assert other["scenarios"]["plane_known"]["SL"]["mean"][0] == entry["mean"][0]  # START does not depend on the M-step
    assert set(doc["paper_distance"]) == {"kl_split", "weighted_ml"} and doc["closer_to_paper"] in doc["paper_distance"]
    assert doc["paper_distance"]["kl_split"]["cells"] == 2  # DL and SL after 10 updates
    assert doc["paper"]["plane_known"]["SL"]["mean"][0] == -102.0
    refinement = doc["refinement"]["plane_known"]
    assert refinement["kl_after"] <= refinement["kl_before"] and refinement["shared_by_seeds"] == 2
    np.testing.assert_allclose(
        np.subtract(refinement["params_after"], refinement["params_before"]), refinement["param_change"]
    )
    assert all(row["p"] and len(row["p"]) == len(row["at"]) for row in doc["paper_claims"])
    text = (tmp_path / "table1.md").read_text()
    assert "| plane_known | SL | paper |" in text and "| plane_known | SL | ours, weighted_ml |" in text
    assert "KL before → after" in text and "Closer to the paper" in text
    assert table1.main(["--out", str(tmp_path), "--seeds", "1", "--quiet"]) == 2


def test_default_options_are_the_papers_protocol():
    parser = argparse.ArgumentParser()
    table1.add_arguments(parser)
    args = parser.parse_args(["--out", "x"])
    assert (args.seeds, args.updates, args.rollouts, args.workers) == (10, 500, 10, 2)
    config = table1.config_from_args(args)
    assert config.at == [0, 10, 50, 100, 200, 500]
    assert config.m_steps == ("kl_split", "weighted_ml") and config.refine
    assert len(config.jobs()) == 32
    assert not table1.config_from_args(parser.parse_args(["--out", "x", "--no-refine"])).refine


def _result(key: str, method: str, curve: np.ndarray) -> table1.JobResult:
    policy = np.repeat(curve[:, None], 3, axis=1) + np.array([-0.1, 0.0, 0.1])
    z = np.zeros((2, 3))
    return table1.JobResult(key, method, "kl_split", policy, policy[1:], z, z, z, z, 0.0, 30)


def test_claims_find_where_dl_overtakes():
    updates = 300
    k = np.arange(updates + 1)
    sym = -100.0 / (1.0 + k)  # fast early, slow late
    dl = np.where(k <= 120, sym - 1.0, sym + 1.0)  # behind until 120, ahead afterwards
    claims = table1.evaluate_claims(
        {"plane_known": {"DL": _result("plane_known", "DL", dl), "SL": _result("plane_known", "SL", sym)}}, updates
    )
    c = claims["plane_known"]
    assert c["symmetric"] == "SL"
    assert c["dl_overtakes_at"] == 121
    assert c["sym_ahead_fraction"] == pytest.approx(120 / 150)
    assert c["final_difference"] == pytest.approx(-1.0)
    assert c["welch_p"]["10"] < 0.05


def test_paper_distance_is_the_mean_absolute_log_ratio_over_the_cells_after_start():
    paper = {"plane_known": {"DL": {"at": [0, 10, 50], "mean": [-100.0, -40.0, -10.0], "std": [0, 1, 1]}}}
    ours = {
        "plane_known": {"DL": {"at": [0, 10, 50], "mean": [-50.0, -80.0, -5.0]}},  # START ignored; x2, x0.5
        "valve_known": {"DL": {"at": [0, 10, 50], "mean": [-1.0, -1.0, -1.0]}},
    }  # not in the paper: no cells
    d = table1.paper_distance(ours, paper)
    assert d["cells"] == 2 and d["mean_abs_log_ratio"] == pytest.approx(np.log(2.0))
    assert set(d["per_scenario"]) == {"plane_known"}
    assert table1.paper_distance({"valve_known": ours["valve_known"]}, paper)["mean_abs_log_ratio"] is None


def test_paper_claims_restate_each_claim_with_its_p_values():
    updates = 300
    k = np.arange(updates + 1)
    fast, slow = -100.0 / (1.0 + k), -100.0 / (1.0 + 0.5 * k)
    results = {
        "sphere_known": {"DL": _result("sphere_known", "DL", slow), "SL": _result("sphere_known", "SL", fast)},
        "sphere_unknown": {"DL": _result("sphere_unknown", "DL", fast), "RSL": _result("sphere_unknown", "RSL", slow)},
    }
    rows = table1.paper_claims(results, table1.evaluate_claims(results, updates), updates)
    by = {(r["scenario"], r["test"], tuple(r["at"])): r["holds"] for r in rows}
    assert by[("sphere_known", "SL > DL", (10, 50, 100))] == "yes" and by[("sphere_known", "SL > DL", (300,))] == "yes"
    assert by[("sphere_unknown", "RSL > DL", (10, 50, 100))] == "no"  # restated whichever way it comes out
    assert (
        by[("sphere_unknown", "DL > RSL", (200, 300))] == "yes" and by[("sphere_unknown", "RSL > DL", (300,))] == "no"
    )
    assert by[("sphere_known vs sphere_unknown", "SL (known) > RSL (unknown)", (10, 50, 100))] == "yes"
    assert all(len(r["p"]) == len(r["at"]) and all(0.0 <= p <= 1.0 for p in r["p"]) for r in rows)


def test_a_job_draws_its_exploration_noise_in_chunks_as_one_draw_per_update():
    config = replace(SMALL, updates=table1.DRAW_CHUNK + 3)  # a full chunk and a partial one
    scenario = table1.build_scenario(config, "valve_unknown")
    run = table1._JobRun(config, scenario, "RSL", "kl_split")
    reference = [seeded_rng(config.seed, table1.LEARN_STREAM, 7, 2, i) for i in range(config.seeds)]
    for k in range(config.updates):
        z = run.normals(k)
        assert z.flags.c_contiguous
        np.testing.assert_array_equal(z, np.stack([g.standard_normal(z.shape[1:]) for g in reference]))
    assert all(g.bit_generator.state == h.bit_generator.state for g, h in zip(run.rngs, reference))
