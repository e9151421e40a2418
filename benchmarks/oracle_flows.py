"""How good must the flows be for the online phase to lift the policy? HinFlow on oracle flows (the scripted expert
run ahead from each state, hinflow.planner.oracle) bent by the paper's flow noise, on Place Sphere (the paper's
variant), 5 demos, the CPU default budget otherwise.

Each (noise, seed) cell is one `hinflow run --planner oracle --flow-noise N` plus an evaluation of its pretrained
policy on the same 50 evaluation seeds with the same flows, so the online phase's effect is a paired comparison.
Cells are written to benchmarks/results/oracle_flows/ as they finish and skipped when present, so a study spread
over several sittings picks up where it stopped. Pretraining uses neither the planner nor the noise: a seed's
pretrained policy is made once and copied into its other cells.

Usage:
  python benchmarks/oracle_flows.py cost [--seeds 0 1 2]                 # oracle cost per planning step vs an env step
  python benchmarks/oracle_flows.py run --noise 0 8 16 24 --seeds 0 1 2 [--root runs/oracle]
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

from _common import RESULTS, git_rev, machine, write

TASK = "maniskill/place-sphere"
CELLS = RESULTS / "oracle_flows"
PLANNER_EVAL = RESULTS / "place-sphere_cpu_default_seed0" / "planner_eval.json"  # the learned planner, same task
FIGURE = Path(__file__).resolve().parent.parent / "docs" / "images" / "oracle_flows.png"
EVAL_EPISODES = 50


def _save_cell(name: str, payload: dict) -> Path:
    CELLS.mkdir(parents=True, exist_ok=True)
    path = CELLS / f"{name}.json"
    payload = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "git": git_rev(), "machine": machine(),
               "command": " ".join([Path(sys.executable).name] + sys.argv), **payload}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(path)
    return path


def cost(seeds: list[int]) -> None:
    """Seconds per env step and per oracle plan on the states of expert episodes (both from the same states)."""
    from hinflow.envs import make_env
    from hinflow.experts import make_expert
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.tasks import get_task
    from hinflow.tracking.label import default_samplers

    env = make_env(TASK, image_size=128)
    oracle = OraclePlanner(env)
    samplers = default_samplers(get_task(TASK), env.body_names, 128)
    env_s, steps = 0.0, 0
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        expert, rng = make_expert(TASK, env, np.random.default_rng(seed)), np.random.default_rng(seed)
        while not expert.done and steps < 10_000:
            pts = np.stack([samplers[v].sample(obs["seg"][v], rng) for v in ("third", "wrist")]) / 128
            oracle.predict_from_obs(obs, pts)
            t = time.perf_counter()
            obs, *_ = env.step(expert.act())
            env_s += time.perf_counter() - t
            steps += 1
    plan_s = oracle.stats["seconds"] / oracle.stats["plans"]
    _save_cell("cost", {"task": TASK, "seeds": seeds, "plans": oracle.stats["plans"], "s_per_env_step": env_s / steps,
                        "s_per_plan": plan_s, "plan_over_env_step": plan_s / (env_s / steps),
                        "note": "env step: ManiSkillEnv.step at 128 px (physics, two cameras rendered, observation); "
                                "plan: the state copied, the expert run 16 steps in the camera-free scene, the "
                                "query points carried; both on the states of the expert's own episodes"})
    print(json.dumps(json.loads((CELLS / "cost.json").read_text()), indent=2))


def run_cell(noise: float, seed: int, root: Path) -> None:
    from hinflow.diagnose.paired import compare, outcomes
    from hinflow.eval.rollouts import evaluate
    from hinflow.pipeline.run import RunConfig, run, run_dir

    name = f"noise{noise:g}_seed{seed}"
    if (CELLS / f"{name}.json").exists():
        print(f"[oracle_flows] {name}: done before, skipped")
        return
    cfg = RunConfig(task=TASK, method="hinflow", planner="oracle", seed=seed, root=root, flow_noise=noise,
                    tag=f"flow_noise={noise:g}" if noise else "")
    out = run_dir(cfg)
    if not (out / "pretrain" / "policy.pt").exists():  # a finished pretraining of this seed, from another cell
        done = sorted(p.parent for p in out.parent.glob(f"hinflow_oracle_seed{seed}*/pretrain/policy.pt"))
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
        "task": TASK, "flow_noise_px": noise, "seed": seed, "run": str(out), "paired": pair,
        "success_pretrained": pair["success_before"], "success_online": pair["success_after"],
        "online_history": summary["online"]["history"], "oracle_in_final_eval": summary["eval"].get("oracle"),
        "run_stage_s": summary["stage_s"], "wall_s": time.perf_counter() - t, "budget": summary["budget"],
        "outcomes_pretrained": outcomes(before), "outcomes_online": outcomes(out / "eval"),
        "config": json.loads(json.dumps(asdict(cfg), default=str))})
    print(f"[oracle_flows] {name}: {pair}")


def summary() -> None:
    from hinflow.diagnose.paired import compare

    cells = [json.loads(p.read_text()) for p in sorted(CELLS.glob("noise*_seed*.json"))]
    if not cells:
        raise SystemExit(f"no cells in {CELLS}: run `python benchmarks/oracle_flows.py run` first")
    by_noise: dict[float, list[dict]] = {}
    for c in cells:
        by_noise.setdefault(c["flow_noise_px"], []).append(c)
    rows = []
    for noise in sorted(by_noise):
        cs = sorted(by_noise[noise], key=lambda c: c["seed"])
        before = {(c["seed"], int(s)): v for c in cs for s, v in c["outcomes_pretrained"].items()}
        after = {(c["seed"], int(s)): v for c in cs for s, v in c["outcomes_online"].items()}
        pooled = compare(before, after)
        pre, onl = np.array([c["success_pretrained"] for c in cs]), np.array([c["success_online"] for c in cs])
        rows.append({"flow_noise_px": noise, "seeds": [c["seed"] for c in cs],
                     "success_pretrained": pre.tolist(), "success_online": onl.tolist(),
                     "pretrained_mean": float(pre.mean()), "pretrained_std": float(pre.std()),
                     "online_mean": float(onl.mean()), "online_std": float(onl.std()),
                     "pooled": pooled, "gain_points": 100 * (pooled["success_after"] - pooled["success_before"]),
                     "per_seed_p": [c["paired"]["sign_test_p"] for c in cs],
                     "wall_s": [round(c["wall_s"]) for c in cs]})
    planner = json.loads(PLANNER_EVAL.read_text())["eval"]["planner"]
    # A noise of sigma px per axis displaces a track's last step by sigma * sqrt(pi / 2) on average (Rayleigh
    # mean): the learned planner's mean error at 16 steps, read as such a noise, is where it sits on this axis.
    planner_as_noise = planner["px_err_at_16"] / math.sqrt(math.pi / 2)
    cost_file = CELLS / "cost.json"
    payload = {
        "task": TASK, "demos": 5, "budget": "hinflow run preset cpu (the CPU default), --planner oracle",
        "evaluation": f"{EVAL_EPISODES} episodes, env seeds 0..{EVAL_EPISODES - 1}, pretrained and online paired",
        "rows": rows,
        "oracle_cost": json.loads(cost_file.read_text()) if cost_file.exists() else None,
        "learned_planner": {"source": str(PLANNER_EVAL.relative_to(RESULTS.parent.parent)),
                            "px_err_at_8": planner["px_err_at_8"], "px_err_at_16": planner["px_err_at_16"],
                            "as_flow_noise_px": planner_as_noise},
        "commands": ["python benchmarks/oracle_flows.py cost --seeds 0 1 2",
                     "python benchmarks/oracle_flows.py run --noise 0 8 16 24 --seeds 0 1 2 --root runs/oracle",
                     "python benchmarks/oracle_flows.py summary"],
    }
    write("oracle_flows", payload)
    _figure(rows, planner, planner_as_noise)


def _figure(rows: list[dict], planner: dict, planner_as_noise: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["flow_noise_px"] for r in rows]
    fig, ax = plt.subplots(figsize=(5.4, 3.4), dpi=130)
    for key, label, style in (("online", "after the online phase", "o-"), ("pretrained", "pretrained (BC, 5 demos)", "s--")):
        m, s = np.array([r[f"{key}_mean"] for r in rows]), np.array([r[f"{key}_std"] for r in rows])
        ax.errorbar(x, 100 * m, yerr=100 * s, fmt=style, capsize=3, label=label)
    ax.axvline(planner_as_noise, color="grey", ls=":", lw=1)
    ax.text(planner_as_noise, 2, f" learned planner\n (error @16 = {planner['px_err_at_16']:.1f} px)", fontsize=7,
            color="grey", va="bottom")
    n = ", ".join(sorted({str(len(r["seeds"])) for r in rows}))
    ax.set(xlabel="flow noise σ (px at 128 px) on oracle flows", ylabel="success (%)", ylim=(0, 100),
           title=f"Place Sphere, HinFlow on oracle flows ({n} seeds, mean ± std)")
    ax.title.set_fontsize(9)
    ax.set_xticks(sorted(set(x) | {0, 8, 16, 24}))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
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
    sub.add_parser("summary")
    args = p.parse_args()
    if args.cmd == "cost":
        cost(args.seeds)
    elif args.cmd == "run":
        for seed in args.seeds:  # a seed's noise levels in a row: its pretraining is made once
            for noise in args.noise:
                run_cell(noise, seed, args.root)
    else:
        summary()


if __name__ == "__main__":
    main()
