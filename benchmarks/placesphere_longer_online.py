"""Plot HinFlow's 50-episode success on PlaceSphere against online env steps, per training seed and averaged.

Reads benchmarks/results/placesphere.json (run `python benchmarks/placesphere_results.py` first): the pretrained
policies (0 steps), the CPU-default sweep's online policies (10k steps) and the session-5 continuations of those
same runs (20k, 25k, ...), each evaluated on the 50 evaluation seeds. Writes
benchmarks/results/placesphere_longer_online.{png,json}.
"""
from __future__ import annotations

import json
from collections import defaultdict

import numpy as np

from _common import RESULTS, write

NEW = "planner 12k updates, displacement encoding (CPU default)"


def points(runs: list[dict]) -> dict[int, dict[int, float]]:
    """seed -> {env steps: 50-episode success}."""
    out: dict[int, dict[int, float]] = defaultdict(dict)
    for r in runs:
        if r.get("setup") != NEW:
            continue
        if r["method"] == "hinflow pretrained (before online)":
            out[r["seed"]][0] = r["success_end"]
        elif r["method"] == "hinflow" and r.get("final_eval_episodes") == 50:
            out[r["seed"]][r["history"][-1]["env_steps"]] = r["final_eval"]
        elif r["method"].startswith("hinflow, online continued to"):
            out[r["seed"]][r["env_steps"]] = r["final_eval"]
    return out


def offline_means(runs: list[dict]) -> dict[str, float]:
    """ATM (seg) with the same planner and BC (no flows): offline policies, 3 seeds each, 50 episodes."""
    atm = [r["success_end"] for r in runs if r["method"] == "atm-seg" and r.get("setup") == NEW]
    bc = [r["final_eval"] for r in runs if r["method"] == "bc" and r.get("final_eval_episodes") == 50]
    return {"atm-seg": float(np.mean(atm)), "bc": float(np.mean(bc)), "n_atm_seg": len(atm), "n_bc": len(bc)}


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = json.loads((RESULTS / "placesphere.json").read_text())["runs"]
    pts, ref = points(runs), offline_means(runs)
    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=130)
    for seed, by_step in sorted(pts.items()):
        steps = sorted(by_step)
        ax.plot(steps, [by_step[s] for s in steps], "o-", alpha=0.5, label=f"training seed {seed}")
    common = sorted(set.intersection(*(set(v) for v in pts.values()))) if pts else []
    mean = {s: float(np.mean([pts[k][s] for k in pts])) for s in common}
    ax.plot(common, [mean[s] for s in common], "k-s", lw=2, label="mean of 3 seeds")
    for name, style in (("atm-seg", "--"), ("bc", ":")):
        ax.axhline(ref[name], color="gray", ls=style, label=f"{name} (offline, mean of {ref['n_' + name.replace('-', '_')]})")
    ax.set(xlabel="online env steps (utd 0.5 to 10k, then 1)", ylabel="success, 50 episodes", ylim=(-0.02, 0.62),
           title="HinFlow online, PlaceSphere-v1 (CPU-size models)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "placesphere_longer_online.png")
    write("placesphere_longer_online", {"per_seed": {str(k): {str(s): v for s, v in sorted(d.items())} for k, d in pts.items()},
                                        "mean": {str(s): v for s, v in mean.items()}, "offline_means": ref,
                                        "source": "benchmarks/results/placesphere.json"})


if __name__ == "__main__":
    main()
