"""Device and precision: bf16 trains like fp32, checkpoints do not depend on what trained them, auto decides once."""
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from hinflow import compute
from hinflow.errors import HinflowError

CPU = torch.device("cpu")


def _planner_and_batch(B=8):
    from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer

    torch.manual_seed(0)
    cfg = PlannerConfig(image_size=32, patch_size=16, dim=32, depth=2, heads=2)
    g = torch.Generator().manual_seed(1)
    batch = dict(image=torch.randint(0, 255, (B, 3, 32, 32), dtype=torch.uint8, generator=g),
                 points=torch.rand(B, cfg.num_points, 2, generator=g),
                 tracks=torch.rand(B, cfg.horizon, cfg.num_points, 2, generator=g),
                 vis=torch.rand(B, cfg.horizon, cfg.num_points, generator=g) > 0.2,
                 task_id=torch.zeros(B, dtype=torch.long), view_id=torch.zeros(B, dtype=torch.long))
    return TrackTransformer(cfg), batch, lambda m, b: m.loss(b)[0]


def _policy_and_batch(B=8):
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy

    torch.manual_seed(0)
    cfg = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64,
                       conv_channels=8, proprio_dim=7)
    g = torch.Generator().manual_seed(1)
    F = cfg.frame_stack
    batch = dict(images=torch.randint(0, 255, (B, 2, F, 3, 32, 32), dtype=torch.uint8, generator=g),
                 proprio=torch.rand(B, F, 7, generator=g),
                 flows=torch.rand(B, 2, cfg.flow_positions, cfg.points_per_view, 2, generator=g),
                 actions=torch.rand(B, cfg.chunk, 4, generator=g) * 2 - 1, action_mask=torch.ones(B, cfg.chunk))
    return FlowPolicy(cfg), batch, lambda m, b: m(b)[0]


def _train(model, batch, loss_fn, precision, steps=40):
    torch.manual_seed(2)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(steps):
        with compute.autocast(CPU, precision):
            loss = loss_fn(model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


@pytest.mark.parametrize("make", [_planner_and_batch, _policy_and_batch], ids=["planner", "policy"])
def test_bf16_training_follows_fp32(make):
    """The same tiny run in fp32 and bf16 (fp32 master weights): at every step the two losses differ by at most
    5 % of the starting loss, and both fall. On a CPU without bf16 instructions torch emulates bf16, so the
    arithmetic is checked there too; only --precision bf16 is refused."""
    if not compute.bf16_native(CPU):
        with pytest.raises(HinflowError, match="no native bf16"):
            compute.choose_precision("bf16", CPU)
    m32, batch, loss_fn = make()
    m16, _, _ = make()
    assert all(torch.equal(a, b) for a, b in zip(m32.state_dict().values(), m16.state_dict().values()))
    l32, l16 = _train(m32, batch, loss_fn, "fp32"), _train(m16, batch, loss_fn, "bf16")
    assert l32[-1] < 0.7 * l32[0] and l16[-1] < 0.7 * l16[0]  # it learned, so the comparison means something
    gap = max(abs(a - b) for a, b in zip(l32, l16))
    assert gap <= 0.05 * l32[0], (gap, l32[0])
    assert all(p.dtype == torch.float32 for p in m16.parameters())  # master weights stay fp32


def test_encoder_layer_is_the_torch_layer_outside_cpu_autocast():
    from hinflow.layers import EncoderLayer

    torch.manual_seed(0)
    ours = EncoderLayer(32, 4, 64, 0.0, activation="gelu", batch_first=True, norm_first=True)
    ref = torch.nn.TransformerEncoderLayer(32, 4, 64, 0.0, activation="gelu", batch_first=True, norm_first=True)
    ref.load_state_dict(ours.state_dict())  # same parameters, same keys
    x = torch.randn(3, 7, 32)
    mask = torch.triu(torch.full((7, 7), float("-inf")), 1)
    assert torch.equal(ours(x, src_mask=mask), ref(x, src_mask=mask))
    with torch.autocast("cpu", dtype=torch.bfloat16):  # native or emulated bf16: the same layer within bf16's error
        y = ours(x, src_mask=mask)
    torch.testing.assert_close(y.float(), ref(x, src_mask=mask), atol=0.05, rtol=0.05)


def test_checkpoints_do_not_depend_on_what_trained_them(tmp_path):
    """A policy trained in bf16 saves fp32 CPU weights; loaded in a fresh model it acts the same in fp32 as the
    trained model does."""
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy
    from hinflow.runlog import load_checkpoint, save_checkpoint

    model, batch, loss_fn = _policy_and_batch()
    _train(model, batch, loss_fn, "bf16", steps=5)  # emulated where the CPU has no bf16 instructions
    save_checkpoint(tmp_path / "p.pt", {"kind": "policy", "config": model.cfg, "state_dict": compute.cpu_state_dict(model)})
    ck = load_checkpoint(tmp_path / "p.pt", "policy")
    assert all(v.device.type == "cpu" and v.dtype == torch.float32 for v in ck["state_dict"].values())
    back = FlowPolicy(PolicyConfig(**ck["config"]))  # the config is stored as data
    back.load_state_dict(ck["state_dict"])
    obs = {k: batch[k][0] for k in ("images", "proprio", "flows")}
    model.eval(), back.eval()
    np.testing.assert_array_equal(model.select_action(obs), back.select_action(obs))


def _remember_many(args):
    worker, n = args
    return [compute._remember(f"key-{worker}-{i}", {"precision": "fp32", "by": worker}) for i in range(n)]


def test_processes_sharing_the_precision_cache_keep_every_entry_and_agree_on_each(tmp_path, monkeypatch):
    """Cells side by side and test workers share one cache: writers take turns, none drops another's entry, and the
    first to store a key decides it for all."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    monkeypatch.setenv("HINFLOW_CACHE", str(tmp_path))
    with ProcessPoolExecutor(4, mp_context=multiprocessing.get_context("fork")) as pool:
        list(pool.map(_remember_many, [(w, 25) for w in range(4)]))
    cache = json.loads((tmp_path / "precision.json").read_text())
    assert sorted(cache) == sorted(f"key-{w}-{i}" for w in range(4) for i in range(25))
    assert compute._remember("key-0-0", {"precision": "bf16", "by": "late"}) == {"precision": "fp32", "by": 0}
    assert json.loads((tmp_path / "precision.json").read_text())["key-0-0"]["by"] == 0


def test_auto_measures_once_and_caches(tmp_path, monkeypatch):
    monkeypatch.setenv("HINFLOW_CACHE", str(tmp_path))
    monkeypatch.setattr(compute, "bf16_native", lambda device: True)
    calls = []

    def fake(model, loss_fn, batch, device, repeats=3):
        calls.append(1)
        return {"fp32": 1.0, "bf16": 0.5}

    monkeypatch.setattr(compute, "measure_update", fake)
    model, batch, loss_fn = _planner_and_batch()
    assert compute.choose_precision("auto", CPU, model, loss_fn, batch, log=lambda *a: None) == "bf16"
    assert compute.choose_precision("auto", CPU, model, loss_fn, batch, log=lambda *a: None) == "bf16"
    assert len(calls) == 1 and (tmp_path / "precision.json").exists()
    monkeypatch.setattr(compute, "cpu_name", lambda: "another CPU")  # a cache carried to another machine
    assert compute.choose_precision("auto", CPU, model, loss_fn, batch, log=lambda *a: None) == "bf16"
    assert len(calls) == 2
    monkeypatch.setattr(compute, "measure_update", lambda *a, **k: {"fp32": 1.0, "bf16": 0.99})
    other, b2, _ = _planner_and_batch(B=4)  # another batch shape is another measurement: bf16 not faster
    assert compute.choose_precision("auto", CPU, other, loss_fn, b2, log=lambda *a: None) == "fp32"
    monkeypatch.setattr(compute, "bf16_native", lambda device: False)
    assert compute.choose_precision("auto", CPU, model, loss_fn, batch) == "fp32"  # no native bf16: never


@pytest.mark.parametrize("amx, avx512_bf16, expected", [(True, False, "amx"), (False, True, "avx512_bf16"),
                                                        (True, True, "amx"), (False, False, "none")])
def test_cpu_bf16_instructions(monkeypatch, amx, avx512_bf16, expected):
    """AMX tiles or AVX512-BF16 (recent AMD EPYC, Intel Cooper Lake) is native bf16; with neither it is emulated."""
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16, raising=False)
    assert compute.cpu_bf16() == expected
    assert compute.bf16_native(CPU) is (expected != "none")


def test_measure_update_leaves_model_and_rng_alone():
    model, batch, loss_fn = _planner_and_batch()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    t = compute.measure_update(model, loss_fn, batch, CPU, repeats=1)
    assert set(t) == {"fp32", "bf16"} and all(v > 0 for v in t.values())
    assert torch.equal(torch.rand(3), expected)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())


def test_threads_follow_the_free_cores(monkeypatch):
    monkeypatch.setattr(compute.os, "cpu_count", lambda: 8)
    monkeypatch.setattr(compute.os, "getloadavg", lambda: (6.2, 0, 0))
    assert compute.free_cores() == 2
    assert compute.threads_for(1) == 2 and compute.threads_for(3) == 1 and compute.threads_for(3, requested=4) == 4
    monkeypatch.setattr(compute.os, "getloadavg", lambda: (0.1, 0, 0))
    assert compute.threads_for(2) == 4


def test_devices_and_bad_names():
    assert compute.resolve_device("cpu") == CPU
    assert compute.resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(HinflowError, match="--device must be"):
        compute.resolve_device("tpu")
    with pytest.raises(HinflowError, match="--precision must be"):
        compute.choose_precision("fp8", CPU)
    if not torch.cuda.is_available():
        r = subprocess.run([sys.executable, "-m", "hinflow.cli", "pretrain", "--device", "cuda", "--demos", "nowhere"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "torch sees no CUDA GPU" in r.stderr and "Traceback" not in r.stderr


def test_paper_preset_is_the_papers_schedule():
    from hinflow.pipeline.run import PRESETS, RunConfig, budget, model_configs
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.policy.configuration import PolicyConfig

    assert PRESETS["default"] is PRESETS["cpu"]
    b = budget(RunConfig(preset="paper"))
    assert (b["online_steps"], b["utd"], b["policy_batch"], b["planner_batch"], b["seed_steps"]) == (80_000, 1.0, 64, 64, 4000)
    planner, policy = model_configs(RunConfig(preset="paper"), b)
    assert planner == PlannerConfig.paper() and (planner.image_size, planner.dim, planner.depth, planner.dropout) == (128, 384, 8, 0.2)
    assert policy == PolicyConfig.paper()
    assert model_configs(RunConfig(), budget(RunConfig()))[0] == PlannerConfig()
    # the online phase gets the preset's learning rate: the authors' 5e-4 at paper size, 2e-4 at the CPU default
    from pathlib import Path

    from hinflow.pipeline.run import online_config

    lr = {preset: online_config(RunConfig(preset=preset), budget(RunConfig(preset=preset)), Path("p"), Path("q"),
                                Path("d"), Path("o")).lr for preset in ("paper", "cpu", "demo", "tiny")}
    assert lr == {"paper": 5e-4, "cpu": 2e-4, "demo": 2e-4, "tiny": 2e-4}


@pytest.mark.sim
def test_prefetching_loader_trains_the_same_planner(tiny_pipeline, tmp_path):
    """Loader worker processes only prepare batches ahead: the weights match the in-process loader's exactly."""
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner
    from hinflow.runlog import load_checkpoint

    weights = []
    for workers in (0, 2):
        cfg = TrainPlannerConfig(data=(tiny_pipeline["demos"],), out=tmp_path / f"w{workers}", steps=6, batch_size=4,
                                 val_fraction=0.0, progress=False, threads=1, precision="fp32", loader_workers=workers,
                                 model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2))
        res = train_planner(cfg)
        assert (res["device"], res["precision"]) == ("cpu", "fp32")
        assert 0.0 <= res["data_wait_s"] < res["train_s"]  # the learner's time blocked on the loader, of the loop's
        weights.append(load_checkpoint(tmp_path / f"w{workers}" / "planner.pt", "planner")["state_dict"])
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


@pytest.mark.sim
def test_minutes_sizes_the_planner_steps_from_a_timed_update_and_a_resume_keeps_them(tiny_pipeline, tmp_path):
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.runlog import load_checkpoint, read_config
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    out = tmp_path / "sized"
    cfg = TrainPlannerConfig(data=(tiny_pipeline["demos"],), out=out, minutes=0.02, batch_size=4, val_fraction=0.0,
                             progress=False, threads=1, precision="fp32",
                             model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2))
    res = train_planner(cfg)
    sized = res["sized"]
    assert sized["steps"] == int(0.02 * 60 / sized["measured_s_per_update"]) >= 1
    assert res["steps"] == sized["steps"] != cfg.steps  # --steps (18,000 by default) gave way to the timing
    assert read_config(out)["steps"] == sized["steps"] and load_checkpoint(out / "planner.pt", "planner")["step"] == sized["steps"]
    # a stage stopped before its first checkpoint, resumed: the recorded steps stand, not a new timing
    (out / "planner.pt").unlink()
    again = train_planner(replace(cfg, resume=True))
    assert again["sized"] == {"minutes": 0.02, "steps": sized["steps"], "kept_from": "config.json"}
    assert again["steps"] == sized["steps"]
    (out / "planner.pt").unlink()
    with pytest.raises(HinflowError, match="other settings: minutes"):
        train_planner(replace(cfg, resume=True, minutes=0.5))
    with pytest.raises(HinflowError, match="--minutes must be above 0"):
        TrainPlannerConfig(minutes=0)
