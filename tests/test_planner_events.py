"""The planner's gripper-event metrics (hinflow.planner.events)."""
import numpy as np
import pytest


def test_events_are_the_steps_where_the_gripper_command_changes_sign():
    from hinflow.planner.events import command_events

    assert command_events([1, 1, -1, -1, -1, 1, 1]) == [(2, "grasp"), (5, "release")]
    assert command_events([1, 1, 1]) == []
    assert command_events([-1, 1]) == [(1, "release")]


def test_discrimination_on_a_case_with_a_known_answer():
    """Achieved: the points move right 1 px per step; counterfactual: they stay. A prediction that moves right
    0.6 px per step is closer to the achieved one (0.4 px/step off, not 0.6); one moving 0.4 px/step is not."""
    from hinflow.planner.events import discriminates, distance

    H, N = 16, 4
    step = np.arange(1, H + 1)[None, :, None, None] / 128  # 1 px at 128 px
    q = np.full((2, 1, N, 2), 0.5)
    right = np.array([1.0, 0.0])
    achieved, still = q + step * right, np.repeat(q, H, 1)
    mask = np.ones((2, N), bool)
    assert distance(achieved, still, mask) == pytest.approx(np.arange(1, H + 1).mean())
    assert discriminates(q + 0.6 * step * right, achieved, still, mask)
    assert not discriminates(q + 0.4 * step * right, achieved, still, mask)
    # only the masked points count: wrist points moving the wrong way (left, 2 px per step) decide it only if masked
    far = q + 0.6 * step * right
    far[1] = q[1] - 2 * step[0] * right
    only_third = np.array([[True] * N, [False] * N])
    assert discriminates(far, achieved, still, only_third)
    assert not discriminates(far, achieved, still, mask)


@pytest.mark.sim
def test_event_metrics_on_simulated_place_sphere_episodes():
    """A planner that predicts no motion: two events per episode (grasp, release), none discriminated (by either
    test), and its errors near them equal the zero-motion reference; the counterfactual differs from what happened."""
    from hinflow.planner.events import evaluate_events

    class NoMotion:
        class cfg:
            image_size = 32
            frames = 1

        def predict(self, image, points, task_id, view_id):
            assert image.shape[-2:] == (32, 32) and points.shape[0] == 2
            return points[:, None].repeat(1, 16, 1, 1)

    res = evaluate_events(NoMotion(), "maniskill/place-sphere", episodes=1, image_size=64)
    assert res["events"] == 2 and sorted(r["kind"] for r in res["rows"]) == ["grasp", "release"]
    assert res["discrimination"] == 0.0 == res["zero_motion_discrimination"]
    assert res["near_events"]["planner"] == res["near_events"]["zero_motion"]
    assert res["achieved_vs_counterfactual_px"] > 1.0
    # the arm-still test: what the fingers alone change is smaller, but there, and no motion is never closer to it
    assert res["arm_still_discrimination"] == 0.0 == res["zero_motion_arm_still_discrimination"]
    assert 0.1 < res["arm_still_vs_counterfactual_px"] < res["achieved_vs_counterfactual_px"]
    assert res["first_8_steps"] == {"discrimination_by_kind": {"grasp": 0.0, "release": 0.0},
                                    "arm_still_discrimination_by_kind": {"grasp": 0.0, "release": 0.0}}


@pytest.mark.sim
def test_train_planner_reports_the_event_metrics(tiny_pipeline, tmp_path):
    import json

    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    res = train_planner(TrainPlannerConfig(
        data=(tiny_pipeline["demos"],), out=tmp_path / "planner", steps=2, batch_size=4, val_fraction=0.0,
        event_episodes=1, threads=1, progress=False,
        model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2)))
    ev = res["events"]["maniskill/place-sphere"]
    assert ev["events"] == 2 and 0.0 <= ev["discrimination"] <= 1.0
    assert json.loads((tmp_path / "planner" / "planner_eval.json").read_text())["events"] == json.loads(json.dumps(res["events"]))
