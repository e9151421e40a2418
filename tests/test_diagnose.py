"""`hinflow diagnose`: each probe on tiny inputs, with answers that could be wrong."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest


def _eval_folder(path, outcomes):
    path.mkdir(parents=True)
    rows = "\n".join(f"{s},{o}" for s, o in enumerate(outcomes))
    (path / "episodes.csv").write_text("seed,success\n" + rows + "\n")
    return path


def test_paired_counts_gained_and_lost_and_pools_pairs(tmp_path):
    from hinflow.diagnose.paired import PairedConfig, paired, sign_test

    b0 = _eval_folder(tmp_path / "b0", [0, 0, 0, 0, 1, 1])
    a0 = _eval_folder(tmp_path / "a0", [1, 1, 1, 0, 1, 0])  # 3 gained, 1 lost
    b1 = _eval_folder(tmp_path / "b1", [0, 0, 0, 0, 0, 0])
    a1 = _eval_folder(tmp_path / "a1", [1, 1, 1, 0, 0, 0])  # 3 gained
    r = paired(PairedConfig(before=(b0, b1), after=(a0, a1), out=tmp_path / "p.json"))
    assert [(p["gained"], p["lost"]) for p in r["per_pair"]] == [(3, 1), (3, 0)]
    assert (r["pooled"]["gained"], r["pooled"]["lost"], r["pooled"]["episodes"]) == (6, 1, 12)
    assert r["pooled"]["sign_test_p"] == pytest.approx(2 * 8 / 128)  # P(X <= 1 | n=7, p=1/2), two-sided
    assert sign_test(0, 6) == pytest.approx(2 / 64) and sign_test(0, 0) == 1.0
    assert json.loads((tmp_path / "p.json").read_text())["pooled"] == r["pooled"]
    assert (r["per_pair"][0]["gained_seeds"], r["per_pair"][0]["lost_seeds"]) == ([0, 1, 2], [5])
    assert "steps_solved_by_both" not in r["per_pair"][0]  # these episodes.csv record no steps


def test_paired_names_the_changed_episodes_and_their_steps_to_success(tmp_path):
    from hinflow.diagnose.paired import PairedConfig, paired

    def folder(name, rows):  # (success, steps, first_success_step) per seed, as `hinflow eval` writes them
        path = tmp_path / name
        path.mkdir()
        body = "\n".join(f"{s},{o},{n},{f}" for s, (o, n, f) in enumerate(rows))
        (path / "episodes.csv").write_text("seed,success,steps,first_success_step\n" + body + "\n")
        return path

    b = folder("b", [(1, 80, 80), (1, 60, 60), (1, 190, 190), (0, 200, "")])
    a = folder("a", [(1, 50, 50), (1, 40, 40), (0, 200, ""), (1, 120, 120)])
    pair = paired(PairedConfig(before=(b,), after=(a,)))["per_pair"][0]
    assert (pair["gained_seeds"], pair["lost_seeds"]) == ([3], [2])
    assert pair["steps_solved_by_both"] == {"episodes": 2, "mean_before": 70.0, "mean_after": 45.0}
    assert pair["steps_before_of_lost"] == [190]


def test_paired_refuses_an_existing_out_and_unequal_lists(tmp_path):
    from hinflow.diagnose.paired import PairedConfig, paired
    from hinflow.errors import HinflowError

    b = _eval_folder(tmp_path / "b", [0, 1])
    out = tmp_path / "exists.json"
    out.write_text("keep")
    with pytest.raises(HinflowError, match="exists"):
        paired(PairedConfig(before=(b,), after=(b,), out=out))
    assert out.read_text() == "keep"
    with pytest.raises(HinflowError, match="one folder per training seed"):
        paired(PairedConfig(before=(b, b), after=(b,)))


def test_diagnose_cli_gives_one_line_for_a_missing_eval_folder(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "diagnose", "paired", "--before", str(tmp_path / "x"),
                        "--after", str(tmp_path / "y")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "episodes.csv not found" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.sim
def test_flow_gap_and_flow_following_on_tiny_models(tiny_pipeline, tmp_path):
    from hinflow.diagnose.flow_following import FlowFollowingConfig, flow_following
    from hinflow.diagnose.flow_gap import FlowGapConfig, flow_gap

    p = tiny_pipeline
    g = flow_gap(FlowGapConfig(policy=p["policy"], planner=p["planner"], demos=p["demos"], episodes=1))
    row = g["episodes"][0]
    assert row["steps"] > 10
    # the overall error is the mean of the per-dimension ones
    assert row["action_mse_gt_flows"] == pytest.approx(np.mean(row["action_mse_per_dim_gt_flows"]))
    assert np.isfinite(row["action_mse_planner_flows"]) and row["action_mse_planner_flows"] >= 0
    assert row["third"]["moving_steps"] > 0 and g["mean"]["third"]["gt_px"] > 2  # only points that moved > 2 px
    f = flow_following(FlowFollowingConfig(runs=(p["demos"],), planner=p["planner"], k=4, window=1))
    run = f["runs"][str(p["demos"])]
    assert run["episodes"] == 2
    for part in ("first_third", "last_wrist"):
        assert run[part]["zero_motion_px"] >= 0 and run[part]["planner_vs_achieved_px"] >= 0


@pytest.mark.sim
def test_rollout_stats_reads_a_buffer(tiny_pipeline, tmp_path):
    from hinflow.data.hdf5 import episode_files, read_episode
    from hinflow.diagnose.rollout_stats import RolloutStatsConfig, rollout_stats

    buf = tmp_path / "run" / "buffer"
    buf.mkdir(parents=True)
    files = episode_files(tiny_pipeline["demos"])
    for i, f in enumerate(files):
        shutil.copy(f, buf / f"rollout_{i:05d}.h5")
    r = rollout_stats(RolloutStatsConfig(runs=(tmp_path / "run",)))["runs"][str(tmp_path / "run")]
    eps = [read_episode(f) for f in files]
    assert r["episodes"] == 2
    assert r["closed_gripper_share"] == pytest.approx(np.mean([(e.actions[:, -1] < 0).mean() for e in eps]))
    assert r["lowest_tcp_z_median_m"] == pytest.approx(np.median([e.proprio[:, 2].min() for e in eps]))


@pytest.mark.sim
def test_stages_and_release_probe_on_place_sphere(tiny_pipeline, tmp_path):
    from hinflow.diagnose.release_probe import ReleaseProbeConfig, release_probe
    from hinflow.diagnose.stages import STAGES, StagesConfig, stages

    p = tiny_pipeline
    s = stages(StagesConfig(policies=(p["policy"],), planner=p["planner"], episodes=1, trace=True))
    res = s["results"][0]
    assert sum(res["counts"].values()) == 1 and set(res["counts"]) == set(STAGES)
    assert res["per_episode"][0]["trace"][0]["t"] == 0
    r = release_probe(ReleaseProbeConfig(policies=(p["policy"],), seeds=(0,), planner=p["planner"], expert=True,
                                         around_release=(0,), out=tmp_path / "probe.json"))
    row = r["rows"][0]
    assert row["offset_from_expert_release"] == 0
    assert max(row["replay_error_m"].values()) < 1e-3
    # after 16 steps of "release" the fingers are open wider than after "hold"
    assert row["after_16_steps"]["release"]["finger_opening_m"] > row["after_16_steps"]["hold"]["finger_opening_m"]
    asked = row["asked"][str(p["policy"])]
    assert set(asked) >= {"planner", "release", "hold", "lower"}
    assert (tmp_path / "probe.json").exists()
    d = {c: np.mean([row["planner_vs"][c][k] for k in ("third/gripper", "wrist/grid")]) for c in ("release", "hold")}
    assert r["planner_asks"]["release+0"]["nearer_release"] == f"{int(d['release'] < d['hold'])}/1"


def test_planner_asks_counts_the_steps_whose_flows_are_nearer_release():
    from hinflow.diagnose.release_probe import planner_asks

    def row(release, offset, to_release, to_hold):
        return {"offset_from_expert_release": release, "offset_from_expert_grasp": offset,
                "planner_vs": {"release": {"third/gripper": to_release, "wrist/grid": to_release, "third/bin": 99.0},
                               "hold": {"third/gripper": to_hold, "wrist/grid": to_hold, "third/bin": 0.0}}}

    rows = [row(0, 40, 1.0, 2.0), row(0, 40, 3.0, 2.0), row(-30, 2, 1.0, 5.0), row(None, None, 1.0, 2.0)]
    out = planner_asks(rows)
    assert out["release+0"]["nearer_release"] == "1/2" and out["release+0"]["to_release_px"] == 2.0
    assert out["grasp+2"]["nearer_release"] == "1/1"  # the nearer event names the row; third/bin does not count
    assert out["all"]["nearer_release"] == "1/1"


def test_pooling_counts_one_env_seed_under_two_training_seeds_as_two_episodes():
    from hinflow.diagnose.paired import pooled_compare

    # env seed 7 fails before and succeeds after under both training seeds; env seed 8 is lost under seed 1 only
    pooled = pooled_compare([(0, {"7": False, "8": True}, {"7": True, "8": True}),
                             (1, {"7": False, "8": True}, {"7": True, "8": False})])
    assert (pooled["episodes"], pooled["gained"], pooled["lost"]) == (4, 2, 1)
    assert pooled["success_before"] == 0.5 and pooled["success_after"] == 0.75


def test_idm_error_scores_labels_against_the_expert_and_the_best_constant():
    from hinflow.diagnose.idm_error import label_errors

    true = np.array([[0.2, -1.0], [0.4, -1.0], [0.0, 1.0], [0.2, 1.0]], np.float32)
    exact = label_errors(true.copy(), true)
    assert exact["mse"] == 0 and exact["gripper_sign_agreement"] == 1 and exact["transitions"] == 4
    # the best constant is the mean action (0.2, 0): squared errors 0.02 / 4 * 2 in dim 0, 1 in the gripper
    assert exact["mse_best_constant_per_dim"] == pytest.approx([0.02, 1.0])
    assert exact["mse_best_constant"] == pytest.approx(0.51)
    wrong = label_errors(np.array([[0.2, 1.0], [0.4, 1.0], [0.0, 1.0], [0.2, -1.0]], np.float32), true)
    assert wrong["gripper_sign_agreement"] == 0.25 and wrong["mse_per_dim"] == pytest.approx([0.0, 3.0])
    assert (wrong["gripper_close_share_expert"], wrong["gripper_close_share_idm"]) == (0.5, 0.25)


def test_idm_error_refuses_a_folder_without_an_idm_and_demos_without_actions(tiny_pipeline, tmp_path):
    from hinflow.diagnose.idm_error import IdmErrorConfig, idm_error
    from hinflow.errors import HinflowError
    from hinflow.runlog import save_checkpoint

    with pytest.raises(HinflowError, match="no idm.pt"):
        idm_error(IdmErrorConfig(idms=(tmp_path,), demos=(tiny_pipeline["demos"],)))
    from dataclasses import asdict

    from hinflow.data.hdf5 import read_episode, write_episode
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy
    from hinflow.train.online_vpt import idm_config

    cfg = idm_config(PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64,
                                  conv_channels=8))
    save_checkpoint(tmp_path / "idm.pt", {"kind": "idm", "config": asdict(cfg), "state_dict": FlowPolicy(cfg).state_dict()})
    videos = tmp_path / "videos"
    videos.mkdir()
    for f in sorted(tiny_pipeline["demos"].glob("episode_*.h5")):
        ep = read_episode(f)
        ep.actions, ep.kind = None, "videos"
        write_episode(videos / f.name, ep)
    with pytest.raises(HinflowError, match="no action-labelled demos"):
        idm_error(IdmErrorConfig(idms=(tmp_path,), demos=(videos,), out=tmp_path / "e.json"))
    assert not (tmp_path / "e.json").exists()
