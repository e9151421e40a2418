"""Collect the PlaceSphere runs into benchmarks/results/placesphere.json (no new training: reads run folders).

- every `hinflow run` / `hinflow sweep` run under runs/runs/place-sphere/ (any method and seed): success at the
  start and end of the online phase (its 10-episode evaluations, seeds 0..9; offline methods: their final
  evaluation for both) and the final 50-episode evaluation;
- the stand-alone runs of earlier sessions: offline baselines (runs/offline/...), and `hinflow online` /
  `hinflow online-vpt` runs (runs/online/...), with the command that made each;
- the CPU-default sweep with the 12,000-update planner and the displacement flow encoding
  (runs/s3sweep/runs/place-sphere/) and its stand-alone companion runs (runs/s3/...).
Every entry names its `setup`: which planner and flow encoding it used (BC uses neither). Entries of the committed
JSON whose run folders are not on this machine are kept as they were.
"""
from __future__ import annotations

import json
from pathlib import Path

from _common import RESULTS, write

RUNS = Path("runs")
OLD = "planner 4k updates, positions encoding"
NEW = "planner 12k updates, displacement encoding (CPU default)"
SWEEP_CMD = ("hinflow sweep --methods hinflow atm-seg --seeds 0 1 2 --root runs/s3sweep --workers 2 --threads-per-run 1 "
             "(runs/s3sweep/data and planner link to runs/data/place-sphere and runs/s3/planner_12k)")
ONLINE_CMD = ("hinflow online --policy runs/offline/place-sphere/hinflow_seed0/policy.pt --planner "
              "runs/planner/place-sphere/planner.pt --demos runs/data/place-sphere/demos --env-steps 10000 --utd 0.5 "
              "--threads 1 --seed 0")
STANDALONE_ONLINE = {  # folder -> (method label, extra flags)
    "hinflow_seed0": ("hinflow", ""),
    "hinflow_seed0_gripflip": ("hinflow + gripper exploration (flip p=0.03, hold 15)",
                               " --gripper-flip-prob 0.03 --gripper-hold 15"),
    "hinflow_seed0_lk": ("hinflow, relabelled by Lucas-Kanade (--tracker lk)", " --tracker lk"),
}


def main() -> None:
    runs = []
    for m in ("bc", "atm-grid", "atm-seg", "hinflow"):
        d = RUNS / "offline" / "place-sphere" / f"{m}_seed0"
        if (d / "eval" / "summary.json").exists():
            runs.append(_eval_entry(d / "eval" / "summary.json", m if m != "hinflow" else "hinflow (pretrained, before online)",
                                    0, f"python benchmarks/offline_baselines.py --methods {m}"))
    for m, n_eval, steps in (("hinflow", 30, 3000), ("bc", 20, 3000), ("bc", 20, 8000)):  # 10x the demos
        d = RUNS / "offline" / "place-sphere" / (f"{m}_50demos" + ("_8k" if steps != 3000 else ""))
        if (d / "eval" / "summary.json").exists():
            planner = " --planner runs/planner/place-sphere/planner.pt" if m == "hinflow" else ""
            runs.append(_eval_entry(
                d / "eval" / "summary.json", f"{m} pretrained on 50 demos, {steps} updates (offline)", 0,
                "hinflow collect --episodes 50 --kind demos --out runs/data/place-sphere/demos50 && "
                f"hinflow pretrain --demos runs/data/place-sphere/demos50 --method {m} --steps {steps} "
                f"--out {d} && hinflow eval --policy {d}/policy.pt{planner} --episodes {n_eval} --out {d}/eval"))
    for folder, (label, flags) in STANDALONE_ONLINE.items():
        f = RUNS / "online" / "place-sphere" / folder / "summary.json"
        if f.exists():
            s = json.loads(f.read_text())
            runs.append({"method": label, "seed": 0, "success_start": s["success_start"], "success_end": s["success_end"],
                         "eval_episodes": 10, "env_steps": s["env_steps"], "updates": s["updates"],
                         "wall_s": sum(s["timing"].values()), "timing": s["timing"], "history": s["history"],
                         "command": ONLINE_CMD.replace("--seed 0", f"--seed 0{flags}") +
                                    f" --out runs/online/place-sphere/{folder}"})
    vpt = RUNS / "online" / "place-sphere" / "online-vpt_seed0" / "summary.json"
    if vpt.exists():
        s = json.loads(vpt.read_text())
        runs.append({"method": "online-vpt", "seed": 0, "success_start": s["success_start"], "success_end": s["success_end"],
                     "eval_episodes": 10, "env_steps": s["env_steps"], "wall_s": sum(s["timing"].values()),
                     "timing": s["timing"], "history": s["history"], "idm_loss": s["idm_loss"],
                     "command": "hinflow online-vpt --demos runs/data/place-sphere/demos --videos runs/data/place-sphere/videos "
                                "--out runs/online/place-sphere/online-vpt_seed0 --idm-steps 3000 --policy-steps 3000 "
                                "--idm-finetune-steps 500 --policy-finetune-steps 1000 --threads 1 --seed 0"})
    for f in sorted((RUNS / "runs" / "place-sphere").glob("*/summary.json")):
        runs.append(_run_folder(f, "(via hinflow sweep --methods hinflow atm-seg bc --seeds 0 1 2 --root runs; seed 1 "
                                   "of hinflow by hinflow run --threads 1)"))
    for r in runs:
        r["setup"] = "no flows" if r["method"].startswith("bc") else OLD
    new = [_run_folder(f, f"(via {SWEEP_CMD})") for f in sorted((RUNS / "s3sweep" / "runs" / "place-sphere").glob("*/summary.json"))
           if not f.parent.name.startswith("bc_")]  # bc_* there are copies of runs/runs/place-sphere/bc_*, for the report
    f = RUNS / "s3" / "online_pos_p12k_seed0" / "summary.json"
    if f.exists():
        s = json.loads(f.read_text())
        new.append({"method": "hinflow, positions encoding", "seed": 0, "success_start": s["success_start"],
                    "success_end": s["success_end"], "eval_episodes": 10, "env_steps": s["env_steps"],
                    "wall_s": sum(s["timing"].values()), "history": s["history"],
                    "command": "hinflow online --policy runs/offline/place-sphere/hinflow_seed0/policy.pt --planner "
                               "runs/s3/planner_12k/planner.pt --demos runs/data/place-sphere/demos --out "
                               "runs/s3/online_pos_p12k_seed0 --threads 1"})
    for seed in range(3):  # the sweep's pretrained HinFlow policies on the final evaluation's 50 seeds
        f = RUNS / "s3" / f"eval_pretrained_hinflow_seed{seed}" / "summary.json"
        if f.exists():
            pol = f"runs/s3sweep/runs/place-sphere/hinflow_seed{seed}/pretrain/policy.pt"
            new.append(_eval_entry(f, "hinflow pretrained (before online)", seed,
                                   f"hinflow eval --policy {pol} --planner runs/s3/planner_12k/planner.pt "
                                   f"--episodes 50 --out runs/s3/eval_pretrained_hinflow_seed{seed}"))
    f = RUNS / "s3" / "atm-grid_p12k" / "eval" / "summary.json"
    if f.exists():
        new.append(_eval_entry(f, "atm-grid", 0,
                               "hinflow pretrain --method atm-grid --planner runs/s3/planner_12k/planner.pt --demos "
                               "runs/data/place-sphere/demos --out runs/s3/atm-grid_p12k --threads 1 && hinflow eval "
                               "--policy runs/s3/atm-grid_p12k/policy.pt --planner runs/s3/planner_12k/planner.pt "
                               "--episodes 50 --out runs/s3/atm-grid_p12k/eval"))
    # 20-episode evaluations (seeds 0..19) of pretrained HinFlow policies: encoding x planner (README table)
    for folder, policy, planner, label in (
            ("ev_disp", "runs/s3/pre_disp", "runs/planner/place-sphere", "displacement, planner 4k"),
            ("ev_disp_noise4", "runs/s3/pre_disp_noise4", "runs/planner/place-sphere", "displacement + 4 px flow noise, planner 4k"),
            ("ev_pos_p12k", "runs/offline/place-sphere/hinflow_seed0", "runs/s3/planner_12k", "positions, planner 12k"),
            ("ev_disp_p12k", "runs/s3/pre_disp", "runs/s3/planner_12k", "displacement, planner 12k"),
            ("ev_disp_noise4_p12k", "runs/s3/pre_disp_noise4", "runs/s3/planner_12k", "displacement + 4 px flow noise, planner 12k")):
        f = RUNS / "s3" / folder / "summary.json"
        if f.exists():
            e = _eval_entry(f, f"hinflow pretrained ({label})", 0,
                            f"hinflow eval --policy {policy}/policy.pt --planner {planner}/planner.pt --episodes 20 "
                            f"--out runs/s3/{folder}")
            e["setup"] = label
            new.append(e)
    new += _extended_runs()
    f = RUNS / "s5" / "fresh" / "runs" / "place-sphere" / "hinflow_seed0" / "summary.json"
    if f.exists():  # session 5: the CPU default from nothing (videos and planner collected and trained afresh)
        e = _run_folder(f, "--root runs/s5/fresh (from nothing, git 3cada6e, alone on the machine until CI started "
                           "during its final evaluation)")
        e["method"] = "hinflow, hinflow run from nothing"
        new.append(e)
    new += _session6_variants()
    new += _session7_default()
    new += _session8()
    new += _session9()
    new += _session10()
    for r in new:
        if "setup" not in r:
            r["setup"] = "planner 12k updates, positions encoding" if "positions" in r["method"] else NEW
    write("placesphere", {"task": "maniskill/place-sphere-v1", "runs": keep_missing(runs + new)})


def keep_missing(found: list[dict]) -> list[dict]:
    """Run folders are not committed and do not survive a new machine: an entry of the committed JSON whose
    folder is gone is kept as it was (in its place), so re-collecting here never drops earlier sessions' runs.
    Entries are matched by (method, seed, command): after changing how an entry's command is written, drop its
    old entry by hand, or it is kept beside the new one."""
    prev = RESULTS / "placesphere.json"
    old = json.loads(prev.read_text())["runs"] if prev.exists() else []

    def key(r):
        return r["method"], r["seed"], r["command"]

    fresh = {key(r): r for r in found}
    merged = [fresh.pop(key(r), r) for r in old]
    return merged + [r for r in found if key(r) in fresh]


EXT_CMD = ("cp -r runs/s3sweep/runs/place-sphere/hinflow_seed{s}/online runs/s5/ext/seed{s}/online && hinflow online "
           "--policy runs/s3sweep/runs/place-sphere/hinflow_seed{s}/pretrain/policy.pt --planner "
           "runs/s3sweep/planner/place-sphere/planner.pt --demos runs/data/place-sphere/demos --out "
           "runs/s5/ext/seed{s}/online --resume --env-steps {steps} --utd 1 --eval-every 5000 --seed {s} --threads 1 "
           "&& python -c 'from hinflow.algos.hinflow import export_policy as e; e(\"runs/s5/ext/seed{s}/online/checkpoint.pt\", "
           "\"runs/s5/ext/seed{s}/policy_{steps}.pt\")' && cp "
           "runs/s5/ext/seed{s}/online/summary.json runs/s5/ext/seed{s}/history_{steps}.json && hinflow eval --policy "
           "runs/s5/ext/seed{s}/policy_{steps}.pt --planner runs/s3/planner_12k/planner.pt "
           "--episodes 50 --out runs/s5/ext/seed{s}/eval{steps}")


def _ext_cmd(seed: int, steps: int) -> str:
    cmd = EXT_CMD.format(s=seed, steps=steps)
    if steps > 20000:  # later extensions resumed the same folder, continuing from the previous one's checkpoint
        cmd = "(continuing runs/s5/ext/seed{s}/online after the 20000-step extension) ".format(s=seed) + cmd.split(" && ", 1)[1]
    return cmd


def _extended_runs() -> list[dict]:
    """Session 5: the sweep's three HinFlow online runs resumed from their 10k-step checkpoints and continued at
    utd 1; each extension's final policy evaluated on the 50 evaluation seeds (eval<steps>/)."""
    out = []
    for seed in range(3):
        d = RUNS / "s5" / "ext" / f"seed{seed}"
        for ev in sorted(d.glob("eval*/summary.json"), key=lambda f: int(f.parent.name[4:])):
            steps = int(ev.parent.name[4:])
            hist = json.loads((d / f"history_{steps}.json").read_text())["history"]  # online/summary.json then
            final = json.loads(ev.read_text())
            out.append({"method": f"hinflow, online continued to {steps} env steps (utd 0.5 to 10k, then 1)",
                        "seed": seed, "success_start": hist[0]["success_rate"], "success_end": hist[-1]["success_rate"],
                        "eval_episodes": 10, "final_eval": final["success_rate"], "final_eval_episodes": final["episodes"],
                        "env_steps": hist[-1]["env_steps"], "updates": hist[-1]["updates"], "history": hist,
                        "wall_s": None, "command": _ext_cmd(seed, steps)})
    return out


# folder under runs/s6 -> (method label's suffix, flags added to the CPU-default online phase, env steps,
# the 10k folder it was copied from and resumed, or None)
S6_VARIANTS = {
    "ema_lr5e-4": ("--lr 5e-4 --ema-decay 0.999", "--lr 5e-4 --ema-decay 0.999", 10000, None),
    "ema_lr2e-4": ("--lr 2e-4 --ema-decay 0.999", "--lr 2e-4 --ema-decay 0.999", 10000, None),
    "ema_lr5e-4_seed4000": ("--lr 5e-4 --ema-decay 0.999 --seed-steps 4000 --utd 0.84",
                            "--lr 5e-4 --ema-decay 0.999 --seed-steps 4000 --utd 0.84", 10000, None),
    "ema_lr2e-4_20k": ("--lr 2e-4 --ema-decay 0.999, continued to 20000 env steps",
                       "--lr 2e-4 --ema-decay 0.999 --resume", 20000, "ema_lr2e-4"),  # runs/s6/extend20k.sh
}
S6_CMD = ("hinflow online --policy runs/s3sweep/runs/place-sphere/hinflow_seed{s}/pretrain/policy.pt --planner "
          "runs/s3/planner_12k/planner.pt --demos runs/data/place-sphere/demos --out runs/s6/{v}/seed{s} --env-steps {steps} "
          "--utd 0.5 --eval-every 5000 --eval-episodes 10 --seed {s} --threads 1 {flags} && hinflow eval --policy "
          "runs/s6/{v}/seed{s}/policy.pt --planner runs/s3/planner_12k/planner.pt --episodes 50 --out runs/s6/{v}/seed{s}/eval50")


def _s6_cmd(v: str, seed: int) -> str:
    _, flags, steps, copied_from = S6_VARIANTS[v]
    cmd = S6_CMD.format(s=seed, v=v, flags=flags, steps=steps)
    if copied_from is None:
        return cmd
    return (f"cp -r runs/s6/{copied_from}/seed{seed} runs/s6/{v}/seed{seed} && rm -rf runs/s6/{v}/seed{seed}/eval50 && "
            + cmd)


def _session6_variants() -> list[dict]:
    """Session 6: the CPU-default online phase (10k env steps) from the sweep's pretrained policies, with a weight
    EMA and other learning rates / seed steps; three or six runs at a time on the 2 cores (runs/s6/ema.sh, variant.sh)."""
    out = []
    for v, (label, *_) in S6_VARIANTS.items():
        for seed in range(3):
            d = RUNS / "s6" / v / f"seed{seed}"
            if not (d / "eval50" / "summary.json").exists():
                continue
            on = json.loads((d / "summary.json").read_text())
            final = json.loads((d / "eval50" / "summary.json").read_text())
            hist = on["history"]
            out.append({"method": f"hinflow, online {label}", "seed": seed, "success_start": hist[0]["success_rate"],
                        "success_end": hist[-1]["success_rate"], "eval_episodes": 10, "final_eval": final["success_rate"],
                        "final_eval_episodes": final["episodes"], "env_steps": on["env_steps"], "updates": on["updates"],
                        "history": hist, "wall_s": None, "timing": on["timing"],
                        "command": _s6_cmd(v, seed)})
    return out


def _session7_default() -> list[dict]:
    """Session 7: `hinflow run` with the new CPU default (20k online steps, EMA 0.999, one env worker): seed 0 from
    nothing, alone on the machine (runs/s7/fresh.sh); seeds 1 and 2 two at a time with the task's videos, demos
    and 12k planner linked in (runs/s7/shared.sh)."""
    out = []
    f = RUNS / "s7" / "fresh" / "runs" / "place-sphere" / "hinflow_seed0" / "summary.json"
    if f.exists():
        e = _run_folder(f, "--root runs/s7/fresh (from nothing, git 8c40aeb, alone on the machine)")
        e["method"] = "hinflow, CPU default (session 7), hinflow run from nothing"
        out.append(e)
    for seed in (1, 2):
        f = RUNS / "s7" / "shared" / "runs" / "place-sphere" / f"hinflow_seed{seed}" / "summary.json"
        if f.exists():
            e = _run_folder(f, "--root runs/s7/shared --threads 1 --eval-workers 1 (videos, demos and 12k planner "
                               "linked in; two seeds at a time, git 8c40aeb)")
            e["method"] = "hinflow, CPU default (session 7)"
            out.append(e)
    return out


INPROC_CMD = ("hinflow online --policy runs/s7/shared/runs/place-sphere/hinflow_seed{s}/pretrain/policy.pt --planner "
              "runs/s3/planner_12k/planner.pt --demos runs/data/place-sphere/demos --out runs/s8/inproc/seed{s} "
              "--env-steps 20000 --utd 0.5 --lr 2e-4 --ema-decay 0.999 --eval-every 5000 --eval-episodes 10 --seed {s} "
              "--threads 1 --env-workers 0 && hinflow eval --policy runs/s8/inproc/seed{s}/policy.pt --planner "
              "runs/s3/planner_12k/planner.pt --episodes 50 --out runs/s8/inproc/seed{s}/eval50 (runs/s8/inproc.sh, "
              "git 40dd1ba, two seeds at a time)")


def _session8() -> list[dict]:
    """Session 8: (a) the session-7 default's online phase acted in-process, on the same per-episode noise streams
    as the env-worker runs (runs/s8/inproc.sh); (b) `hinflow run` with 16 query-point sets per demo and rollout
    step (runs/s8/sets16.sh and runs/s8/sets16_default.sh)."""
    out = []
    for seed in (1, 2):
        d = RUNS / "s8" / "inproc" / f"seed{seed}"
        if (d / "eval50" / "summary.json").exists():
            out.append(_online_dir_entry(d, "hinflow, session-7 default's online phase in-process (--env-workers 0)",
                                         seed, INPROC_CMD.format(s=seed)))
    for f in sorted((RUNS / "s8" / "sets16" / "runs" / "place-sphere").glob("*/summary.json")):
        s = json.loads(f.read_text())
        workers = s["budget"].get("env_workers", 1)
        e = _run_folder(f, f"--root runs/s8/sets16 --threads 1 --eval-workers 1 --env-workers {workers} (runs/s8/sets16*.sh: "
                           "videos and 12k planner linked in, demos collected beforehand with `hinflow collect --point-sets "
                           "16`; today's code also wants --point-sets 16 here; two runs at a time)")
        e["method"] = f"{s['method']}, 16 query-point sets per step" + (", in-process" if workers == 0 else "")
        online = f.parent / "online" / "summary.json"
        if online.exists():  # where the online phase's time went (relabelling 16 sets)
            e["online_timing_s"] = json.loads(online.read_text())["timing"]
        out.append(e)
    return out


S9_CMD = "{script} (git {git}: {cmd}; {how})"
# folder prefix under runs/s9 -> (script, git of its worktree, the option it varies, OnlineConfig field, other options)
S9_VARIANTS = {"demofrac": ("runs/s9/demofrac.sh {s} {v}", "21777a8", "--demo-fraction", "demo_fraction", ""),
               "gripper": ("runs/s9/gripper.sh {s} {v}", "d86b03c", "--gripper-flip-prob", "gripper_flip_prob",
                           " --gripper-hold 10")}
S9_WORKER = ("runs/s9/gripper_worker.sh {s} {v}", "ba6e918")  # folders *_worker: the same with one env worker, alone


def _session9() -> list[dict]:
    """Session 9: the CPU default's online phase (20k steps, EMA 0.999, lr 2e-4, utd 0.5), in-process, from the
    session-7 pretrained policies, with one option changed: a fixed share of every batch from the demos
    (runs/s9/demofrac.sh SEED FRACTION) or gripper exploration (runs/s9/gripper.sh SEED FLIP_PROB; with the env
    worker: runs/s9/gripper_worker.sh)."""
    import torch

    out = []
    for prefix, (script, git, option, field, extra) in S9_VARIANTS.items():
        for d in sorted((RUNS / "s9").glob(f"{prefix}*/seed*")):
            if not (d / "eval50" / "summary.json").exists():
                continue
            worker = d.parent.name.endswith("_worker")
            cfg = torch.load(d / "checkpoint.pt", weights_only=False, map_location="cpu")["config"]
            seed, value = cfg["seed"], cfg[field]
            cmd = (f"hinflow online --policy {cfg['policy']} --planner {cfg['planner']} --demos {cfg['demos']} "
                   f"--out {d.relative_to(RUNS.parent)} --env-steps 20000 --utd 0.5 --lr 2e-4 --ema-decay 0.999 "
                   f"{option} {value}{extra} --eval-every 5000 --eval-episodes 10 --seed {seed} --threads 1 "
                   f"--env-workers {cfg['env_workers']} "
                   f"&& hinflow eval --policy .../policy.pt --planner {cfg['planner']} --episodes 50 --out .../eval50"
                   + (" --workers 2" if worker else ""))
            where = "one env worker, alone" if worker else "in-process"
            out.append(_online_dir_entry(
                d, f"hinflow, CPU default's online phase with {option} {value}, {where}", seed,
                S9_CMD.format(script=(S9_WORKER[0] if worker else script).format(s=seed, v=value),
                              git=S9_WORKER[1] if worker else git, cmd=cmd,
                              how="alone on the machine" if worker else "three seeds at a time, 1 thread each")))
    return out


def _session10() -> list[dict]:
    """Session 10, on a new machine (earlier sessions' run folders gone): the CPU default from nothing, seed 2,
    alone but for light diagnostics (runs/s10/run_seed2.sh)."""
    f = RUNS / "s10" / "runs" / "runs" / "place-sphere" / "hinflow_seed2" / "summary.json"
    if not f.exists():
        return []
    e = _run_folder(f, "--root /tmp/s10/runs (copied to runs/s10/runs; from nothing on a new machine, git 100ef2d; not alone: a tiny "
                       "`hinflow run --preset tiny` during collection and benchmarks/release_probe.py (1 thread) during "
                       "the online phase ran beside it)")
    e["method"] = "hinflow, CPU default, hinflow run from nothing (session 10)"
    return [e]


def _online_dir_entry(d: Path, method: str, seed: int, command: str) -> dict:
    """A `hinflow online` output folder with a 50-episode `hinflow eval` of its policy in d/eval50."""
    s = json.loads((d / "summary.json").read_text())
    final = json.loads((d / "eval50" / "summary.json").read_text())
    return {"method": method, "seed": seed, "success_start": s["success_start"], "success_end": s["success_end"],
            "eval_episodes": 10, "final_eval": final["success_rate"], "final_eval_episodes": final["episodes"],
            "env_steps": s["env_steps"], "updates": s["updates"], "history": s["history"],
            "wall_s": sum(s["timing"].values()), "timing": s["timing"], "command": command}


def _eval_entry(f: Path, method: str, seed: int, command: str) -> dict:
    """An offline policy's `hinflow eval` summary: its one success rate is both start and end."""
    ev = json.loads(f.read_text())
    return {"method": method, "seed": seed, "success_start": ev["success_rate"], "success_end": ev["success_rate"],
            "eval_episodes": ev["episodes"], "wall_s": None, "command": command}


def _run_folder(f: Path, how: str) -> dict:
    s = json.loads(f.read_text())
    on = s.get("online")
    return {"method": s["method"], "seed": s["seed"],
            "success_start": on["success_start"] if on else s["eval"]["success_rate"],
            "success_end": on["success_end"] if on else s["eval"]["success_rate"],
            "eval_episodes": 10 if on else s["eval"]["episodes"], "final_eval": s["eval"]["success_rate"],
            "final_eval_episodes": s["eval"]["episodes"], "wall_s": s["wall_s"], "stage_s": s["stage_s"],
            "history": on["history"] if on else None,
            "command": f"hinflow run --task maniskill/place-sphere-v1 --method {s['method']} --seed {s['seed']} {how}"}


if __name__ == "__main__":
    main()
