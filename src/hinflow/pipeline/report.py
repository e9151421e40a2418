"""`hinflow report RUNS_DIR`: paper-style curves and tables from every finished `hinflow run` below a folder.

A run is a folder with the summary.json that `hinflow run` writes. Online methods contribute their evaluation
history (success vs env steps); offline methods a flat line at their final success. Seeds of one (task,
method[, tag]) are aligned on env steps by linear interpolation over the union of their evaluation points, and
drawn as mean ± std (the paper's Figure 3). The table is the final evaluation (mean ± std over seeds, n).
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from hinflow.errors import HinflowError


def find_runs(root: Path) -> list[dict]:
    runs = []
    if not Path(root).is_dir():
        raise HinflowError(f"{root}: no such folder")
    for path in sorted(Path(root).rglob("summary.json")):
        try:
            s = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise HinflowError(f"{path}: not readable JSON ({e}); the run may have been interrupted while writing it") from None
        if "eval" not in s or "method" not in s:  # a stage's own summary (online/, pretrain/), not a run's
            continue
        label = s["method"] + (" (oracle flows)" if s.get("planner") == "oracle" else "") + (f" [{s['tag']}]" if s.get("tag") else "")
        hist = [(h["env_steps"], h["success_rate"]) for h in s.get("online", {}).get("history", [])]
        runs.append({"task": s["task"], "label": label, "seed": s["seed"], "final": s["eval"]["success_rate"],
                     "eval_episodes": s["eval"].get("episodes"), "history": hist, "path": str(path.parent)})
    return runs


def aligned(histories: list[list[tuple]], horizon: float) -> tuple[np.ndarray, np.ndarray]:
    """Curves of one method over seeds on a common env-step axis: (steps, (seeds, steps) success)."""
    steps = np.unique(np.concatenate([[s for s, _ in h] for h in histories if h] + [[0.0, horizon]]))
    ys = []
    for h in histories:
        xs, vs = np.array([s for s, _ in h], float), np.array([v for _, v in h], float)
        ys.append(np.interp(steps, xs, vs))
    return steps, np.array(ys)


def report(runs_dir: Path, out: Path) -> Path:
    runs = find_runs(runs_dir)
    if not runs:
        raise HinflowError(f"{runs_dir}: no finished runs (folders with a run's summary.json) below it")
    return write_report(runs, out, runs_dir)


def write_report(runs: list[dict], out: Path, runs_dir) -> Path:
    """Curves, table, report.json and report.md of `runs` (find_runs' rows, or a report.json's "runs")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["task"], r["label"])].append(r)
    tasks = sorted({r["task"] for r in runs})
    labels = sorted({r["label"] for r in runs})

    figures = []
    for task in tasks:
        horizon = max([s for r in runs if r["task"] == task for s, _ in r["history"]] + [1.0])
        fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
        for i, label in enumerate(labels):
            rs = groups.get((task, label))
            if not rs:
                continue
            hists = [r["history"] or [(0.0, r["final"]), (horizon, r["final"])] for r in rs]
            x, y = aligned(hists, horizon)
            m, sd = y.mean(0), y.std(0)
            colour = f"C{i}"
            style = "-" if any(r["history"] for r in rs) else "--"
            ax.plot(x, m, style, color=colour, label=f"{label} (n={len(rs)})")
            ax.fill_between(x, np.clip(m - sd, 0, 1), np.clip(m + sd, 0, 1), color=colour, alpha=0.2)
        ax.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02), title=task)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        stem = "curves_" + task.replace("/", "_")
        for ext in ("png", "svg"):
            fig.savefig(out / f"{stem}.{ext}")
        plt.close(fig)
        figures.append(stem)

    rows = ["| method | " + " | ".join(tasks) + " | average |", "|---" * (len(tasks) + 2) + "|"]
    table = {}
    for label in labels:
        cells, means = [], []
        for task in tasks:
            rs = groups.get((task, label), [])
            if not rs:
                cells.append("–")
                continue
            v = np.array([r["final"] for r in rs])
            means.append(v.mean())
            table.setdefault(label, {})[task] = {"mean": float(v.mean()), "std": float(v.std()), "n": len(v),
                                                 "seeds": sorted(r["seed"] for r in rs)}
            cells.append(f"{100 * v.mean():.0f} ± {100 * v.std():.0f} % (n={len(v)})")
        avg = f"{100 * np.mean(means):.0f} %" if means else "–"
        rows.append(f"| {label} | " + " | ".join(cells) + f" | {avg} |")
    (out / "table.md").write_text("\n".join(rows) + "\n")
    (out / "report.json").write_text(json.dumps({"table": table, "runs": runs}, indent=2) + "\n")
    md = ["# Report", "", f"{len(runs)} runs below `{runs_dir}`. Final success: the last evaluation of each run "
          "(mean ± std over seeds). Curves: online evaluations aligned on env steps (mean ± std); dashed = offline "
          "methods (their final success).", "", *rows, "", *[f"![{s}]({s}.png) ([svg]({s}.svg))" for s in figures],
          "", "Runs:", "", *[f"- `{r['path']}`: {r['label']} seed {r['seed']}, final {r['final']:.2f}" for r in runs]]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return out / "report.md"
