"""Shipped planners: the flow planners of the paper's tasks, trained once and kept in the repository as data.

One folder per task under `models/planners/<task's short name>/`: a planner folder (hinflow.planner.folder:
config.json + model.safetensors) with `card.json` (how it was made: commands, git SHA, CPU, wall time; the
weights' sha256; held-out and gripper-event metrics beside zero motion and constant velocity) rendered into a
README.md beside it. `hinflow run` takes a task's shipped planner by default when the run's planner settings
match it. HINFLOW_MODELS names another models folder (a wheel install, or planners of your own).
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

from hinflow.errors import HinflowError
from hinflow.planner.folder import WEIGHTS_FILE, fit_problems, read_planner_config, sha256
from hinflow.planner.track_transformer import PlannerConfig
from hinflow.tasks import get_task

CARD_FILE, README_FILE = "card.json", "README.md"
HORIZONS = (4, 8, 16)


def models_root() -> Path:
    """Where the shipped models live: $HINFLOW_MODELS, else the repository's models/ (an editable install)."""
    env = os.environ.get("HINFLOW_MODELS")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "models"


def short_name(task: str) -> str:
    """The shipped folder's name: the task's, after its backend's outside ManiSkill (libero-place-butter)."""
    spec = get_task(task)
    name = spec.name.split("/")[-1]
    return name if spec.backend == "maniskill" else f"{spec.backend}-{name}"


def shipped_folder(task: str) -> Path:
    return models_root() / "planners" / short_name(task)


def read_card(folder) -> dict:
    path = Path(folder) / CARD_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise HinflowError(f"{path}: not a readable planner card ({e})") from None


def check_shipped(folder) -> dict:
    """A shipped planner folder's card, after checking that its weights are the ones the card names."""
    card = read_card(folder)
    found = sha256(Path(folder) / WEIGHTS_FILE)
    if found != card.get("sha256"):
        raise HinflowError(f"{folder}: {WEIGHTS_FILE} has sha256 {found[:12]}..., its card names "
                           f"{str(card.get('sha256'))[:12]}...: the weights were changed after shipping")
    return card


def shipped_for(task: str, model: PlannerConfig) -> tuple[Path | None, str]:
    """(the task's shipped planner folder, "") where one exists and fits a run whose planner is `model`, else
    (None, why not)."""
    folder = shipped_folder(task)
    if not (folder / CARD_FILE).exists():
        return None, f"no shipped planner for {task} (in {folder.parent})"
    problems = fit_problems(read_planner_config(folder), get_task(task).name, model)
    if problems:
        return None, f"the shipped planner {folder} {'; '.join(problems)}"
    check_shipped(folder)
    return folder, ""


def list_shipped() -> list[dict]:
    """One row per shipped planner: its folder, card facts and headline metrics."""
    root = models_root() / "planners"
    rows = []
    for folder in sorted(p for p in root.glob("*") if (p / CARD_FILE).exists()) if root.is_dir() else []:
        card = read_card(folder)
        ev = card.get("eval", {})
        rows.append({"name": folder.name, "folder": str(folder), "task": card.get("task"),
                     "env_id": card.get("env_id"), "steps": card.get("total_steps") or card.get("steps"),
                     "wall_s": card.get("wall_s"), "start_wrist_px_at_8": _start_error(card) if "eval" in card else None,
                     "cpu": card.get("cpu"), "sha256": card.get("sha256"),
                     "px_err_at_16": {k: ev.get(k, {}).get("px_err_at_16") for k in
                                      ("planner", "zero_motion", "constant_velocity")},
                     "event_discrimination": _discrimination(card)})
    return rows


def _discrimination(card: dict) -> dict:
    ev = card.get("events") or {}
    return {kind: ev.get("discrimination_by_kind", {}).get(kind) for kind in ("grasp", "release")}


def _fmt(x, spec=".2f") -> str:
    return "—" if x is None else format(x, spec)


def render_readme(card: dict) -> str:
    """The card as a short model page."""
    ev, events = card["eval"], card.get("events") or {}
    rows = "\n".join(f"| {name.replace('_', ' ')} | " + " | ".join(_fmt(ev[name].get(f"px_err_at_{h}"))
                                                                 for h in HORIZONS) + " |"
                     for name in ("planner", "zero_motion", "constant_velocity"))
    disc = _discrimination(card)
    starts = ev.get("first_steps")
    near = events.get("near_events", {}).get("planner", {})
    first_key = next((k for k in events if k.startswith("first_") and k.endswith("_steps")), "first_8_steps")
    first_n = first_key.split("_")[1]
    first = events.get(first_key, {}).get("discrimination_by_kind", {})
    lines = [
        f"# Flow planner for `{card['task']}` ({card['env_id']})",
        "",
        f"The track transformer `hinflow run --task {card['task']}` uses by default: it predicts the next "
        f"{card['model']['horizon']} positions of each query point from one {card['model']['image_size']} px frame "
        f"of each view. Weights: `{WEIGHTS_FILE}`, sha256 `{card['sha256']}`. Facts as data: `{CARD_FILE}`.",
        "",
        "## How it was made",
        "",
        f"{card['train_episodes']} training and {card['val_episodes']} held-out videos of the scripted expert; "
        + (f"fine-tuned from the planner with sha256 `{card['init']['sha256'][:12]}…` "
           f"({_fmt(card['init'].get('total_steps') or card['init'].get('steps'), ',')} updates, git "
           f"{card['init'].get('git') or '—'}), "
           f"{_fmt(card.get('total_steps'), ',')} updates in all, the last " if card.get("init") else "")
        + f"{card['steps']:,} updates at batch {card['batch_size']}, lr {card['lr']:g}, "
        + (f"in {card['wall_s'] / 60:.1f} min (loading the videos included)" if not card.get("resumed_at") else
           f"resumed from its checkpoint at update {card['resumed_at']:,}, the last "
           f"{card['steps'] - card['resumed_at']:,} in {card['wall_s'] / 60:.1f} min (loading the videos included)")
        + f" on {card['cpu']} ({card['threads']} threads, {card['precision']}), hinflow git {card['git']}.",
        "",
        "```bash",
        *card["commands"],
        "```",
        "",
        "## Held-out videos",
        "",
        "Mean error of the visible future positions, pixels at 128 px:",
        "",
        "| | " + " | ".join(f"@{h}" for h in HORIZONS) + " |",
        "|---|" + "---|" * len(HORIZONS),
        rows,
        *([] if not starts else [
            "",
            f"Over plans from each held-out video's first {starts['frames']} frames only (the arm where every "
            f"episode starts, the approach decided by where the objects are), @8: third-person camera "
            f"{_fmt(starts['third']['planner']['px_err_at_8'])} px, wrist camera "
            f"{_fmt(starts['wrist']['planner']['px_err_at_8'])} px (zero motion "
            f"{_fmt(starts['third']['zero_motion']['px_err_at_8'])} / {_fmt(starts['wrist']['zero_motion']['px_err_at_8'])})."]),
        "",
        "## Gripper events",
        "",
        f"On {events.get('episodes', 0)} held-out simulated expert episodes: the share of grasps and releases whose "
        f"predicted flows are nearer what the gripper does than the alternative continuation (hinflow.planner."
        f"events): grasp {_fmt(disc['grasp'], '.0%')}, release {_fmt(disc['release'], '.0%')}; error near the "
        f"events {' / '.join(_fmt(near.get(f'px_err_at_{h}')) for h in HORIZONS)} px at "
        f"{' / '.join(f'@{h}' for h in HORIZONS)}. Over only the first {first_n} steps (what the CPU policy reads of "
        f"a plan): grasp {_fmt(first.get('grasp'), '.0%')}, release {_fmt(first.get('release'), '.0%')}.",
        "",
    ]
    return "\n".join(lines)


def _start_error(card: dict) -> float | None:
    """The wrist camera's error @8 over plans from the held-out videos' first frames (hinflow.planner.evaluate)."""
    return card["eval"].get("first_steps", {}).get("wrist", {}).get("planner", {}).get("px_err_at_8")


def _score(card: dict, starts: bool = False) -> tuple[float, ...]:
    """What "better" means between two planners of one task: higher mean event discrimination (grasps and releases,
    what the policy's success turns on), then, where both cards have it (`starts`), lower wrist error on plans from
    the videos' first frames (what decides the approach: docs/experiments/2026-12-24-place-sphere-planner-first-
    plan.md), then lower held-out error at the last horizon."""
    disc = [d for d in _discrimination(card).values() if d is not None]
    return ((sum(disc) / len(disc) if disc else 0.0), -_start_error(card) if starts else 0.0,
            -card["eval"]["planner"][f"px_err_at_{HORIZONS[-1]}"])


def make_card(train_dir, task: str, commands: list[str] | None = None) -> dict:
    """A finished `hinflow train-planner` folder's card: its records (planner_eval.json, config.json, the videos'
    collection.json) and the commands that made it (recorded since stages record them, else `commands`)."""
    train_dir = Path(train_dir)
    try:
        res = json.loads((train_dir / "planner_eval.json").read_text())
        cfg = json.loads((train_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise HinflowError(f"{train_dir}: not a finished train-planner folder ({e})") from None
    spec = get_task(task)
    if "eval" not in res:
        raise HinflowError(f"{train_dir}: trained without held-out videos (--val-fraction 0): nothing to put on a card")
    events = (res.get("events") or {}).get(spec.name)
    if events is None or "discrimination_by_kind" not in events:
        raise HinflowError(f"{train_dir}: no gripper-event metrics for {spec.name}: train with --event-episodes 30")
    videos = []
    for folder in cfg["data"]:
        manifest = Path(folder) / "collection.json"
        videos.append(json.loads(manifest.read_text()) if manifest.exists() else {"folder": folder})
    recorded = [m["command"] for v in videos for m in v.get("made_by", [])] + ([res["command"]] if "command" in res
                                                                              else [])
    init = res.get("init")
    if cfg.get("init") and not init:
        raise HinflowError(f"{train_dir}: fine-tuned from {cfg['init']} before fine-tunes recorded what they started "
                           f"from: train it again to ship it")
    source = (init or {}).get("card") or _training_record(init)
    # a fine-tune is made by its source's commands, then its own (the same videos' collection named once)
    commands = list(dict.fromkeys([*source.get("commands", []), *(commands or recorded)]))
    if not commands:
        raise HinflowError(f"{train_dir}: its records name no commands (made before they were recorded): give them")
    if init:
        before = init.get("steps") or source.get("total_steps") or source.get("steps")  # None: not recorded
        fine_tuned = {"init": {"path": init["path"], "sha256": init["sha256"], "total_steps": before,
                               **{k: source.get(k) for k in ("steps", "git", "cpu", "wall_s")}},
                      "total_steps": before + res["steps"] if before else None}
    else:
        fine_tuned = {}
    return {"task": spec.name, "env_id": spec.env_id, "steps": res["steps"], **fine_tuned, "batch_size": cfg["batch_size"],
            "lr": cfg["lr"], "seed": cfg["seed"], "model": cfg["model"],
            "train_episodes": res["train_episodes"], "val_episodes": res["val_episodes"],
            "videos": [{k: v.get(k) for k in ("task", "env_id", "base_seed", "written", "attempts", "fixed_timing",
                                              "action_noise", "image_size")} for v in videos],
            "commands": commands, "git": res.get("git"), "cpu": res.get("cpu"), "threads": res["threads"],
            "precision": res["precision"], "device": res["device"],
            # the training's wall time, loading the videos included; then with the held-out and event evaluations
            "wall_s": res.get("wall_s_to_checkpoint", res["train_s"]), "wall_s_with_evaluations": res.get("wall_s"),
            "train_s": res["train_s"], "s_per_update": res["s_per_update"], "resumed_at": res.get("resumed_at"),
            "eval": res["eval"], "events": {k: v for k, v in events.items() if k != "rows"}}


def _training_record(init: dict | None) -> dict:
    """What a fine-tune's source planner.pt records of itself when it has no card: its train-planner folder's
    planner_eval.json (updates, git, CPU, wall time), else nothing."""
    path = Path(init["path"]).parent / "planner_eval.json" if init else None
    if path is None or not path.exists():
        return {}
    res = json.loads(path.read_text())
    return {"steps": res.get("steps"), "git": res.get("git"), "cpu": res.get("cpu"),
            "wall_s": res.get("wall_s_to_checkpoint", res.get("train_s"))}


def ship_planner(train_dir, task: str, commands: list[str] | None = None, git: str | None = None,
                 replace: bool = False) -> Path:
    """Make `train_dir`'s planner the shipped planner of `task` (models/planners/<short name>/). An existing one is
    replaced only with `replace` and only by a better one (_score), measured on the cards."""
    import shutil
    import tempfile

    from hinflow.planner.checkpoint import load_planner
    from hinflow.planner.folder import save_planner_folder
    from hinflow.runlog import load_checkpoint

    if not (Path(train_dir) / "planner.pt").exists():
        raise HinflowError(f"{train_dir}: not a finished train-planner folder (no planner.pt)")
    name = get_task(task).name
    tasks = load_checkpoint(Path(train_dir) / "planner.pt", "planner").get("tasks") or [name]
    if name not in tasks:
        raise HinflowError(f"{train_dir} was trained on videos of {', '.join(tasks)}, not of {name}")
    card = make_card(train_dir, task, commands)
    if git:
        card["git"] = git
    if card["git"] in (None, "unknown"):
        raise HinflowError(f"{train_dir}: its records name no git SHA: give the one it was trained at")
    dest = shipped_folder(task)
    if (dest / CARD_FILE).exists():
        old = read_card(dest)
        if not replace:
            raise HinflowError(f"{dest} already holds a shipped planner: pass --replace to replace it with a better one")
        starts = _start_error(card) is not None and _start_error(old) is not None
        if _score(card, starts) <= _score(old, starts):
            raise HinflowError(f"{train_dir} is not better than the shipped {dest} (event discrimination, "
                               f"{'first-frames wrist error @8, ' * starts}error @{HORIZONS[-1]}: "
                               f"{_score(card, starts)} vs {_score(old, starts)}): kept the shipped one")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp's 0700 would otherwise be the shipped folder's
        model = load_planner(Path(train_dir) / "planner.pt")
        card["model"] = asdict(model.cfg)  # as built (the task embedding sized to the registry), not as asked
        staged = save_planner_folder(model, tasks, tmp / "planner", steps=card.get("total_steps") or card["steps"])
        card["sha256"] = sha256(staged / WEIGHTS_FILE)
        (staged / CARD_FILE).write_text(json.dumps(card, indent=2) + "\n")
        (staged / README_FILE).write_text(render_readme(card))
        for f in staged.iterdir():
            f.chmod(0o644)
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(staged, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest
