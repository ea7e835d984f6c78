"""The Table II towel study: end to end on a tiny configuration, determinism, schema, claims."""

import argparse
import json

import numpy as np
import pytest

from sim_bridge import table2
from sim_bridge.towel_scene import reference_fold_path
from sim_bridge.towel_task import FAILURE_REWARD, FoldShape, TowelTask
from symlearn_ros import towel_fold
from symlearn_ros.perception.towel_reward import A_REF, B_REF
from symlearn_ros.towel_fold import N_STEPS
from symlearn_ros.video import read_frame_count

TINY = table2.Config(seeds=2, updates=1, rollouts=2)


@pytest.fixture(scope="module")
def serial() -> table2.StudyResult:
    return table2.run_study(TINY, workers=1, progress=False)


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory) -> tuple:
    out = tmp_path_factory.mktemp("table2")
    code = table2.main(
        ["--out", str(out), "--seeds", "2", "--updates", "1", "--rollouts", "2", "--workers", "2", "--quiet"]
    )
    return code, out


def test_config_validates_and_counts_the_rollouts():
    assert TINY.at == [0, 1] and TINY.strip_at == (0, 1)
    assert table2.Config().at == [0, 1, 2, 3, 4, 5] and table2.Config().strip_at == (0, 1, 5)
    # 2 methods × 2 iterations × 2 seeds × (2 rollouts + the mean policy), 2 flat towels, the reference fold.
    assert TINY.n_scores == 27
    for bad, name in (
        ({"seeds": 1}, "seeds"),
        ({"rollouts": 1}, "rollouts"),
        ({"exploration": 0.0}, "exploration"),
        ({"reuse": -1}, "reuse"),
        ({"epsilon": -1.0}, "epsilon"),
    ):
        with pytest.raises(ValueError, match=name):
            table2.Config(**bad)


def test_default_options_are_the_papers_protocol():
    parser = argparse.ArgumentParser()
    table2.add_arguments(parser)
    args = parser.parse_args(["--out", "x"])
    assert (args.seeds, args.updates, args.rollouts, args.reuse, args.workers) == (5, 5, 12, 12, 2)
    config = table2.config_from_args(args)
    assert (config.n_basis, config.width, config.exploration) == (15, 0.0167, towel_fold.EXPLORATION)


def test_setup_is_deterministic_and_estimates_the_towels_centre_plane():
    a, b = table2.build_setup(TINY), table2.build_setup(TINY)
    np.testing.assert_array_equal(a.left_demos, b.left_demos)
    np.testing.assert_array_equal(a.promp_right.cov_w, b.promp_right.cov_w)
    assert a.left_demos.shape == (5, N_STEPS, 3) and a.surface_cov.shape == (4, 4)
    estimate = a.refinement.initial
    assert abs(estimate.normal[1]) > 0.99 and abs(estimate.offset) < 0.02  # the plane y ≈ 0
    assert a.surface == a.refinement.surface and a.refinement.kl_final <= a.refinement.kl_initial


def test_study_is_deterministic_and_independent_of_the_worker_count(serial, cli_out):
    code, out = cli_out
    assert code == 0
    doc = json.loads((out / "table2.json").read_text())
    again = json.loads(json.dumps(table2.build_json(serial, table2.evaluate_claims(serial))))
    np.testing.assert_equal(doc["scenarios"], again["scenarios"])
    np.testing.assert_equal(doc["claims"], again["claims"])
    dl = serial.methods["DL"]
    assert dl.rollout.shape == (2, 2, 2) and dl.policy.shape == (2, 2) and dl.policy_shape.shape == (2, 2, 3)
    assert np.all(dl.rollout < 0) and np.all(dl.rollout >= FAILURE_REWARD)
    assert set(dl.images) == {0, 1} and dl.images[0].dtype == np.uint8
    assert (serial.methods["DL"].n_params, serial.methods["RSL"].n_params) == (90, 49)


def test_cli_writes_table2_json_md_and_plots_in_the_table1_schema(cli_out):
    code, out = cli_out
    for name in ("table2.json", "table2.md", "rewards_towel_fold.png", "towel_strip_DL.png", "towel_strip_RSL.png"):
        assert (out / name).stat().st_size > 0
    doc = json.loads((out / "table2.json").read_text())
    assert {"protocol", "scenarios", "paper"} <= set(doc)
    assert {k: doc["protocol"][k] for k in ("n_basis", "width", "updates", "rollouts", "seeds")} == {
        "n_basis": 15,
        "width": 0.0167,
        "updates": 1,
        "rollouts": 2,
        "seeds": 2,
    }
    assert set(doc["scenarios"]) == {"towel_fold"} and set(doc["scenarios"]["towel_fold"]) == {"DL", "RSL"}
    refined = doc["refinement"]["towel_fold"]  # the estimated plane, refined before learning, shared by the seeds
    assert (
        refined["kind"] == "plane" and refined["kl_after"] <= refined["kl_before"] and refined["shared_by_seeds"] == 2
    )
    np.testing.assert_allclose(np.subtract(refined["params_after"], refined["params_before"]), refined["param_change"])
    for entry in doc["scenarios"]["towel_fold"].values():
        assert entry["at"] == [0, 1]
        assert len(entry["mean"]) == len(entry["std"]) == len(entry["curve_mean"]) == len(entry["curve_std"]) == 2
        assert entry["mean"] == entry["curve_mean"]  # every iteration is a Table II column
    assert doc["paper"]["towel_fold"]["RSL"]["mean"][5] == -1.21
    assert doc["settings"]["m_step"] == "weighted_ml"
    assert doc["settings"]["grasp_start"] is True  # every rollout starts at the demonstrated grasp
    for entry in doc["scenarios"]["towel_fold"].values():  # per iteration: 0 (START) and 1
        for key in ("slipped", "lost", "failed", "path_std", "rollout_spread"):
            assert len(entry[key]) == 2 and all(v >= 0 for v in entry[key])
        rollouts = np.array(entry["rollouts"])  # [iteration][seed][rollout]
        assert rollouts.shape == (2, 2, 2)
        np.testing.assert_allclose(rollouts.mean(axis=2).mean(axis=1), entry["curve_mean"])
        np.testing.assert_allclose(rollouts.std(axis=2, ddof=1).mean(axis=1), entry["rollout_spread"])
        # The update made from iteration 0's rollouts; the last iteration feeds none.
        # The first update weighs 2 new rollouts (no reuse yet): its sample KL reaches at most ln 2 < epsilon.
        assert entry["sample_kl"][0] == pytest.approx(min(doc["settings"]["epsilon"], np.log(2)), abs=1e-6)
        assert entry["sample_kl"][1] is None
        assert entry["kl"][0] > 0 and entry["kl"][1] is None
        assert entry["path_std"][0] > 1e-4  # the rollouts explore (metres)
    md = (out / "table2.md").read_text()
    assert "| DL | paper | -4.82 ± 2.73 | -3.23 ± 2.08 |" in md and "| RSL | ours |" in md
    for row in (
        "towel lost by a grip",
        "refused (workspace, IK, limits)",
        "path std [mm]",
        "KL(new ‖ old) [nats]",
        "sample-weight KL [nats]",
        "cloth slid in a grip",
    ):
        assert f"| DL | {row} |" in md
    assert table2.main(["--out", str(out), "--seeds", "1", "--quiet"]) == 2


def test_the_report_links_a_playable_video_of_each_final_fold(cli_out):
    _, out = cli_out
    md = (out / "table2.md").read_text()
    for m in ("DL", "RSL"):  # run 0's final mean policy, every VIDEO_TIMES frame and the scoring frame
        assert f"[{m}](towel_fold_{m}.mp4)" in md
        assert read_frame_count(out / f"towel_fold_{m}.mp4") == len(table2.VIDEO_TIMES) + 1


def test_flat_towel_and_reference_fold_are_measured_as_expected(serial):
    for flat in serial.flat:  # the unfolded towel: 0.32 x 0.30 m, wrinkles = camera noise only
        assert flat.a == pytest.approx(0.32, abs=0.01) and flat.b == pytest.approx(0.30, abs=0.01)
        assert 0.03 < flat.slope < 0.08
    ref = serial.reference
    assert not ref.failure and not ref.slipped
    assert ref.shape.a == pytest.approx(A_REF, rel=0.05) and ref.shape.b == pytest.approx(B_REF, rel=0.05)
    assert ref.shape.slope < table2.FLAT_TOLERANCE * serial.flat[0].slope


def test_a_path_into_the_table_is_pressed_onto_it_as_the_learner_commands_it():
    task = TowelTask()
    left, right = reference_fold_path(N_STEPS)
    low = right.copy()
    low[:, 2] -= 0.01 * np.linspace(1.0, 0.0, N_STEPS)  # starts 1 cm under the corner: 8 mm into the table
    out = task.evaluate(left, low, 0)
    # Clipped 1 mm inside the workspace floor (5 mm under the table top), executed, and the corner pinched.
    assert out.ok and out.pinched.tolist() == [1, 1]
    assert out.executed["right"][0, 2] == pytest.approx(task.model.workspace.lower[2] + 1e-3, abs=5e-4)


# --------------------------------------------------------------- the claims
def _synthetic(dl_curve, rsl_curve, final_shape, flat_slope=0.05) -> table2.StudyResult:
    """A study whose mean rollout rewards follow the curves (iterations,) for 3 seeds."""
    config = table2.Config(seeds=3, updates=len(dl_curve) - 1, rollouts=4)
    spread = np.array([-0.2, 0.0, 0.2])[:, None] + np.array([-0.3, -0.1, 0.1, 0.3])  # (seeds, rollouts)
    methods = {}
    for m, curve in (("DL", dl_curve), ("RSL", rsl_curve)):
        rollout = np.asarray(curve, float)[:, None, None] + spread
        no = np.zeros(rollout.shape, bool)
        kl = np.ones((len(curve) - 1, 3))
        shape = np.repeat(np.asarray(final_shape[m], float)[None, None], len(curve), axis=0).repeat(3, axis=1)
        methods[m] = table2.MethodResult(
            m,
            rollout,
            no,
            no,
            no,
            kl,
            kl,
            np.full((len(curve), 3), 0.01),
            rollout.mean(axis=2),
            shape,
            n_params=90 if m == "DL" else 49,
        )
    flat = [FoldShape(0.32, 0.30, 1.0, flat_slope)] * 3
    return table2.StudyResult(config, methods, flat, table2.Score(-1.4), 0.0)


GOOD = [A_REF, B_REF, 0.06]


def test_claims_hold_when_rsl_leads_after_one_update_and_both_fold():
    study = _synthetic([-5.0, -3.0, -1.5], [-7.0, -2.5, -1.3], {"DL": GOOD, "RSL": GOOD})
    claims = table2.evaluate_claims(study)
    assert claims["start"]["difference"] == pytest.approx(-2.0)
    assert claims["after_first_update"]["difference"] == pytest.approx(0.5)
    assert claims["end"]["difference"] == pytest.approx(0.2)
    assert claims["after_first_update"]["p"] < 0.05 and claims["start"]["p"] > 0.95
    assert claims["rsl_ahead_after_first_update"] and claims["rsl_ahead_at_end"] and claims["holds"]
    assert claims["spread"]["DL"]["start"] == pytest.approx(np.std([-0.3, -0.1, 0.1, 0.3], ddof=1))


def test_claims_fail_when_dl_leads_at_the_end_or_a_fold_is_not_flat():
    late = table2.evaluate_claims(_synthetic([-5.0, -3.0, -1.2], [-7.0, -2.5, -1.3], {"DL": GOOD, "RSL": GOOD}))
    assert late["rsl_ahead_after_first_update"] and not late["rsl_ahead_at_end"] and not late["holds"]
    crumpled = {"DL": GOOD, "RSL": [A_REF, B_REF, 0.08]}  # 1.6 × the flat towel's wrinkles
    claims = table2.evaluate_claims(_synthetic([-5.0, -3.0, -1.5], [-7.0, -2.5, -1.3], crumpled))
    assert claims["fold"]["DL"]["holds"] and not claims["fold"]["RSL"]["holds"]
    assert claims["fold"]["RSL"]["sides_ok"] == [True] * 3 and claims["fold"]["RSL"]["flat_ok"] == [False] * 3
    assert not claims["holds"]


def test_fold_check_tolerances_and_unscored_towels():
    flat = np.full(4, 0.05)
    shape = np.array(
        [
            [1.09 * A_REF, 0.91 * B_REF, 0.074],  # inside both tolerances
            [1.11 * A_REF, B_REF, 0.05],  # long side 11 % too long
            [A_REF, B_REF, 0.076],  # wrinkles 1.52 × flat
            [np.nan, np.nan, np.nan],  # towel not scored
        ]
    )
    check = table2.fold_check(shape, flat, A_REF, B_REF)
    assert check["sides_ok"] == [True, False, True, False]
    assert check["flat_ok"] == [True, True, False, False]
    assert not check["holds"]
    assert check["side_error"][1][0] == pytest.approx(0.11)
    assert table2.fold_check(shape[:1], flat[:1], A_REF, B_REF)["holds"]
