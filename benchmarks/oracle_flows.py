"""How good must the flows be for the online phase to lift the policy? HinFlow on oracle flows (the scripted expert
run ahead from each state, hinflow.planner.oracle) bent by the paper's flow noise, on Place Sphere (the paper's
variant), 5 demos, the CPU default budget otherwise.

Each (noise, seed) cell is one `hinflow run --planner oracle --flow-noise N` plus an evaluation of its pretrained
policy on the same 50 evaluation seeds with the same flows, so the online phase's effect is a paired comparison.
Cells are written to benchmarks/results/oracle_flows/ as they finish and skipped when present, so a study spread
over several sittings picks up where it stopped. Pretraining uses neither the planner nor the noise: a seed's
pretrained policy is made once and copied into its other cells.

`pretrained` evaluates a seed's pretrained policy alone at each noise level (minutes, not an online phase), to
see where the start leaves the online phase room. `--demos 1` runs cells on one demo (their own root and names).
`run --jobs N` runs N cells at once, each in its own process: a seed's later cells wait for its first cell's
pretraining and copy it. On a 2-core CPU three cells side by side gave about twice the env steps of one.

Usage:
  python benchmarks/oracle_flows.py cost [--seeds 0 1 2]                 # oracle cost per planning step vs an env step
  python benchmarks/oracle_flows.py run --noise 0 8 16 24 --seeds 0 1 2 [--root runs/oracle] [--demos 5] [--jobs 3]
  python benchmarks/oracle_flows.py pretrained --noise 8 16 24 --seeds 0 [--root runs/oracle] [--demos 5]
  python benchmarks/oracle_flows.py summary                              # -> oracle_flows.json, docs/images/oracle_flows.png
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from _common import REPO, RESULTS, git_rev, save_json, stamp, write

TASK = "maniskill/place-sphere"
CELLS = RESULTS / "oracle_flows"
PLANNER_EVAL = RESULTS / "place-sphere_cpu_default_seed0" / "planner_eval.json"  # the learned planner, same task
# the same recipe (5 demos, seed 0, CPU default) on the learned planner's flows, its own pretrained policy
LEARNED_RUN = (RESULTS / "online_gain.json", "maniskill/place-sphere (PlaceSphere-v2) CPU default, hinflow run seed 0")
FIGURE = REPO / "docs" / "images" / "oracle_flows.png"
EVAL_EPISODES = 50
DEMOS = 5  # the study's demo count; cells on another count are named and rooted apart


GIT_AT_START = git_rev()  # a cell records the code it ran, not the checkout's state when it ended


def _cell_file(name: str) -> Path:
    return CELLS / f"{name}.json"


def _save_cell(name: str, payload: dict) -> Path:
    return save_json(_cell_file(name), {**stamp(GIT_AT_START), **payload})


def cost(seeds: list[int]) -> None:
    """Seconds per env step and per oracle plan on the states of expert episodes (all from the same states), the
    plan with the camera-free scene's SAPIEN-arithmetic arm (the default) and with ManiSkill's own controller."""
    from hinflow.envs import make_env
    from hinflow.experts import make_expert
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.tasks import get_task
    from hinflow.tracking.label import default_samplers

    env = make_env(TASK, image_size=128)
    oracles = {"sapien_arm": OraclePlanner(env), "stock_arm": OraclePlanner(env, sapien_arm=False)}
    samplers = default_samplers(get_task(TASK), env.body_names, 128)
    env_s, steps = 0.0, 0
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        expert, rng = make_expert(TASK, env, np.random.default_rng(seed)), np.random.default_rng(seed)
        while not expert.done and steps < 10_000:
            pts = np.stack([samplers[v].sample(obs["seg"][v], rng) for v in ("third", "wrist")]) / 128
            for oracle in oracles.values():
                oracle.predict_from_obs(obs, pts)
            t = time.perf_counter()
            obs, *_ = env.step(expert.act())
            env_s += time.perf_counter() - t
            steps += 1
    plan_s = {k: o.stats["seconds"] / o.stats["plans"] for k, o in oracles.items()}
    _save_cell("cost", {"task": TASK, "seeds": seeds, "plans": oracles["sapien_arm"].stats["plans"],
                        "s_per_env_step": env_s / steps, "s_per_plan": plan_s["sapien_arm"],
                        "plan_over_env_step": plan_s["sapien_arm"] / (env_s / steps),
                        "s_per_plan_stock_arm": plan_s["stock_arm"],
                        "stock_arm_plan_over_env_step": plan_s["stock_arm"] / (env_s / steps),
                        "note": "env step: ManiSkillEnv.step at 128 px (physics, two cameras rendered, observation); "
                                "plan: the state copied, the expert run 16 steps in the camera-free scene, the "
                                "query points carried; sapien_arm: that scene's arm controller with its pose "
                                "arithmetic done by SAPIEN (hinflow.envs.maniskill_fast_arm, the default), "
                                "stock_arm: ManiSkill's own; all on the states of the expert's own episodes"})
    print(json.dumps(json.loads((CELLS / "cost.json").read_text()), indent=2))


def _cell_name(noise: float, seed: int, demos: int) -> str:
    return ("" if demos == DEMOS else f"demos{demos}_") + f"noise{noise:g}_seed{seed}"


def _root(root: Path, demos: int) -> Path:
    return root if demos == DEMOS else root.with_name(f"{root.name}-demos{demos}")  # a root holds one demo count


def _config(noise: float, seed: int, root: Path, demos: int):
    from hinflow.pipeline.run import RunConfig

    return RunConfig(task=TASK, method="hinflow", planner="oracle", seed=seed, root=_root(root, demos),
                     flow_noise=noise, demos=demos, tag=f"flow_noise={noise:g}" if noise else "")


def pretrained_cell(noise: float, seed: int, root: Path, demos: int) -> None:
    """The seed's pretrained policy (made by its noise-0 cell) on oracle flows with this noise, 50 seeds."""
    from hinflow.diagnose.paired import outcomes
    from hinflow.eval.rollouts import evaluate
    from hinflow.pipeline.run import run_dir

    name = "pretrained_" + _cell_name(noise, seed, demos)
    if _cell_file(name).exists():
        print(f"[oracle_flows] {name}: done before, skipped")
        return
    policy = run_dir(_config(0.0, seed, root, demos)) / "pretrain" / "policy.pt"
    if not policy.exists():
        raise SystemExit(f"{policy} not found: run the seed's noise-0 cell first")
    out = run_dir(_config(noise, seed, root, demos)).with_name(f"pretrained_eval_seed{seed}_noise{noise:g}")
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    res = evaluate(policy, "oracle", EVAL_EPISODES, 0, out, videos=0, workers=2, flow_noise=noise)
    _save_cell(name, {"task": TASK, "demos": demos, "flow_noise_px": noise, "seed": seed, "policy": str(policy),
                      "success_pretrained": res["success_rate"], "outcomes_pretrained": outcomes(out),
                      "oracle": res.get("oracle"), "wall_s": time.perf_counter() - t})
    print(f"[oracle_flows] {name}: {res['success_rate']}")


def _finished_pretraining(seed: int, root: Path, demos: int) -> list[Path]:
    """The seed's pretrain folders, any noise, whose policy is saved and whose training state is gone."""
    from hinflow.pipeline.run import run_dir
    from hinflow.resume import STATE_FILE

    plain = run_dir(_config(0.0, seed, root, demos))  # a noisy cell's folder is this one's name plus its tag
    dirs = [plain, *plain.parent.glob(f"{plain.name}__*")]
    return sorted(d / "pretrain" for d in dirs
                  if (d / "pretrain" / "policy.pt").exists() and not (d / "pretrain" / STATE_FILE).exists())


def run_side_by_side(cells: list[tuple[float, int]], jobs: int, command, pretrained, log_dir: Path,
                     poll_s: float = 10.0) -> list[tuple[float, int]]:
    """Run (noise, seed) cells as subprocesses, `jobs` at a time, and return the ones that failed.

    A seed's first cell pretrains; the seed's other cells start only once `pretrained(seed)` says that pretraining
    is finished, and copy it (run_cell), so a seed is pretrained once however many of its cells run at once.
    """
    import subprocess

    log_dir.mkdir(parents=True, exist_ok=True)
    waiting, running, failed = list(cells), {}, []
    while waiting or running:
        for cell, (proc, log) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                del running[cell]
                if proc.returncode:
                    failed.append(cell)
                print(f"[oracle_flows] noise {cell[0]:g} seed {cell[1]}: "
                      f"{'failed, exit ' + str(proc.returncode) if proc.returncode else 'done'} ({log.name})")
        for cell in list(waiting):
            if len(running) >= jobs:
                break
            if any(s == cell[1] for _, s in running) and not pretrained(cell[1]):
                continue  # its seed is being pretrained by a running cell
            waiting.remove(cell)
            log = open(log_dir / f"noise{cell[0]:g}_seed{cell[1]}.log", "w")
            running[cell] = (subprocess.Popen(command(cell), stdout=log, stderr=subprocess.STDOUT), log)
            print(f"[oracle_flows] noise {cell[0]:g} seed {cell[1]}: started ({log.name})")
        if waiting or running:
            time.sleep(poll_s)
    return failed


def run_cell(noise: float, seed: int, root: Path, demos: int = 5) -> None:
    from hinflow.diagnose.paired import compare, outcomes
    from hinflow.eval.rollouts import evaluate
    from hinflow.pipeline.run import run, run_dir

    name = _cell_name(noise, seed, demos)
    if _cell_file(name).exists():
        print(f"[oracle_flows] {name}: done before, skipped")
        return
    cfg = _config(noise, seed, root, demos)
    out = run_dir(cfg)
    if not (out / "pretrain" / "policy.pt").exists():  # a finished pretraining of this seed, from another cell
        done = _finished_pretraining(seed, root, demos)
        if done:
            out.mkdir(parents=True, exist_ok=True)
            shutil.copytree(done[0], out / "pretrain")
    t = time.perf_counter()
    summary = run(cfg)
    before = out / "eval_pretrained"
    if not (before / "episodes.csv").exists():
        shutil.rmtree(before, ignore_errors=True)
        evaluate(out / "pretrain" / "policy.pt", "oracle", EVAL_EPISODES, 0, before, videos=0, workers=2,
                 flow_noise=noise)
    pair = compare(outcomes(before), outcomes(out / "eval"))
    _save_cell(name, {
        "task": TASK, "demos": demos, "flow_noise_px": noise, "seed": seed, "run": str(out), "paired": pair,
        "success_pretrained": pair["success_before"], "success_online": pair["success_after"],
        "online_history": summary["online"]["history"], "oracle_in_final_eval": summary["eval"].get("oracle"),
        "mean_steps_online": summary["eval"]["mean_steps"],  # noise shows in how long successes take
        "run_stage_s": summary["stage_s"], "wall_s": time.perf_counter() - t, "budget": summary["budget"],
        "outcomes_pretrained": outcomes(before), "outcomes_online": outcomes(out / "eval"),
        "config": json.loads(json.dumps(asdict(cfg), default=str))})
    print(f"[oracle_flows] {name}: {pair}")


def _ceiling(pooled: dict) -> dict:
    """The online phase's bar on right flows: +20 points pooled with p < 0.01, and 2x a start below 40 %."""
    before, after = pooled["success_before"], pooled["success_after"]
    return {"gain_points": 100 * (after - before), "sign_test_p": pooled["sign_test_p"],
            "meets_gain": 100 * (after - before) >= 20 and pooled["sign_test_p"] < 0.01,
            "meets_doubling": after >= 2 * before if before < 0.4 else None,
            "room_points": 100 * (1 - before)}  # what an online phase could add at most


def summary() -> None:
    from hinflow.diagnose.paired import compare

    load = lambda pattern: [json.loads(p.read_text()) for p in sorted(CELLS.glob(pattern))]  # noqa: E731
    cells = [c for c in load("*noise*_seed*.json") if "success_online" in c]  # online runs (any demo count)
    alone = load("pretrained_*noise*_seed*.json")  # pretrained policies evaluated alone
    if not cells:
        raise SystemExit(f"no cells in {CELLS}: run `python benchmarks/oracle_flows.py run` first")
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        groups.setdefault((c.get("demos", DEMOS), c["flow_noise_px"]), []).append(c)
    online_rows = []
    for (demos, noise), cs in sorted(groups.items()):
        cs = sorted(cs, key=lambda c: c["seed"])
        before = {(c["seed"], int(s)): v for c in cs for s, v in c["outcomes_pretrained"].items()}
        after = {(c["seed"], int(s)): v for c in cs for s, v in c["outcomes_online"].items()}
        pooled = compare(before, after)
        pre, onl = np.array([c["success_pretrained"] for c in cs]), np.array([c["success_online"] for c in cs])
        online_rows.append({"demos": demos, "flow_noise_px": noise, "seeds": [c["seed"] for c in cs],
                            "success_pretrained": pre.tolist(), "success_online": onl.tolist(),
                            "pretrained_mean": float(pre.mean()), "pretrained_std": float(pre.std()),
                            "online_mean": float(onl.mean()), "online_std": float(onl.std()), "pooled": pooled,
                            "per_seed_p": [c["paired"]["sign_test_p"] for c in cs],
                            "wall_s": [round(c["wall_s"]) for c in cs], "git": [c["git"] for c in cs],
                            "cpu": [c["machine"]["cpu"] for c in cs],
                            **({"ceiling": _ceiling(pooled)} if noise == 0 else {})})
    # the pretrained start at every noise level: from the online cells' own pretrained evaluation and alone
    starts: dict[tuple, dict[int, float]] = {}
    for c in cells + alone:
        starts.setdefault((c.get("demos", DEMOS), c["flow_noise_px"]), {})[c["seed"]] = c["success_pretrained"]
    start_rows = [{"demos": d, "flow_noise_px": n, "seeds": sorted(v), "success_pretrained": [v[k] for k in sorted(v)],
                   "mean": float(np.mean(list(v.values())))} for (d, n), v in sorted(starts.items())]
    planner = json.loads(PLANNER_EVAL.read_text())["eval"]["planner"]
    # A noise of sigma px per axis displaces a track's last step by sigma * sqrt(pi / 2) on average (Rayleigh
    # mean): the learned planner's mean error at 16 steps, read as such a noise, is where it sits on this axis.
    planner_as_noise = planner["px_err_at_16"] / math.sqrt(math.pi / 2)
    learned = json.loads(LEARNED_RUN[0].read_text())["entries"][LEARNED_RUN[1]]["pooled"]
    cost_file = CELLS / "cost.json"
    payload = {
        "task": TASK, "budget": "hinflow run preset cpu (the CPU default), --planner oracle",
        "evaluation": f"{EVAL_EPISODES} episodes, env seeds 0..{EVAL_EPISODES - 1}, pretrained and online paired",
        "online": online_rows, "pretrained": start_rows,
        "oracle_cost": json.loads(cost_file.read_text()) if cost_file.exists() else None,
        "learned_planner": {"source": str(PLANNER_EVAL.relative_to(RESULTS.parent.parent)),
                            "px_err_at_8": planner["px_err_at_8"], "px_err_at_16": planner["px_err_at_16"],
                            "as_flow_noise_px": planner_as_noise,
                            "run": {"source": f"{LEARNED_RUN[0].name}: {LEARNED_RUN[1]}", **learned}},
        "commands": ["python benchmarks/oracle_flows.py cost --seeds 0 1 2",
                     "python benchmarks/oracle_flows.py run --noise 0 --seeds 0 --root runs/oracle",
                     "python benchmarks/oracle_flows.py pretrained --noise 8 16 24 48 --seeds 0 --root runs/oracle",
                     "python benchmarks/oracle_flows.py run --noise 0 --seeds 0 1 --demos 1 --root runs/oracle",
                     "python benchmarks/oracle_flows.py run --noise 0 8 16 24 --seeds 2 0 1 --demos 1 --root runs/oracle",
                     "python benchmarks/oracle_flows.py summary"],
    }
    write("oracle_flows", payload)
    _figure(online_rows, start_rows, planner, planner_as_noise, learned)


def _figure(online_rows: list[dict], start_rows: list[dict], planner: dict, planner_as_noise: float,
            learned: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=130)
    for demos, colour, dx in ((DEMOS, "C0", 0.0), (1, "C1", 0.8)):  # 1-demo points nudged right to stay visible
        st = [r for r in start_rows if r["demos"] == demos]
        on = [r for r in online_rows if r["demos"] == demos]
        if st:
            ax.plot([r["flow_noise_px"] + dx for r in st], [100 * r["mean"] for r in st], "s--", color=colour,
                    label=f"pretrained, {demos} demo{'s' * (demos > 1)}")
        if on:
            ax.errorbar([r["flow_noise_px"] + dx for r in on], [100 * r["online_mean"] for r in on],
                        yerr=[100 * r["online_std"] for r in on], fmt="o", color=colour, capsize=3, ms=8,
                        mfc="none", label=f"after the online phase, {demos} demo{'s' * (demos > 1)}")
    ax.axvline(planner_as_noise, color="grey", ls=":", lw=1)
    ax.plot([planner_as_noise], [100 * learned["success_before"]], "*", color="grey", ms=10,
            label=f"learned planner's flows, 5 demos, pretrained (error @16 = {planner['px_err_at_16']:.2f} px)")
    ax.plot([planner_as_noise], [100 * learned["success_after"]], "x", color="grey", ms=7,
            label="learned planner's flows, after the online phase")
    seeds = sorted({s for r in start_rows for s in r["seeds"]})
    ax.set(xlabel="flow noise σ on oracle flows (px at 128 px)\nthe learned planner at the σ whose mean error @16 is its own",
           ylabel="success, 50 episodes (%)", ylim=(0, 104),
           title=f"Place Sphere (paper variant), HinFlow on oracle flows, seed{'s' * (len(seeds) > 1)} "
                 f"{', '.join(map(str, seeds))}")
    ax.title.set_fontsize(8.5)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="center right", bbox_to_anchor=(1.0, 0.38))
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE)
    plt.close(fig)
    print(f"wrote {FIGURE}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    r = sub.add_parser("run")
    r.add_argument("--noise", type=float, nargs="+", default=[0, 8, 16, 24])
    r.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    r.add_argument("--root", type=Path, default=Path("runs/oracle"))
    r.add_argument("--demos", type=int, default=DEMOS)
    r.add_argument("--jobs", type=int, default=1,
                   help="cells at once, each its own process logged under <root>/logs (a seed pretrains once)")
    e = sub.add_parser("pretrained")
    e.add_argument("--noise", type=float, nargs="+", default=[8, 16, 24])
    e.add_argument("--seeds", type=int, nargs="+", default=[0])
    e.add_argument("--root", type=Path, default=Path("runs/oracle"))
    e.add_argument("--demos", type=int, default=DEMOS)
    sub.add_parser("summary")
    args = p.parse_args()
    if args.cmd == "cost":
        cost(args.seeds)
    elif args.cmd == "run" and args.jobs > 1:
        cells = [(n, s) for s in args.seeds for n in args.noise
                 if not _cell_file(_cell_name(n, s, args.demos)).exists()]
        cell_command = lambda cell: [sys.executable, __file__, "run", "--noise", f"{cell[0]:g}", "--seeds",  # noqa: E731
                                     str(cell[1]), "--demos", str(args.demos), "--root", str(args.root)]
        if not cells:
            print("[oracle_flows] every cell asked for is done")
            return
        failed = run_side_by_side(cells, args.jobs, cell_command,
                                  lambda s: bool(_finished_pretraining(s, args.root, args.demos)),
                                  _root(args.root, args.demos) / "logs")
        if failed:
            raise SystemExit(f"{len(failed)} cell(s) failed: {failed}; their logs say why")
    elif args.cmd in ("run", "pretrained"):
        cell = run_cell if args.cmd == "run" else pretrained_cell
        for seed in args.seeds:  # a seed's noise levels in a row: its pretraining is made once
            for noise in args.noise:
                cell(noise, seed, args.root, args.demos)
    else:
        summary()


if __name__ == "__main__":
    main()
