"""Which errors of a plan can the online loop not absorb? HinFlow from 1 demo on Place Sphere on oracle flows bent
the ways a learned planner errs (hinflow.planner.perturbed: a plan K steps late, one bias shared by every point of a
plan or held over an episode, noise accumulated along each track, grasps and releases blurred), success after the
online phase against each perturbation's size, beside the unbent oracle's cells of the same seeds.

The cells are experiments/flow-anatomy.toml's `oracle-*` cells and experiments/oracle-flows.toml's noise-0 1-demo
cells, run by `hinflow sweep --experiment` (each resumes where it stopped):

  hinflow sweep --experiment experiments/flow-anatomy.toml --only 'place-sphere_hinflow_oracle-*'
  python benchmarks/flow_anatomy_online.py   # -> flow_anatomy/online_perturbed.json, docs/images/flow_anatomy_online.png
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from _common import REPO, RESULTS, experiment_cells, save_figure, save_json, stamp

from hinflow.diagnose.paired import pooled_compare
from hinflow.planner.perturbed import is_perturbed, parse_perturbed

STUDY, ORACLE = "experiments/flow-anatomy.toml", "experiments/oracle-flows.toml"
OUT = RESULTS / "flow_anatomy" / "online_perturbed.json"
FIGURE = REPO / "docs" / "images" / "flow_anatomy_online.png"
STEP = 8  # the flow steps the CPU policy reads: sizes are given where its plan ends
HORIZON = 16
UNITS = {"lag": "steps late", "bias": f"px at step {STEP} (mean)", "held": f"px at step {STEP} (mean)",
         "walk": f"px at step {STEP} (mean)", "blur": "weight of the hold continuation"}
TITLES = {"lag": "plan late", "bias": "one bias per plan", "held": "one bias per episode",
          "walk": "noise along each track", "blur": "grasp and release blurred"}


def size_at_step(kind: str, size: float) -> float:
    """How far a perturbation moves a point at flow step STEP, on average (px at 128 px; steps for lag): a 2-D
    normal offset of sigma per axis has mean length sigma * sqrt(pi / 2). Blur's size is its weight."""
    if kind in ("lag", "blur"):
        return size
    sigma = size * STEP / HORIZON if kind in ("bias", "held") else size * math.sqrt(STEP)  # walk: STEP steps
    return sigma * math.sqrt(math.pi / 2)


def rows() -> tuple[list[dict], list[dict]]:
    """One row per perturbation (kind, size), shaped like oracle_flows.json's online rows: its seeds, per-seed and
    pooled start and end, the pooled paired test of end against start, and of end against the unbent oracle's end
    on the seeds that have an oracle cell."""
    bent = [c for c in experiment_cells(STUDY) if is_perturbed((c.get("fields") or {}).get("planner"))]
    if not bent:
        raise SystemExit(f"no perturbed cells in {STUDY}'s results yet: run `hinflow sweep --experiment {STUDY} "
                         f"--only 'place-sphere_hinflow_oracle-*'` first")
    oracle = {c["seed"]: c for c in experiment_cells(ORACLE)
              if (c.get("fields") or {}).get("demos") == 1 and not (c.get("fields") or {}).get("flow_noise")}
    groups: dict[tuple, list[dict]] = {}
    for c in bent:
        groups.setdefault(parse_perturbed(c["fields"]["planner"])[:2], []).append(c)
    out = []
    for (kind, size), cs in sorted(groups.items()):
        cs = sorted(cs, key=lambda c: c["seed"])
        start, end = np.array([c["success_start"] for c in cs]), np.array([c["success_end"] for c in cs])
        paired = [c for c in cs if c["seed"] in oracle]
        out.append({"kind": kind, "size": size, "at_step_8": size_at_step(kind, size),
                    "seeds": [c["seed"] for c in cs], "cells": [c["cell"] for c in cs],
                    "success_start": start.tolist(), "success_end": end.tolist(),
                    "start_mean": float(start.mean()), "end_mean": float(end.mean()), "end_std": float(end.std()),
                    "pooled": pooled_compare((c["seed"], c["outcomes_start"], c["outcomes_end"]) for c in cs),
                    "per_seed_p": [c["paired"]["sign_test_p"] for c in cs],
                    # its ends against the unbent oracle's ends, same training seeds and env seeds
                    "against_oracle": pooled_compare((c["seed"], oracle[c["seed"]]["outcomes_end"], c["outcomes_end"])
                                                       for c in paired) if paired else None,
                    "git": [c["git"] for c in cs], "cpu": [(c.get("machine") or {}).get("cpu") for c in cs],
                    "wall_s": [round(c["wall_s"]) for c in cs]})
    base = [{"seed": s, "success_start": o["success_start"], "success_end": o["success_end"], "cell": o["cell"],
             "git": o["git"]} for s, o in sorted(oracle.items())]
    return out, base


def figure(rs: list[dict], base: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [k for k in UNITS if any(r["kind"] == k for r in rs)]
    fig, axes = plt.subplots(1, len(kinds), figsize=(3.8 * len(kinds), 3.4), dpi=130, squeeze=False, sharey=True)
    seeds = sorted({s for r in rs for s in r["seeds"]})
    for ax, kind in zip(axes[0], kinds):
        mine = sorted((r for r in rs if r["kind"] == kind), key=lambda r: r["at_step_8"])
        # size 0 is the unbent oracle over the seeds this kind's rows were run on
        b = [y for y in base if y["seed"] in {s for r in mine for s in r["seeds"]}]
        x = [0.0] + [r["at_step_8"] for r in mine]
        start = [np.mean([y["success_start"] for y in b]) if b else np.nan] + [r["start_mean"] for r in mine]
        end = [np.mean([y["success_end"] for y in b]) if b else np.nan] + [r["end_mean"] for r in mine]
        ax.plot(x, 100 * np.array(start), "s--", color="grey", ms=4, label="pretrained (start), mean")
        ax.plot(x, 100 * np.array(end), "o-", color="C0", ms=5, label="after 20k online steps, mean")
        for r in mine:
            if len(r["seeds"]) > 1:  # every seed's end where a row has several
                ax.plot([r["at_step_8"]] * len(r["seeds"]), 100 * np.array(r["success_end"]), "x", color="C0",
                        ms=4, alpha=0.7)
            ax.annotate(f"{kind} {r['size']:g}" + (f" ({len(r['seeds'])} seeds)" if len(r["seeds"]) > 1 else ""),
                        (r["at_step_8"], 100 * r["end_mean"]), fontsize=6, xytext=(2, 4), textcoords="offset points")
        ax.set(xlabel=UNITS[kind], title=TITLES[kind], ylim=(-2, 104))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success, 50 episodes (%)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Place Sphere, HinFlow from 1 demo on oracle flows bent (training seed{'s' * (len(seeds) > 1)} "
                 f"{', '.join(map(str, seeds))}; x: each seed's end; size 0: the unbent oracle)", fontsize=8.5)
    save_figure(fig, FIGURE)


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    rs, base = rows()
    save_json(OUT, {**stamp(), "task": "maniskill/place-sphere", "demos": 1,
                    "budget": "hinflow run preset cpu (20,000 online env steps)",
                    "evaluation": "50 episodes, env seeds 0..49, start and end paired; end against the oracle's end",
                    "sizes": "at_step_8: the mean displacement at flow step 8 (px at 128 px; steps for lag; the "
                             "hold continuation's weight for blur)",
                    "rows": rs, "oracle": base, "experiments": [STUDY, ORACLE], "figure": str(FIGURE.relative_to(REPO))})
    print(f"wrote {OUT}")
    figure(rs, base)


if __name__ == "__main__":
    main()
