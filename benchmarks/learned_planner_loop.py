"""HinFlow on learned planners' flows against the oracle ceiling, Place Sphere (the paper's variant), 1 and 5 demos,
the CPU default budget: one row per (demos, planner, variant), pooled over training seeds, each seed's pretrained
and final policy evaluated on the same 50 env seeds (paired), and the learning curves beside the oracle's.

The cells are experiment files run by `hinflow sweep --experiment` (each resumes where it stopped):

  hinflow sweep --experiment experiments/learned-planner-loop.toml          # the shipped planner
  hinflow sweep --experiment experiments/learned-planner-first-steps.toml   # the first-step-weighted planner
  hinflow sweep --experiment experiments/oracle-flows.toml --only '*flow_noise=0'   # the oracle rows
  python benchmarks/learned_planner_loop.py       # -> learned_planner_loop.json, docs/images/learned_planner_loop.png
"""
from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from _common import REPO, experiment_cells, save_figure, write

from hinflow.pipeline.experiment_report import curve, groups, label
from hinflow.pipeline.report import aligned

LEARNED = ("experiments/learned-planner-loop.toml", "experiments/learned-planner-first-steps.toml")
ORACLE = "experiments/oracle-flows.toml"
FIGURE = REPO / "docs" / "images" / "learned_planner_loop.png"
TARGET = 0.9  # success after the online phase, pooled over seeds, from 1 and from 5 demos
ALPHA = 0.01  # the pooled sign test against the row's own start


def _planner_name(c: dict) -> str:
    p = c.get("planner") or {}
    return "oracle" if p.get("source") == "oracle" else p.get("name") or p.get("source") or "?"


def _row(cs: list[dict]) -> dict:
    """The oracle_flows.json `online` row shape: seeds, per-seed and pooled success before/after, gained, lost and
    sign test, and what made each seed."""
    cs = sorted(cs, key=lambda c: c["seed"])
    g = groups(cs)
    assert len(g) == 1, [r["label"] for r in g]  # the caller grouped by everything the report's label tells apart
    first = cs[0]
    fields = first.get("fields") or {}
    p = first.get("planner") or {}
    pooled = g[0]["pooled"]
    return {"demos": fields.get("demos"), "planner": _planner_name(first), "planner_sha256": g[0]["planners"],
            "planner_source": p.get("source"), "planner_spec": p.get("spec"), "variant": first.get("variant") or "",
            "flow_noise_px": fields.get("flow_noise", 0), "label": label(first),
            "experiment": first["experiment_file"], "seeds": [c["seed"] for c in cs],
            "per_seed": [{"seed": c["seed"], **c["paired"]} for c in cs],
            "success_before": [c["success_start"] for c in cs], "success_after": [c["success_end"] for c in cs],
            "before_mean": float(np.mean([c["success_start"] for c in cs])),
            "after_mean": float(np.mean([c["success_end"] for c in cs])),
            "after_std": float(np.std([c["success_end"] for c in cs])),
            "pooled": pooled, "room_points": 100 * (1 - pooled["success_before"]),
            # the sign test's p had every episode failed at the start been gained: a start near 100 % cannot show
            # a significant gain however well the online phase does
            "best_possible_p": min(1.0, 2 * 0.5 ** round(pooled["episodes"] * (1 - pooled["success_before"]))),
            "meets_target": bool(len(cs) >= 3 and pooled["success_after"] >= TARGET),
            "above_start": bool(pooled["success_after"] > pooled["success_before"] and pooled["sign_test_p"] < ALPHA),
            "curves": [curve(c) for c in cs], "wall_s": [round(c["wall_s"]) for c in cs],
            "git": [c["git"] for c in cs], "cpu": [(c.get("machine") or {}).get("cpu") for c in cs]}


def rows() -> list[dict]:
    cells = [c for f in LEARNED for c in experiment_cells(f)]
    cells += [c for c in experiment_cells(ORACLE) if not (c.get("fields") or {}).get("flow_noise")]
    by: dict[tuple, list[dict]] = defaultdict(list)
    for c in cells:
        by[(c["experiment_file"], label(c), _planner_name(c))].append(c)
    return sorted((_row(cs) for cs in by.values()), key=lambda r: (r["demos"], r["planner"] != "oracle", r["label"]))


def figure(rs: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos = sorted({r["demos"] for r in rs})
    fig, axes = plt.subplots(1, len(demos), figsize=(4.6 * len(demos), 3.6), dpi=130, squeeze=False, sharey=True)
    names = sorted({(r["planner"], r["variant"]) for r in rs}, key=lambda k: (k[0] != "oracle", k))
    colour = {k: f"C{i}" for i, k in enumerate(names)}
    for ax, d in zip(axes[0], demos):
        for r in (r for r in rs if r["demos"] == d):
            horizon = max(s for h in r["curves"] for s, _ in h)
            x, y = aligned(r["curves"], horizon)
            key = (r["planner"], r["variant"])
            sha = [x for x in r["planner_sha256"] if len(x) == 64]  # the oracle has no weights
            name = ("shipped " * (r["planner_source"] == "shipped") + r["planner"] + (f" {sha[0][:8]}" if sha else "")
                    + (f" [{r['variant']}]" if r["variant"] else ""))
            ax.plot(x, 100 * y.mean(0), "o-", ms=3, color=colour[key],
                    label=f"{name}: {100 * r['pooled']['success_before']:.0f} → "
                          f"{100 * r['pooled']['success_after']:.0f} % (n={len(r['seeds'])})")
            ax.fill_between(x, 100 * y.min(0), 100 * y.max(0), color=colour[key], alpha=0.12)
        ax.axhline(100 * TARGET, color="grey", ls=":", lw=1)
        ax.set(title=f"from {d} demo{'s' * (d > 1)}", xlabel="online env steps", ylim=(-2, 102))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="lower right")
    axes[0][0].set_ylabel("success (%), mean and range over seeds")
    fig.suptitle("Place Sphere (paper variant), HinFlow at the CPU default budget: flows of the oracle and of "
                 "learned planners\n(start and end: 50 paired episodes; between: the online phase's 10-episode evaluations)", fontsize=8.5)
    save_figure(fig, FIGURE)


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    rs = rows()
    write("learned_planner_loop", {
        "task": "maniskill/place-sphere", "budget": "hinflow run preset cpu (the CPU default, 20,000 online env steps)",
        "evaluation": "50 episodes, env seeds 0..49, each seed's pretrained and final policy paired",
        "target": {"success_after_pooled": TARGET, "sign_test_p_below": ALPHA, "seeds": 3},
        "rows": rs, "experiments": [*LEARNED, ORACLE], "figure": str(FIGURE.relative_to(REPO)),
        "commands": [*(f"hinflow sweep --experiment {f}" for f in LEARNED),
                     f"hinflow sweep --experiment {ORACLE}", "python benchmarks/learned_planner_loop.py"]})
    figure(rs)


if __name__ == "__main__":
    main()
