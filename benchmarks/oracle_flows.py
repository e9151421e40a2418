"""How good must the flows be for the online phase to lift the policy? HinFlow on oracle flows (the scripted expert
run ahead from each state, hinflow.planner.oracle) bent by the paper's flow noise, on Place Sphere (the paper's
variant), 1 and 5 demos, the CPU default budget otherwise.

The cells are the experiment file experiments/oracle-flows.toml, run by `hinflow sweep --experiment` (each cell a
`hinflow run --planner oracle --flow-noise N` whose pretrained policy is also evaluated on the final evaluation's 50
env seeds with the same flows, so the online phase's effect is a paired comparison; cells that differ only in the
noise pretrain once). This script adds what is not a cell, and the summary:

  python benchmarks/oracle_flows.py cost [--seeds 0 1 2]        # oracle cost per planning step vs an env step
  hinflow sweep --experiment experiments/oracle-flows.toml [--only 'place-sphere_hinflow_oracle_seed0__demos=1_*']
  python benchmarks/oracle_flows.py pretrained --noise 8 16 24 --seeds 0 [--demos 5]   # a seed's pretrained policy
                                                                 # alone at other noise levels (its noise-0 cell first)
  python benchmarks/oracle_flows.py summary                     # -> oracle_flows.json, docs/images/oracle_flows.png
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np

from _common import REPO, RESULTS, git_rev, save_figure, save_json, stamp, write

TASK = "maniskill/place-sphere"
CELLS = RESULTS / "oracle_flows"  # what is not a cell of the experiment: the oracle's cost, pretrained policies alone
EXPERIMENT = REPO / "experiments" / "oracle-flows.toml"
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


def _cell(noise: float, seed: int, demos: int):
    from hinflow.pipeline.experiment import load_experiment

    exp = load_experiment(EXPERIMENT)
    for c in exp.cells:
        if (c.config.flow_noise, c.config.seed, c.config.demos) == (noise, seed, demos):
            return exp, c
    raise SystemExit(f"{EXPERIMENT} has no cell with noise {noise:g}, seed {seed}, {demos} demos")


def pretrained_cell(noise: float, seed: int, demos: int) -> None:
    """The seed's pretrained policy (made by its noise-0 cell) on oracle flows with this noise, 50 seeds."""
    from hinflow.diagnose.paired import outcomes
    from hinflow.eval.rollouts import evaluate
    from hinflow.pipeline.run import run_dir

    name = f"pretrained_{'' if demos == DEMOS else f'demos{demos}_'}noise{noise:g}_seed{seed}"
    if _cell_file(name).exists():
        print(f"[oracle_flows] {name}: done before, skipped")
        return
    _, first = _cell(0.0, seed, demos)
    policy = run_dir(first.config) / "pretrain" / "policy.pt"
    if not policy.exists():
        raise SystemExit(f"{policy} not found: run the seed's noise-0 cell ({first.name}) first")
    out = run_dir(first.config).with_name(f"pretrained_eval_seed{seed}_noise{noise:g}")
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    res = evaluate(policy, "oracle", EVAL_EPISODES, 0, out, videos=0, workers=2, flow_noise=noise)
    _save_cell(name, {"task": TASK, "demos": demos, "flow_noise_px": noise, "seed": seed, "policy": str(policy),
                      "success_pretrained": res["success_rate"], "outcomes_pretrained": outcomes(out),
                      "oracle": res.get("oracle"), "wall_s": time.perf_counter() - t})
    print(f"[oracle_flows] {name}: {res['success_rate']}")


def _ceiling(pooled: dict) -> dict:
    """The online phase's bar on right flows: +20 points pooled with p < 0.01, and 2x a start below 40 %."""
    before, after = pooled["success_before"], pooled["success_after"]
    return {"gain_points": 100 * (after - before), "sign_test_p": pooled["sign_test_p"],
            "meets_gain": 100 * (after - before) >= 20 and pooled["sign_test_p"] < 0.01,
            "meets_doubling": after >= 2 * before if before < 0.4 else None,
            "room_points": 100 * (1 - before)}  # what an online phase could add at most


def _as_row(c: dict) -> dict:
    """A cell summary in this study's terms (noise, demos, pretrained and online success and outcomes)."""
    cfg = c["config"]
    return {**c, "demos": cfg.get("demos") or DEMOS, "flow_noise_px": cfg["flow_noise"],
            "success_pretrained": c["success_start"], "success_online": c["success_end"],
            "outcomes_pretrained": c["outcomes_start"], "outcomes_online": c["outcomes_end"]}


def summary() -> None:
    from hinflow.diagnose.paired import pooled_compare
    from hinflow.pipeline.experiment import load_experiment

    exp = load_experiment(EXPERIMENT)
    cells = [_as_row(json.loads(p.read_text())) for p in sorted(exp.results.glob("*.json"))]
    alone = [json.loads(p.read_text()) for p in sorted(CELLS.glob("pretrained_*noise*_seed*.json"))]
    if not cells:
        raise SystemExit(f"no cells in {exp.results}: run `hinflow sweep --experiment {EXPERIMENT}` first")
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        groups.setdefault((c.get("demos", DEMOS), c["flow_noise_px"]), []).append(c)
    online_rows = []
    for (demos, noise), cs in sorted(groups.items()):
        cs = sorted(cs, key=lambda c: c["seed"])
        pooled = pooled_compare((c["seed"], c["outcomes_pretrained"], c["outcomes_online"]) for c in cs)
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
        "experiment": str(EXPERIMENT.relative_to(REPO)),
        "commands": ["python benchmarks/oracle_flows.py cost --seeds 0 1 2",
                     f"hinflow sweep --experiment {EXPERIMENT.relative_to(REPO)}  # each cell records its own command",
                     "python benchmarks/oracle_flows.py pretrained --noise 8 16 24 48 --seeds 0",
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
    save_figure(fig, FIGURE)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    e = sub.add_parser("pretrained")
    e.add_argument("--noise", type=float, nargs="+", default=[8, 16, 24])
    e.add_argument("--seeds", type=int, nargs="+", default=[0])
    e.add_argument("--demos", type=int, default=DEMOS)
    sub.add_parser("summary")
    sub.add_parser("run", add_help=False, prefix_chars="\0")  # the cells' old entry point, kept to say where they went
    args, rest = p.parse_known_args()
    if args.cmd == "run":
        raise SystemExit(f"the cells run as an experiment file: hinflow sweep --experiment {EXPERIMENT.relative_to(REPO)} "
                         f"[--only PATTERN] (a cell per noise, seed and demo count)")
    if rest:
        p.error(f"unrecognized arguments: {' '.join(rest)}")
    if args.cmd == "cost":
        cost(args.seeds)
    elif args.cmd == "pretrained":
        for seed in args.seeds:
            for noise in args.noise:
                pretrained_cell(noise, seed, args.demos)
    else:
        summary()


if __name__ == "__main__":
    main()
