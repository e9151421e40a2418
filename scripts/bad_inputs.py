"""Every command given broken input, as a new user would: each case must end with one line on stderr naming the
problem ("hinflow: error: ..."), a non-zero exit, no traceback, and every file of the workspace byte-identical
(nothing written, nothing removed). No simulator is needed: the workspace's data and models are synthetic.

Usage: python scripts/bad_inputs.py [--only SUBSTRING]
       -> benchmarks/results/bad_inputs.json and the table in docs/reliability.md
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "docs" / "reliability.md"
START, END = "<!-- bad-inputs:start -->", "<!-- bad-inputs:end -->"

# (command, the input, argv); {ws} is the workspace. Paths under {ws}/new/ do not exist.
CASES = [
    ("(none)", "no command", ""),
    ("(none)", "an unknown command", "train"),
    ("collect", "--episodes 0", "collect --episodes 0 --out {ws}/new/a"),
    ("collect", "--episodes -3", "collect --episodes -3 --out {ws}/new/a"),
    ("collect", "--episodes abc", "collect --episodes abc --out {ws}/new/a"),
    ("collect", "--point-sets 0", "collect --point-sets 0 --out {ws}/new/a"),
    ("collect", "--workers 0", "collect --workers 0 --out {ws}/new/a"),
    ("collect", "--action-noise -1", "collect --action-noise -1 --out {ws}/new/a"),
    ("collect", "an unknown --kind", "collect --kind images --out {ws}/new/a"),
    ("collect", "an unknown --task", "collect --task maniskill/nope --out {ws}/new/a"),
    ("collect", "an existing dataset without --resume", "collect --kind demos --episodes 5 --out {ws}/demos"),
    ("collect", "an unknown option", "collect --episode 3 --out {ws}/new/a"),
    ("import-videos", "a source folder that does not exist", "import-videos {ws}/new/src --out {ws}/new/a"),
    ("import-videos", "a source folder with no episodes", "import-videos {ws}/empty --out {ws}/new/a"),
    ("import-videos", "an --out that exists", "import-videos {ws}/empty --out {ws}/demos"),
    ("import-videos", "an unknown --tracker", "import-videos {ws}/empty --out {ws}/new/a --tracker sift"),
    ("export", "a source folder that does not exist", "export {ws}/new/src --out {ws}/new/a"),
    ("export", "a folder with no episode files", "export {ws}/empty --out {ws}/new/a"),
    ("export", "an --out that exists", "export {ws}/demos --out {ws}/videos"),
    ("export", "an unknown --format", "export {ws}/demos --out {ws}/new/a --format rlds"),
    ("export", "--val-fraction 1", "export {ws}/demos --out {ws}/new/a --val-fraction 1"),
    ("import", "an ATM folder with no *.hdf5 files", "import {ws}/foreign --out {ws}/new/a --task x"),
    ("import", "a folder that is not a LeRobot dataset", "import {ws}/empty --format lerobot --out {ws}/new/a --task x"),
    ("import", "--cameras with one name", "import {ws}/empty --format lerobot --out {ws}/new/a --cameras a"),
    ("dataset-info", "a folder that does not exist", "dataset-info {ws}/new/a"),
    ("dataset-info", "a folder with no episode files", "dataset-info {ws}/empty"),
    ("dataset-info", "a truncated episode file", "dataset-info {ws}/truncated"),
    ("dataset-info", "an HDF5 file of another program", "dataset-info {ws}/foreign"),
    ("show-flows", "an unknown --task", "show-flows --task nope --out {ws}/new/a.mp4"),
    ("show-flows", "--every 0", "show-flows --every 0 --out {ws}/new/a.mp4"),
    ("show-flows", "--max-steps 0", "show-flows --max-steps 0 --out {ws}/new/a.mp4"),
    ("train-planner", "--steps 0", "train-planner --data {ws}/videos --out {ws}/new/a --steps 0"),
    ("train-planner", "--batch-size 0", "train-planner --data {ws}/videos --out {ws}/new/a --batch-size 0"),
    ("train-planner", "--val-fraction 1.5", "train-planner --data {ws}/videos --out {ws}/new/a --val-fraction 1.5"),
    ("train-planner", "--lr 0", "train-planner --data {ws}/videos --out {ws}/new/a --lr 0"),
    ("train-planner", "--frames 0", "train-planner --data {ws}/videos --out {ws}/new/a --frames 0"),
    ("train-planner", "a data folder that does not exist", "train-planner --data {ws}/new/v --out {ws}/new/a"),
    ("train-planner", "a data folder with no episodes", "train-planner --data {ws}/empty --out {ws}/new/a"),
    ("train-planner", "videos with NaN tracks", "train-planner --data {ws}/nan_tracks --out {ws}/new/a"),
    ("train-planner", "--horizon 8 (the data holds 16)", "train-planner --data {ws}/videos --out {ws}/new/a --horizon 8"),
    ("train-planner", "a patch size that does not divide the image", "train-planner --data {ws}/videos --out {ws}/new/a --patch-size 7"),
    ("train-planner", "an --out holding a planner", "train-planner --data {ws}/videos --out {ws}/planner"),
    ("train-planner", "--checkpoint-every 0", "train-planner --data {ws}/videos --out {ws}/new/a --checkpoint-every 0"),
    ("train-planner", "--resume of a finished planner", "train-planner --data {ws}/videos --out {ws}/planner --resume"),
    ("pretrain", "--steps -1", "pretrain --demos {ws}/demos --out {ws}/new/a --steps -1"),
    ("pretrain", "--batch-size 0", "pretrain --demos {ws}/demos --out {ws}/new/a --batch-size 0"),
    ("pretrain", "a demos folder that does not exist", "pretrain --demos {ws}/new/d --out {ws}/new/a"),
    ("pretrain", "a demos folder with no episodes", "pretrain --demos {ws}/empty --out {ws}/new/a"),
    ("pretrain", "demos with NaN actions", "pretrain --demos {ws}/nan_actions --out {ws}/new/a --method bc"),
    ("pretrain", "a videos folder (no actions) as demos", "pretrain --demos {ws}/videos --out {ws}/new/a --method bc"),
    ("pretrain", "an unknown --method", "pretrain --demos {ws}/demos --out {ws}/new/a --method gail"),
    ("pretrain", "atm-grid without --planner", "pretrain --demos {ws}/demos --out {ws}/new/a --method atm-grid"),
    ("pretrain", "an --out holding a policy", "pretrain --demos {ws}/demos --out {ws}/policy --method bc"),
    ("pretrain", "--checkpoint-every 0", "pretrain --demos {ws}/demos --out {ws}/new/a --checkpoint-every 0"),
    ("pretrain", "--resume of a finished pretraining", "pretrain --demos {ws}/demos --out {ws}/policy --resume"),
    ("pretrain", "--resume with another learning rate", "pretrain --demos {ws}/demos --out {ws}/pretrain_cut --method bc --resume --lr 0.1"),
    ("online", "--batch-size 0", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a --batch-size 0"),
    ("online", "--env-steps -1", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a --env-steps -1"),
    ("online", "--checkpoint-every 0", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a --checkpoint-every 0"),
    ("online", "--ema-decay 1", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a --ema-decay 1"),
    ("online", "--demo-fraction 2", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a --demo-fraction 2"),
    ("online", "a policy file that does not exist", "online --policy {ws}/new/p.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a"),
    ("online", "a planner checkpoint given as the policy", "online --policy {ws}/planner/planner.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a"),
    ("online", "a truncated policy file", "online --policy {ws}/truncated.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a"),
    ("online", "a policy checkpoint with NaN weights", "online --policy {ws}/nan_policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a"),
    ("online", "an --out holding an online run, without --resume", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/online_run"),
    ("online", "an --out holding other files", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/policy"),
    ("online-vpt", "--eval-episodes 0", "online-vpt --demos {ws}/demos --videos {ws}/videos --out {ws}/new/a --eval-episodes 0"),
    ("online-vpt", "--batch-size 0", "online-vpt --demos {ws}/demos --videos {ws}/videos --out {ws}/new/a --batch-size 0"),
    ("online-vpt", "an --out holding a HinFlow online run", "online-vpt --demos {ws}/demos --videos {ws}/videos --out {ws}/online_run"),
    ("eval", "--episodes 0", "eval --policy {ws}/policy/policy.pt --episodes 0 --out {ws}/new/a"),
    ("eval", "--workers -1", "eval --policy {ws}/policy/policy.pt --workers -1 --out {ws}/new/a"),
    ("eval", "no --policy", "eval --out {ws}/new/a"),
    ("eval", "a policy file that does not exist", "eval --policy {ws}/new/p.pt --out {ws}/new/a"),
    ("eval", "a planner checkpoint given as the policy", "eval --policy {ws}/planner/planner.pt --out {ws}/new/a"),
    ("eval", "a policy checkpoint with NaN weights", "eval --policy {ws}/nan_policy.pt --out {ws}/new/a"),
    ("eval", "an --out holding an evaluation", "eval --policy {ws}/policy/policy.pt --out {ws}/eval_done"),
    ("run", "--utd 0", "run --root {ws}/new/r --utd 0"),
    ("run", "--online-steps 0", "run --root {ws}/new/r --online-steps 0"),
    ("run", "--ema-decay 1.5", "run --root {ws}/new/r --ema-decay 1.5"),
    ("run", "an unknown --preset", "run --root {ws}/new/r --preset huge"),
    ("run", "an unknown --method", "run --root {ws}/new/r --method gail"),
    ("run", "an unknown --task", "run --root {ws}/new/r --task maniskill/nope"),
    ("run", "a root holding more demos than asked", "run --root {ws}/root --preset tiny --demos 1"),
    ("run", "a root whose pretraining was made with other steps", "run --root {ws}/root --preset tiny --method bc --pretrain-steps 9"),
    ("run", "an unknown --retrain stage", "run --root {ws}/root --retrain data"),
    ("run", "oracle flows for a method that acts on none", "run --root {ws}/new/r --planner oracle --method bc"),
    ("run", "oracle flows for a task whose expert cannot start from any state", "run --root {ws}/new/r --planner oracle --task maniskill/pull-cube-tool"),
    ("export-agent", "a policy file that does not exist", "export-agent --policy {ws}/new/p.pt --out {ws}/new/a"),
    ("export-agent", "a planner checkpoint given as the policy", "export-agent --policy {ws}/planner/planner.pt --out {ws}/new/a"),
    ("export-agent", "an --out that holds files", "export-agent --policy {ws}/policy/policy.pt --out {ws}/demos"),
    ("sweep", "--workers 0", "sweep --root {ws}/new/s --workers 0"),
    ("sweep", "a --grid field that does not exist", "sweep --root {ws}/new/s --grid policy.nope=1,2"),
    ("report", "a folder that does not exist", "report {ws}/new/runs"),
    ("report", "a folder with no finished runs", "report {ws}/empty"),
    ("report", "a truncated summary.json", "report {ws}/bad_report/runs"),
    ("diagnose", "paired: folders without episodes.csv", "diagnose paired --before {ws}/empty --after {ws}/empty"),
    ("diagnose", "paired: unequal folder lists", "diagnose paired --before {ws}/eval_done {ws}/eval_done --after {ws}/eval_done"),
    ("diagnose", "paired: an --out that exists", "diagnose paired --before {ws}/eval_done --after {ws}/eval_done --out {ws}/demos/episode_00000.h5"),
    ("diagnose", "flow-gap: a policy file that does not exist", "diagnose flow-gap --policy {ws}/new/p.pt --demos {ws}/demos"),
    ("diagnose", "release-probe: no step to ask at", "diagnose release-probe --policies {ws}/policy/policy.pt --seeds 0"),
    ("diagnose", "rollout-stats: a folder without a buffer", "diagnose rollout-stats --runs {ws}/empty"),
    ("diagnose", "flow-following: --k 0", "diagnose flow-following --runs {ws}/videos --planner {ws}/planner/planner.pt --k 0"),
    # Files are data: a crafted pickle (it would create {ws}/PWNED) in each place a checkpoint is read, and
    # checkpoints missing what their readers need
    ("eval", "a crafted pickle as the policy", "eval --policy {ws}/crafted/policy.pt --out {ws}/new/a"),
    ("eval", "a crafted pickle as the planner", "eval --policy {ws}/policy/policy.pt --planner {ws}/crafted/planner.pt --out {ws}/new/a"),
    ("online", "a crafted pickle as the policy", "online --policy {ws}/crafted/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/new/a"),
    ("online", "a crafted pickle as the planner", "online --policy {ws}/policy/policy.pt --planner {ws}/crafted/planner.pt --demos {ws}/demos --out {ws}/new/a"),
    ("online", "--resume of a run whose checkpoint is a crafted pickle", "online --policy {ws}/policy/policy.pt --planner {ws}/planner/planner.pt --demos {ws}/demos --out {ws}/crafted_online --resume"),
    ("pretrain", "a crafted pickle as the planner", "pretrain --demos {ws}/demos --out {ws}/new/a --method atm-grid --planner {ws}/crafted/planner.pt"),
    ("pretrain", "--resume from a crafted training state", "pretrain --demos {ws}/demos --out {ws}/crafted_pretrain --method bc --resume"),
    ("train-planner", "--resume from a crafted training state", "train-planner --data {ws}/videos --out {ws}/crafted_planner --resume"),
    ("export-agent", "a crafted pickle as the policy", "export-agent --policy {ws}/crafted/policy.pt --out {ws}/new/a"),
    ("diagnose", "flow-gap: a crafted pickle as the policy", "diagnose flow-gap --policy {ws}/crafted/policy.pt --demos {ws}/demos"),
    ("run", "a crafted pickle as --planner", "run --root {ws}/new/r --preset tiny --planner {ws}/crafted/planner.pt"),
    ("eval", "a policy checkpoint without its config", "eval --policy {ws}/no_config_policy.pt --out {ws}/new/a"),
    ("online", "a planner checkpoint without its weights", "online --policy {ws}/policy/policy.pt --planner {ws}/no_weights_planner.pt --demos {ws}/demos --out {ws}/new/a"),
    # shipped and given planners
    ("run", "--planner: a planner folder of another task", "run --root {ws}/new/r --preset tiny --planner {ws}/poke_planner"),
    ("run", "--planner: a path that does not exist", "run --root {ws}/new/r --planner {ws}/new/p"),
    ("run", "--planner-steps with the shipped planner", "run --root {ws}/new/r --planner-steps 100"),
    ("ship-planner", "a folder that is no finished training", "ship-planner --train-dir {ws}/empty"),
    ("ship-planner", "a planner trained without event metrics", "ship-planner --train-dir {ws}/planner --commands x"),
]


class _Crafted:
    """A pickle that runs a command when loaded: what a malicious checkpoint would hold."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def episode(kind: str, seed: int, T: int = 12, N: int = 5, H: int = 32):
    from hinflow.data.hdf5 import EpisodeData, ViewData

    rng = np.random.default_rng(seed)
    views = {v: ViewData(video=rng.integers(0, 256, (T, H, H, 3), dtype=np.uint8),
                         points=rng.random((T, N, 2), dtype=np.float32), tracks=rng.random((T, 17, N, 2), dtype=np.float32),
                         vis=rng.random((T, 17, N)) > 0.3, past=rng.random((T, N, 2), dtype=np.float32),
                         past_vis=rng.random((T, N)) > 0.5) for v in ("third", "wrist")}
    return EpisodeData(task="maniskill/place-sphere", kind=kind, seed=seed, proprio=rng.random((T, 7), dtype=np.float32),
                       success=np.zeros(T, bool), views=views,
                       actions=rng.uniform(-1, 1, (T, 4)).astype(np.float32) if kind == "demos" else None,
                       point_groups=[["gripper", 3], ["sphere", 2]], body_names=["background", "sphere"])


def make_workspace(ws: Path) -> None:
    """Synthetic data, a tiny planner and policy, and the broken files the cases use."""
    import h5py
    import torch

    from hinflow.train.pretrain import PretrainConfig, pretrain
    from hinflow.data.hdf5 import write_episode
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.planner.folder import save_planner_folder
    from hinflow.planner.track_transformer import TrackTransformer
    from hinflow.runlog import load_data, save_checkpoint, write_config

    for kind, folder in (("demos", "demos"), ("videos", "videos"), ("demos", "nan_actions"), ("videos", "nan_tracks")):
        (ws / folder).mkdir()
        for i in range(2):
            write_episode(ws / folder / f"episode_{i:05d}.h5", episode(kind, i))
    with h5py.File(ws / "nan_actions" / "episode_00001.h5", "r+") as f:
        f["root/actions"][3, 0] = np.nan
    with h5py.File(ws / "nan_tracks" / "episode_00000.h5", "r+") as f:
        f["root/third/tracks"][2, 1, 0, 0] = np.inf
    (ws / "empty").mkdir()
    (ws / "truncated").mkdir()
    data = (ws / "demos" / "episode_00000.h5").read_bytes()
    (ws / "truncated" / "episode_00000.h5").write_bytes(data[: len(data) // 2])
    (ws / "foreign").mkdir()
    with h5py.File(ws / "foreign" / "data.h5", "w") as f:
        f["x"] = np.zeros(3)
    train_planner(TrainPlannerConfig(data=(ws / "videos",), out=ws / "planner", steps=2, batch_size=4, val_fraction=0.0,
                                     model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2),
                                     progress=False, threads=1, precision="fp32"))
    policy = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64, conv_channels=8)
    pretrain(PretrainConfig(demos=ws / "demos", out=ws / "policy", planner=ws / "planner" / "planner.pt", steps=2,
                            batch_size=4, policy=policy, progress=False, threads=1, precision="fp32"))
    ck = load_data(ws / "policy" / "policy.pt")
    name = next(iter(ck["state_dict"]))
    ck["state_dict"][name] = torch.full_like(ck["state_dict"][name], float("nan"))
    torch.save(ck, ws / "nan_policy.pt")  # as an older hinflow would have written it
    (ws / "crafted").mkdir()
    for name, kind in (("policy.pt", "policy"), ("planner.pt", "planner")):
        torch.save({"kind": kind, "config": _Crafted(ws / "PWNED")}, ws / "crafted" / name)
    for folder, state, cfg in (("crafted_pretrain", "pretrain-state", PretrainConfig(demos=ws / "demos", method="bc")),
                               ("crafted_planner", "planner-state", TrainPlannerConfig(data=(ws / "videos",))),
                               ("crafted_online", "online", None)):
        (ws / folder).mkdir()
        if cfg is not None:
            write_config(ws / folder, replace(cfg, out=ws / folder))
        torch.save({"kind": state, "step": _Crafted(ws / "PWNED")}, ws / folder / "checkpoint.pt")
    good = load_data(ws / "policy" / "policy.pt")  # ck's weights were made NaN above
    torch.save({k: v for k, v in good.items() if k != "config"}, ws / "no_config_policy.pt")
    planner_ck = load_data(ws / "planner" / "planner.pt")
    torch.save({k: v for k, v in planner_ck.items() if k != "state_dict"}, ws / "no_weights_planner.pt")
    save_planner_folder(TrackTransformer(PlannerConfig.small()), ["maniskill/poke-cube"], ws / "poke_planner", steps=1)
    blob = (ws / "policy" / "policy.pt").read_bytes()
    (ws / "truncated.pt").write_bytes(blob[: len(blob) // 3])
    write_config(ws / "pretrain_cut", PretrainConfig(demos=ws / "demos", out=ws / "pretrain_cut", method="bc"))  # stopped early
    (ws / "online_run").mkdir()
    save_checkpoint(ws / "online_run" / "checkpoint.pt", {"kind": "online", "state": {}})
    (ws / "eval_done").mkdir()
    (ws / "eval_done" / "episodes.csv").write_text("seed,success,steps\n0,1,40\n")
    root = ws / "root"
    for kind in ("videos", "demos"):
        (root / "data" / "place-sphere" / kind).mkdir(parents=True)
        for i in range(2):
            write_episode(root / "data" / "place-sphere" / kind / f"episode_{i:05d}.h5", episode(kind, i))
    pre = root / "runs" / "place-sphere" / "bc_seed0" / "pretrain"
    pre.mkdir(parents=True)
    (pre / "policy.pt").write_bytes(blob)
    (pre / "config.json").write_text(json.dumps({"steps": 5}))
    (ws / "bad_report" / "runs" / "place-sphere" / "bc_seed0").mkdir(parents=True)
    (ws / "bad_report" / "runs" / "place-sphere" / "bc_seed0" / "summary.json").write_text('{"task": "maniskill/pla')


def snapshot(ws: Path) -> dict:
    out = {}
    for p in sorted(ws.rglob("*")):
        rel = str(p.relative_to(ws))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def run_case(ws: Path, cache: Path, argv: str) -> dict:
    before = snapshot(ws)
    env = {**os.environ, "HINFLOW_CACHE": str(cache), "PYTHONWARNINGS": "ignore"}
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", *argv.format(ws=ws).split()], cwd=ws, capture_output=True,
                       text=True, env=env, timeout=600)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    checks = {"non_zero_exit": r.returncode != 0, "no_traceback": "Traceback" not in r.stderr,
              "one_line": len(lines) == 1 and lines[0].startswith("hinflow: error: "),
              "nothing_changed": snapshot(ws) == before}
    shown = lines[-1] if lines else ""
    return {"argv": argv, "exit": r.returncode, "stderr": shown.replace(str(ws), "WS"), "checks": checks,
            "passed": all(checks.values()), "s": round(time.perf_counter() - t, 2)}


def write_doc(rows: list[dict], passed: int) -> None:
    table = ["| command | input | what the user sees | passes |", "|---|---|---|---|"]
    for r in rows:
        seen = r["stderr"].replace("|", "\\|").replace("`", "'").replace("*", "\\*")
        table.append(f"| `{r['command']}` | {r['input']} | {seen} | {'yes' if r['passed'] else '**no**'} |")
    block = "\n".join([START, "", f"{passed} of {len(rows)} cases pass (`python scripts/bad_inputs.py`, "
                       "`benchmarks/results/bad_inputs.json`; `WS` is the workspace folder the script makes).", "",
                       *table, "", END])
    text = DOC.read_text()
    if START in text:
        text = text[: text.index(START)] + block + text[text.index(END) + len(END):]
    else:
        text = text.rstrip("\n") + "\n\n## Bad input, case by case\n\n" + block + "\n"
    DOC.write_text(text)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", default="", help="run only the cases whose command line contains this")
    args = p.parse_args()
    sys.path.insert(0, str(REPO / "benchmarks"))
    from _common import write

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ws, cache = Path(tmp) / "ws", Path(tmp) / "cache"
        ws.mkdir()
        make_workspace(ws)
        for command, what, argv in CASES:
            if args.only not in argv:
                continue
            row = {"command": command, "input": what, **run_case(ws, cache, argv)}
            print(("ok  " if row["passed"] else "FAIL") + f"  {command}: {what}: {row['stderr']}", flush=True)
            rows.append(row)
    passed = sum(r["passed"] for r in rows)
    if not args.only:
        write_doc(rows, passed)
        write("bad_inputs", {"cases": len(rows), "passed": passed, "rows": rows})
    print(f"{passed} of {len(rows)} cases pass")
    raise SystemExit(0 if passed == len(rows) else 1)


if __name__ == "__main__":
    main()
