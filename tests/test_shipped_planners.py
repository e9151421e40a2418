"""Shipped planners (models/planners/<task>/): each is what its card says and plans for its task; `hinflow run`
takes a fitting one by default, records which, and refuses a given planner that does not fit."""
import json
import shutil
from pathlib import Path

import pytest
import torch

from hinflow.errors import HinflowError
from hinflow.planner.folder import WEIGHTS_FILE, load_planner_folder, save_planner_folder, sha256
from hinflow.planner.shipped import CARD_FILE, README_FILE, check_shipped, list_shipped, render_readme
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer

REPO_PLANNERS = Path(__file__).resolve().parent.parent / "models" / "planners"
SHIPPED = sorted(p for p in REPO_PLANNERS.glob("*") if (p / CARD_FILE).exists())
CARD_KEYS = {"task", "env_id", "sha256", "steps", "wall_s", "cpu", "commands", "git", "eval", "events"}


def test_the_place_sphere_planner_is_shipped():
    assert "place-sphere" in [p.name for p in SHIPPED]


def test_a_libero_task_s_planner_is_shipped_under_its_backend_s_name():
    from hinflow.planner.shipped import shipped_folder

    assert shipped_folder("libero/place-butter") == REPO_PLANNERS / "libero-place-butter"
    assert shipped_folder("maniskill/place-sphere") == REPO_PLANNERS / "place-sphere"
    assert "libero-place-butter" in [p.name for p in SHIPPED]


@pytest.mark.parametrize("folder", SHIPPED, ids=[p.name for p in SHIPPED])
def test_a_shipped_planner_is_what_its_card_says(folder):
    card = check_shipped(folder)  # the weights' sha256 is the card's
    assert CARD_KEYS <= set(card)
    assert card["sha256"] == sha256(folder / WEIGHTS_FILE)
    assert (folder / WEIGHTS_FILE).stat().st_size <= 10 * 2**20
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["tasks"] == [card["task"]] and cfg["env_ids"][card["task"]] == card["env_id"]
    assert cfg["steps"] == card.get("total_steps", card["steps"]) >= 18_000  # a fine-tune's: its source's and its own
    model = load_planner_folder(folder)
    assert json.loads(json.dumps(cfg["model"])) == card["model"] == {k: getattr(model.cfg, k) for k in card["model"]}
    assert (folder / README_FILE).read_text() == render_readme(card)  # the README is the card, rendered
    ev = card["eval"]
    assert all(ev["planner"][f"px_err_at_{h}"] < min(ev["zero_motion"][f"px_err_at_{h}"],
                                                      ev["constant_velocity"][f"px_err_at_{h}"]) for h in (8, 16))


@pytest.mark.sim
@pytest.mark.parametrize("folder", [pytest.param(p, marks=[pytest.mark.libero] * p.name.startswith("libero-"))
                                    for p in SHIPPED], ids=[p.name for p in SHIPPED])
def test_a_shipped_planner_plans_for_its_task(folder, tmp_path):
    """On a fresh expert video of its task (a seed no planner trained on), it predicts the points' next 16 steps
    better than leaving them where they are."""
    from hinflow.data.collect import collect
    from hinflow.data.datasets import PlannerDataset, load_episodes
    from hinflow.planner.evaluate import evaluate_planner

    card = check_shipped(folder)
    collect(card["task"], 1, "videos", tmp_path / "v", seed=7_000_000, progress=False)
    model = load_planner_folder(folder)
    ev = evaluate_planner(model, PlannerDataset(load_episodes(tmp_path / "v", model.cfg.image_size)))
    assert ev["planner"]["px_err_at_16"] < ev["zero_motion"]["px_err_at_16"]


def test_a_fine_tuned_planner_s_card_names_what_it_started_from_and_every_command(tmp_path):
    from hinflow.planner.shipped import make_card

    source = json.loads((REPO_PLANNERS / "place-sphere" / CARD_FILE).read_text())
    videos = tmp_path / "videos"
    videos.mkdir()
    (videos / "collection.json").write_text(json.dumps({**source["videos"][0], "made_by": [
        {"command": source["commands"][0]}]}))
    train = tmp_path / "tuned"
    train.mkdir()
    (train / "config.json").write_text(json.dumps({"data": [str(videos)], "batch_size": 32, "lr": 5e-4, "seed": 0,
                                                   "model": source["model"], "init": "models/planners/place-sphere"}))
    record = {k: source[k] for k in ("train_episodes", "val_episodes", "threads", "precision", "device", "train_s",
                                     "s_per_update", "eval")}
    record.update(steps=3000, git="abc1234", cpu="AMD EPYC", events={source["task"]: source["events"]},
                  command="hinflow train-planner --init models/planners/place-sphere --steps 3000")
    (train / "planner_eval.json").write_text(json.dumps(record))
    with pytest.raises(HinflowError, match="before fine-tunes recorded what they started from"):
        make_card(train, source["task"])
    record["init"] = {"path": "models/planners/place-sphere", "sha256": source["sha256"], "steps": None,
                      "card": source}  # its updates read from its card
    (train / "planner_eval.json").write_text(json.dumps(record))
    card = make_card(train, source["task"])
    source_steps = source.get("total_steps") or source["steps"]
    assert card["steps"] == 3000 and card["total_steps"] == source_steps + 3000
    assert card["init"]["sha256"] == source["sha256"] and card["init"]["git"] == source["git"]
    assert card["init"]["total_steps"] == source_steps
    # the source's commands, then the fine-tune's; the shared videos' collection named once
    assert card["commands"] == [*dict.fromkeys([*source["commands"], record["command"]])]
    card["sha256"] = "0" * 64
    assert f"fine-tuned from the planner with sha256 `{source['sha256'][:12]}" in render_readme(card)


def _folder(tmp_path, name, tasks, cfg=None):
    torch.manual_seed(0)
    return save_planner_folder(TrackTransformer(cfg or PlannerConfig.small()), tasks, tmp_path / name, steps=5)


def test_a_given_planner_of_another_task_or_image_size_is_refused_in_one_line(tmp_path):
    from hinflow.pipeline.run import RunConfig, choose_planner, budget

    poke = _folder(tmp_path, "poke", ["maniskill/poke-cube"])
    big = _folder(tmp_path, "big", ["maniskill/place-sphere"], PlannerConfig())
    fits = _folder(tmp_path, "fits", ["maniskill/place-sphere"])
    cfg = RunConfig(preset="tiny", root=tmp_path / "root", planner=str(poke))
    with pytest.raises(HinflowError, match=r"^--planner .*poke plans for maniskill/poke-cube, not for "
                                           r"maniskill/place-sphere$"):
        choose_planner(cfg, budget(cfg))
    cfg = RunConfig(preset="tiny", root=tmp_path / "root", planner=str(big))  # the tiny preset's planner is 64 px
    with pytest.raises(HinflowError, match=r"^--planner .*big has image_size 128 where this run's planner has 64$"):
        choose_planner(cfg, budget(cfg))
    cfg = RunConfig(preset="tiny", root=tmp_path / "root", planner=str(fits))
    assert choose_planner(cfg, budget(cfg)) == ("given", fits)
    with pytest.raises(HinflowError, match="no such path"):
        RunConfig(planner=str(tmp_path / "missing"))
    with pytest.raises(HinflowError, match="add --planner train"):
        RunConfig(planner_steps=100)


def test_a_shipped_planner_of_another_variant_or_with_changed_weights_is_not_taken(tmp_path, monkeypatch):
    from hinflow.planner.shipped import shipped_for

    monkeypatch.setenv("HINFLOW_MODELS", str(tmp_path / "models"))
    folder = _folder(tmp_path / "models" / "planners", "place-sphere", ["maniskill/place-sphere"])
    (folder / CARD_FILE).write_text(json.dumps({"sha256": sha256(folder / WEIGHTS_FILE)}))
    assert shipped_for("maniskill/place-sphere", PlannerConfig.small()) == (folder, "")
    found, why = shipped_for("maniskill/place-sphere", PlannerConfig())
    assert found is None and "image_size 64 where this run's planner has 128" in why
    cfg = json.loads((folder / "config.json").read_text())
    # a fine-tune trained without masking or dropout still has the run's network: it is taken
    (folder / "config.json").write_text(json.dumps({**cfg, "model": {**cfg["model"], "mask_ratio": 0.0,
                                                                     "dropout": 0.3}}))
    assert shipped_for("maniskill/place-sphere", PlannerConfig.small()) == (folder, "")
    (folder / "config.json").write_text(json.dumps({**cfg, "env_ids": {"maniskill/place-sphere": "PlaceSphere-v1"}}))
    found, why = shipped_for("maniskill/place-sphere", PlannerConfig.small())
    assert found is None and "was trained on PlaceSphere-v1 videos" in why
    (folder / "config.json").write_text(json.dumps(cfg))
    (folder / WEIGHTS_FILE).write_bytes((folder / WEIGHTS_FILE).read_bytes() + b" ")
    with pytest.raises(HinflowError, match="the weights were changed after shipping"):
        shipped_for("maniskill/place-sphere", PlannerConfig.small())


@pytest.mark.e2e
def test_run_takes_the_shipped_planner_and_records_it(tiny_pipeline, tmp_path, monkeypatch):
    """A planner trained and shipped by the commands (events on one held-out episode) fits the tiny preset: the
    run collects no videos, trains no planner, and names the shipped planner (and its sha256) in summary.json;
    a second shipping of a planner that is no better is refused and the first is kept."""
    from hinflow.pipeline.run import RunConfig, run
    from hinflow.planner.shipped import read_card, ship_planner
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    monkeypatch.setenv("HINFLOW_MODELS", str(tmp_path / "models"))
    train = tmp_path / "trained"
    train_planner(TrainPlannerConfig(data=(tiny_pipeline["demos"],), out=train, steps=5, batch_size=8,
                                     model=PlannerConfig.small(), event_episodes=1, threads=1, progress=False))
    with pytest.raises(HinflowError, match="trained on videos of maniskill/place-sphere, not of maniskill/poke-cube"):
        ship_planner(train, "maniskill/poke-cube", commands=["hinflow train-planner ..."])
    dest = ship_planner(train, "maniskill/place-sphere")
    card = read_card(dest)
    assert card["commands"] and card["commands"][-1] == json.loads((train / "planner_eval.json").read_text())["command"]
    assert [r["name"] for r in list_shipped()] == ["place-sphere"]
    with pytest.raises(HinflowError, match="pass --replace"):
        ship_planner(train, "maniskill/place-sphere")
    with pytest.raises(HinflowError, match="is not better than the shipped"):
        ship_planner(train, "maniskill/place-sphere", replace=True)
    assert read_card(dest) == card

    root = tmp_path / "root"
    shutil.copytree(tiny_pipeline["demos"], root / "data" / "place-sphere" / "demos")
    s = run(RunConfig(preset="tiny", root=root, threads=1, eval_workers=0, collect_workers=1, progress=False))
    assert s["planner_used"] == {"source": "shipped", "name": "place-sphere", "path": str(dest),
                                 "sha256": card["sha256"], "spec": str(dest)}
    assert "train planner" not in s["stage_s"] and "collect videos" not in s["stage_s"]
    assert not (root / "data" / "place-sphere" / "videos").exists() and not (root / "planner").exists()
    assert s["used"]["planner_steps"] == 5
    # the same run folder on another planner: refused, nothing redone
    other = _folder(tmp_path, "other", ["maniskill/place-sphere"])
    with pytest.raises(HinflowError, match=r"was run on the shipped planner .* this run's is the given planner"):
        run(RunConfig(preset="tiny", root=root, threads=1, eval_workers=0, collect_workers=1, progress=False,
                      planner=str(other)))
