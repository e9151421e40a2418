"""Hybrid flows (hinflow.planner.hybrid): oracle flows except near the expert's gripper events, where a learned
planner's are used, or the converse; or learned on one camera and the oracle's on the other."""
import re
from pathlib import Path

import numpy as np
import pytest

from hinflow.errors import HinflowError
from hinflow.planner.hybrid import hybrid_spec, parse_hybrid

TASK = "maniskill/place-sphere"


def test_a_hybrid_spec_names_its_kind_window_and_learned_planner():
    assert parse_hybrid("hybrid:learned-at-events:4:models/planners/place-sphere") == (
        "learned-at-events", 4, "models/planners/place-sphere")
    assert parse_hybrid("hybrid:oracle-at-events:0", need_path=False) == ("oracle-at-events", 0, "")
    assert hybrid_spec("oracle-at-events", 2, Path("a/b")) == "hybrid:oracle-at-events:2:a/b"
    for bad in ("hybrid:learned:4:x", "hybrid:learned-at-events:-1:x", "hybrid:learned-at-events:4", "hybrid:"):
        with pytest.raises(HinflowError, match=re.escape("expected hybrid:<learned-at-events|oracle-at-events|")):
            parse_hybrid(bad)
    assert parse_hybrid("hybrid:learned-wrist:0:x") == ("learned-wrist", 0, "x")
    with pytest.raises(HinflowError, match="splits by camera, not by time: its k is 0"):
        parse_hybrid("hybrid:learned-third:4:x")


def test_a_run_on_hybrid_flows_takes_the_shipped_planner_as_its_learned_part_and_says_so(tmp_path):
    from hinflow.pipeline.run import RunConfig, budget, choose_planner, planner_record, run_dir
    from hinflow.planner.shipped import shipped_folder

    cfg = RunConfig(task=TASK, planner="hybrid:learned-at-events:4", root=tmp_path)
    assert run_dir(cfg).name == "hinflow_learned-at-events4_seed0"
    source, spec = choose_planner(cfg, budget(cfg))
    assert source == "hybrid" and parse_hybrid(str(spec)) == ("learned-at-events", 4, str(shipped_folder(TASK)))
    record = planner_record(source, spec)
    assert record["name"] == "learned-at-events:4" and record["path"] == str(shipped_folder(TASK))
    assert record["spec"] == str(spec) and len(record["sha256"]) == 64
    with pytest.raises(HinflowError, match="no such learned planner"):
        RunConfig(task=TASK, planner="hybrid:oracle-at-events:2:no/such/planner")
    with pytest.raises(HinflowError, match="expected hybrid:"):
        RunConfig(task=TASK, planner="hybrid:everywhere:2")


@pytest.mark.sim
def test_hybrid_flows_are_learned_exactly_near_the_experts_gripper_events_and_oracle_elsewhere(place_sphere_env,
                                                                                            tiny_pipeline):
    """Along an expert episode: a step within k of a change of the expert's gripper command plans with the learned
    planner (learned-at-events) and every other step gives the oracle's flows; the converse kind swaps them."""
    import cv2
    import torch

    from hinflow.experts import make_expert
    from hinflow.planner.checkpoint import load_planner
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.tasks import get_task, task_index
    from hinflow.tracking.label import default_samplers

    env, k = place_sphere_env, 3
    learned = load_planner(tiny_pipeline["planner"])
    hybrids = {kind: load_planner(hybrid_spec(kind, k, tiny_pipeline["planner"]), env)
               for kind in ("learned-at-events", "oracle-at-events")}
    by_view = {v: load_planner(hybrid_spec(f"learned-{v}", 0, tiny_pipeline["planner"]), env) for v in ("third", "wrist")}
    oracle = OraclePlanner(env)
    samplers = default_samplers(get_task(TASK), env.body_names, env.image_size)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=5)
    expert = make_expert(TASK, env, np.random.default_rng(5))
    grips, near, expected, firsts, errs, steps = [], [], [], [], [], 0
    while not expert.done and steps < 120:
        pts = np.stack([samplers[v].sample(obs["seg"][v], rng) for v in ("third", "wrist")]) / env.image_size
        want_oracle = oracle.predict_from_obs(obs, pts)
        size = learned.cfg.image_size  # resized as the agent resizes its planner's input
        img = np.stack([cv2.resize(obs["rgb"][v], (size, size), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
                        for v in ("third", "wrist")])
        want_learned = learned.predict(torch.from_numpy(img), torch.from_numpy(pts).float(),
                                       torch.full((2,), task_index(TASK)), torch.arange(2)).numpy()
        got = {kind: h.predict_from_obs(obs, pts) for kind, h in hybrids.items()}
        step = min(8, want_oracle.shape[1]) - 1  # the learned plan's distance from the oracle's, px at 128
        errs.append(np.linalg.norm(want_learned[:, step] - want_oracle[:, step], axis=-1).mean(-1) * 128)
        for i, (v, h) in enumerate(by_view.items()):  # learned on that camera at every step, the oracle's on the other
            plan = h.predict_from_obs(obs, pts)
            np.testing.assert_allclose(plan[i], want_learned[i, : plan.shape[1]], atol=1e-6)
            np.testing.assert_array_equal(plan[1 - i], want_oracle[1 - i])
        commands = np.sign(oracle.last_gripper)  # the oracle's own expert, run on from this state
        firsts.append(commands[0])
        # near, by the definition: a change within the plan's next k steps, or among the last k + 1 plans' first
        expected.append(bool((commands[: k + 1] != commands[0]).any() or len(set(firsts[-(k + 1):])) > 1))
        near.append(hybrids["learned-at-events"].stats["learned"] > sum(near))  # did this step use the learned one?
        a = expert.act()
        grips.append(np.sign(a[-1]))
        obs, *_ = env.step(a)
        steps += 1
        first, second = ("learned-at-events", "oracle-at-events") if near[-1] else ("oracle-at-events", "learned-at-events")
        np.testing.assert_array_equal(got[second], want_oracle)  # the oracle's part is the oracle's flows, exactly
        np.testing.assert_allclose(got[first], want_learned[:, : got[first].shape[1]], atol=1e-6)  # the learned part
    assert near == expected
    # against the acting expert's own events (the oracle's expert, started from a state, may switch a step or two
    # earlier: its pauses are not part of the state): each event is near, and nothing far from one is
    events = [t for t in range(1, len(grips)) if grips[t] != grips[t - 1]]
    assert len(events) >= 2  # grasp and release
    near = np.array(near)
    assert near[events].all(), (events, np.flatnonzero(near))
    far = [t for t in range(len(near)) if min(abs(t - e) for e in events) > 3 * k]
    assert far and not near[far].any()
    assert hybrids["oracle-at-events"].stats["learned"] == len(near) - near.sum()
    assert hybrids["learned-at-events"].stats["near_event"] == hybrids["oracle-at-events"].stats["near_event"] == near.sum()
    assert all(h.stats["learned"] == len(near) and h.stats["near_event"] == 0 for h in by_view.values())
    for h in by_view.values():  # every plan compared, per camera
        assert h.stats["compared"] == len(near)
        np.testing.assert_allclose([h.stats["err8_third"], h.stats["err8_wrist"]], np.sum(errs, 0), rtol=1e-4)
    assert hybrids["learned-at-events"].stats["compared"] == near.sum()  # only where it planned
    for h in (*hybrids.values(), *by_view.values(), oracle):
        h.close()


@pytest.mark.sim
def test_a_hybrid_gives_a_two_frame_planner_the_frame_before_as_the_agent_does(place_sphere_env):
    """A learned planner of two input frames plans, inside a hybrid, on the previous observation and the current
    one (the first observation of an episode repeated), exactly as the agent feeds it when it acts alone."""
    import torch

    from hinflow.data.datasets import resize
    from hinflow.planner.hybrid import HybridPlanner
    from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
    from hinflow.tasks import task_index

    env = place_sphere_env
    torch.manual_seed(0)
    learned = TrackTransformer(PlannerConfig(image_size=64, dim=32, depth=1, heads=2, frames=2)).eval()
    with torch.no_grad():  # random weights everywhere: a fresh model's zero-initialised head ignores the image
        for p in learned.parameters():
            p.normal_(0, 0.1)
    hybrid = HybridPlanner(env, learned, "learned-third", 0, task_index(TASK))
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.2, 0.8, (2, 8, 2)).astype(np.float32)

    @torch.no_grad()
    def wanted(frames):
        img = np.stack([np.stack([resize(o["rgb"][v], 64).transpose(2, 0, 1) for o in frames]) for v in ("third", "wrist")])
        return learned.predict(torch.from_numpy(img), torch.from_numpy(pts), torch.full((2,), task_index(TASK)),
                               torch.arange(2)).numpy()

    for seed in (1, 2):  # a second episode starts its own window
        seen = [env.reset(seed=seed)[0]]
        for t in range(3):
            plan = hybrid.predict_from_obs(seen[-1], pts)
            frames = [seen[0], seen[0]] if t == 0 else seen[-2:]
            np.testing.assert_allclose(plan[0], wanted(frames)[0, : plan.shape[1]], atol=1e-5)
            if t:  # the frame before matters: planning on the current frame twice differs
                assert np.abs(plan[0] - wanted([seen[-1], seen[-1]])[0, : plan.shape[1]]).max() > 1e-4
            seen.append(env.step(env.action_space.sample() * 0.8)[0])
    hybrid.close()
