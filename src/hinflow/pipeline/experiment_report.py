"""`hinflow report EXPERIMENT.toml`: the paper-style figure and table from an experiment's committed cell summaries.

- figure.png / figure.svg: success against env steps, a panel per task, every method (mean ± std over seeds). An
  online method's curve starts at its starting policy's and ends at its final evaluation (the cell's paired
  evaluations, 50 episodes at the CPU default); between them are the online phase's own smaller evaluations. An
  offline method is a dashed line at its final success.
- table.md: final success per task and method (mean ± std over seeds), the aggregate over tasks as the
  interquartile mean with a stratified-bootstrap 95 % confidence interval (rliable), and each online cell's paired
  start/end comparison (gained, lost, two-sided sign test).
- report.json: all of that, every cell's task, method, seed, start, end, curve, wall time, SHA and command, and the
  paper's targets for HinFlow where its cells and a baseline's are there.
"""
from __future__ import annotations

import json
import textwrap
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from hinflow.errors import HinflowError
from hinflow.methods import METHODS, get_method
from hinflow.pipeline.experiment import Experiment
from hinflow.pipeline.report import aligned

CELL_KEYS = ("cell", "task", "method", "seed", "variant", "fields", "success_start", "success_end", "curve", "online_steps",
             "paired", "wall_s", "git", "command", "machine", "planner", "outcomes_start", "outcomes_end")
OUTCOMES = ("outcomes_start", "outcomes_end")  # read for the pooled tests, not repeated in report.json
BOOTSTRAP_REPS = 2000  # rliable's stratified bootstrap; the interval's Monte-Carlo error is well under a point


def read_cells(results: Path) -> list[dict]:
    results = Path(results)
    if not results.is_dir():
        raise HinflowError(f"{results}: no cell summaries yet (run `hinflow sweep --experiment FILE` first)")
    cells = []
    for path in sorted(results.glob("*.json")):
        try:
            c = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise HinflowError(f"{path}: not readable JSON ({e})") from None
        missing = [k for k in ("task", "method", "seed", "success_start", "success_end", "curve") if k not in c]
        if missing:
            raise HinflowError(f"{path}: not a cell summary (no {', '.join(missing)})")
        cells.append({k: c.get(k) for k in CELL_KEYS})
    if not cells:
        raise HinflowError(f"{results}: no cell summaries yet (run `hinflow sweep --experiment FILE` first)")
    return cells


def label(cell: dict) -> str:
    m = METHODS.get(cell["method"])
    name = (m.title or m.name) if m else cell["method"]
    planner = cell.get("planner") or {}
    flows = {"oracle": " (oracle flows)", "hybrid": f" ({planner.get('name')} flows)",
             "perturbed": f" ({planner.get('name')} flows)"}.get(planner.get("source"), "")
    # the other values that tell the cell apart (demos, flow noise, ...): cells differing in them are not pooled
    extra = [f"{k.split('.')[-1]}={v:g}" if isinstance(v, float) else f"{k.split('.')[-1]}={v}"
             for k, v in (cell.get("fields") or {}).items() if k not in ("task", "method", "seed", "planner")]
    return (name + flows + (f" [{cell['variant']}]" if cell.get("variant") else "")
            + (f" ({', '.join(extra)})" if extra else ""))


def is_online(cell: dict) -> bool:
    return cell["method"] in METHODS and get_method(cell["method"]).pipeline != "offline"


def curve(cell: dict) -> list[tuple[float, float]]:
    """Success vs env steps: the paired start at 0 and the final evaluation at the end, the online phase's own
    evaluations between; an offline cell has none (a flat line is drawn)."""
    if not is_online(cell):
        return []
    pts = [(float(s), float(v)) for s, v in cell["curve"]]
    end = float(cell["online_steps"] or (pts[-1][0] if pts else 0.0))
    inner = [(s, v) for s, v in pts if 0 < s < end]
    return [(0.0, cell["success_start"]), *inner, (end, cell["success_end"])]


def iqm_with_ci(scores: dict[str, dict[str, list[float]]], reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict:
    """{label: {task: [final success per seed]}} -> {label: {"iqm", "ci95", "tasks", "runs", "how"}}.

    rliable's stratified bootstrap (runs resampled within each task) over a (runs, tasks) matrix; where a label's
    tasks have different numbers of runs that matrix does not exist, and scipy's bootstrap resamples each task's
    runs as its own sample (the same stratification) around the IQM of all runs together.
    """
    from scipy import stats

    out = {}
    for lab, by_task in scores.items():
        tasks = sorted(by_task)
        counts = {len(by_task[t]) for t in tasks}
        values = np.concatenate([by_task[t] for t in tasks])
        if len(counts) == 1:
            from rliable import library as rly
            from rliable import metrics

            matrix = np.array([by_task[t] for t in tasks], float).T  # (runs, tasks)
            # rliable 1.2's StratifiedBootstrap draws its resamples from numpy's global generator, whatever
            # random_state it is given: seed that one for the call (and put it back), or the interval changes
            # from one report of the same cells to the next.
            global_state = np.random.get_state()
            np.random.seed(seed)
            try:
                with warnings.catch_warnings():  # rliable 1.2 hands arch a RandomState, which arch 7 warns of
                    warnings.simplefilter("ignore", FutureWarning)
                    point, ci = rly.get_interval_estimates(
                        {lab: matrix}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
                        random_state=np.random.RandomState(seed))
            finally:
                np.random.set_state(global_state)
            iqm, low, high, how = float(point[lab][0]), float(ci[lab][0, 0]), float(ci[lab][1, 0]), "rliable"
        else:
            # a task with one run resamples to itself: it joins every resample as it is (scipy needs two or more)
            samples = [np.asarray(by_task[t], float) for t in tasks if len(by_task[t]) > 1]
            single = np.array([by_task[t][0] for t in tasks if len(by_task[t]) == 1], float)

            def resampled_iqm(*xs, axis=-1):
                held = np.broadcast_to(single, xs[0].shape[:-1] + single.shape)
                return stats.trim_mean(np.concatenate([*xs, held], axis=-1), 0.25, axis=-1)

            res = stats.bootstrap(samples, resampled_iqm, n_resamples=reps, method="percentile", random_state=seed)
            iqm, how = float(stats.trim_mean(values, 0.25)), "scipy"
            low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        out[lab] = {"iqm": iqm, "ci95": [low, high], "tasks": tasks, "runs": int(values.size), "how": how}
    return out


def groups(cells: list[dict]) -> list[dict]:
    """One row per (task, method and flows): its seeds, start and end per seed, and the start/end comparison pooled
    over every seed's episodes (gained, lost, sign test), naming the planners (sha256) its cells acted on."""
    from hinflow.diagnose.paired import pooled_compare

    by: dict[tuple, list[dict]] = defaultdict(list)
    for c in cells:
        by[(c["task"], label(c))].append(c)
    rows = []
    for (task, lab), cs in sorted(by.items()):
        cs = sorted(cs, key=lambda c: c["seed"])
        row = {"task": task, "label": lab, "method": cs[0]["method"], "seeds": [c["seed"] for c in cs],
               "success_start": [c["success_start"] for c in cs], "success_end": [c["success_end"] for c in cs],
               "planners": sorted({(c.get("planner") or {}).get("sha256") or (c.get("planner") or {}).get("spec")
                                   or "none" for c in cs})}
        if all(c.get("outcomes_start") and c.get("outcomes_end") for c in cs):
            row["pooled"] = pooled_compare((c["seed"], c["outcomes_start"], c["outcomes_end"]) for c in cs)
        rows.append(row)
    return rows


def targets(cells: list[dict]) -> dict:
    """The paper's claims per task, for HinFlow: above every baseline, final >= 2x its own start and >= 1.45x the
    strongest baseline (mean over seeds), and above its start on every seed (paired). Every cell is evaluated on
    the same env seeds, so HinFlow's end is also compared with the strongest baseline's episode by episode, each
    training seed with the baseline's same training seed, pooled (sign test)."""
    from hinflow.diagnose.paired import pooled_compare

    out = {}
    for task in sorted({c["task"] for c in cells}):
        mine = [c for c in cells if c["task"] == task and c["method"] == "hinflow" and not c.get("variant")
                and (c.get("planner") or {}).get("source") in (None, "shipped", "train", "given")]
        others = defaultdict(list)
        for c in cells:
            if c["task"] == task and c["method"] != "hinflow" and not c.get("variant"):
                others[label(c)].append(c)
        if not mine:
            continue
        end, start = np.mean([c["success_end"] for c in mine]), np.mean([c["success_start"] for c in mine])
        ends = {lab: float(np.mean([c["success_end"] for c in cs])) for lab, cs in others.items()}
        best = max(others.items(), key=lambda kv: ends[kv[0]]) if others else None
        row = {"hinflow_end": float(end), "hinflow_start": float(start), "seeds": sorted(c["seed"] for c in mine),
               "over_start": float(end / start) if start else None, "meets_2x_start": bool(end >= 2 * start),
               "above_start_every_seed": all(c["success_end"] > c["success_start"] for c in mine),
               "per_seed_p": {c["seed"]: c["paired"]["sign_test_p"] for c in mine}}
        if best is not None:
            b = ends[best[0]]
            row.update(strongest_baseline=best[0], baseline_end=b, over_baseline=float(end / b) if b else None,
                       above_every_baseline=bool(end > b), meets_1_45x_baseline=bool(end >= 1.45 * b))
            theirs = {c["seed"]: c for c in best[1]}
            pairs = [(c["seed"], theirs[c["seed"]]["outcomes_end"], c["outcomes_end"]) for c in mine
                     if c["seed"] in theirs and c.get("outcomes_end") and theirs[c["seed"]].get("outcomes_end")]
            if pairs:  # before = the strongest baseline, after = HinFlow's end
                row["vs_strongest_baseline"] = {"seeds": [k for k, _, _ in pairs], **pooled_compare(pairs)}
        out[task] = row
    return out


def write_figure(cells: list[dict], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hinflow.tasks import get_task

    tasks = sorted({c["task"] for c in cells})
    labels = sorted({label(c) for c in cells}, key=lambda s: (s.startswith("HinFlow"), s))  # HinFlow drawn last
    colour = {lab: f"C{i}" for i, lab in enumerate(labels)}
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.8), dpi=120, squeeze=False)
    # one x range for every panel: the experiment's online budget, also where a task has only offline cells so far
    horizon = max([s for c in cells for s, _ in curve(c)] +
                  [float((c.get("budget") or {}).get("online_steps") or 0) for c in cells] + [1.0])
    for ax, task in zip(axes[0], tasks):
        mine = [c for c in cells if c["task"] == task]
        for lab in labels:
            cs = [c for c in mine if label(c) == lab]
            if not cs:
                continue
            online = any(is_online(c) for c in cs)
            hists = [curve(c) or [(0.0, c["success_end"]), (horizon, c["success_end"])] for c in cs]
            x, y = aligned(hists, horizon)
            m, sd = y.mean(0), y.std(0)
            ax.plot(x, m, "-" if online else "--", color=colour[lab], label=f"{lab} (n={len(cs)})",
                    marker="o" if online else None, ms=3)
            ax.fill_between(x, np.clip(m - sd, 0, 1), np.clip(m + sd, 0, 1), color=colour[lab], alpha=0.15)
        ax.set(xlabel="online env steps", ylabel="success rate", ylim=(-0.02, 1.02),
               title=f"{get_task(task).name.split('/')[-1].replace('-', ' ').title()} ({get_task(task).env_id})")
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3)
    handles = {}  # one legend for the figure: a method may be in some panels only
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab.rsplit(" (n=", 1)[0], h)
    ordered = [lab for lab in labels if lab in handles]
    fig.legend([handles[lab] for lab in ordered], ordered, fontsize=7, loc="lower center", ncol=len(ordered),
               frameon=False)
    fig.suptitle(textwrap.fill(title, 60 * len(tasks)), fontsize=9)  # a one-panel figure cut a long title off
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    for ext in ("png", "svg"):
        fig.savefig(out / f"figure.{ext}")
    plt.close(fig)


def experiment_report(exp: Experiment, out: Path | None = None) -> Path:
    out = Path(out or exp.report)
    cells = read_cells(exp.results)
    out.mkdir(parents=True, exist_ok=True)
    tasks = sorted({c["task"] for c in cells})
    labels = sorted({label(c) for c in cells})
    finals: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for c in sorted(cells, key=lambda c: c["seed"]):
        finals[label(c)][c["task"]].append(c["success_end"])
    aggregate = iqm_with_ci({lab: dict(v) for lab, v in finals.items()})
    table = {lab: {t: {"mean": float(np.mean(v)), "std": float(np.std(v)), "n": len(v)} for t, v in by.items()}
             for lab, by in finals.items()}
    pct = lambda x: f"{100 * x:.0f}"  # noqa: E731
    rows = ["| method | " + " | ".join(tasks) + " | IQM over tasks [95 % CI] |", "|---" * (len(tasks) + 2) + "|"]
    for lab in labels:
        cols = [f"{pct(table[lab][t]['mean'])} ± {pct(table[lab][t]['std'])} % (n={table[lab][t]['n']})"
                if t in table[lab] else "–" for t in tasks]
        a = aggregate[lab]
        rows.append(f"| {lab} | " + " | ".join(cols) + f" | {pct(a['iqm'])} % [{pct(a['ci95'][0])}, {pct(a['ci95'][1])}] |")
    paired_rows = ["| task | method | seed | start | end | gained | lost | sign test p |", "|---" * 8 + "|"]
    for c in sorted(cells, key=lambda c: (c["task"], label(c), c["seed"])):
        if is_online(c):
            p = c["paired"]
            paired_rows.append(f"| {c['task']} | {label(c)} | {c['seed']} | {pct(c['success_start'])} % | "
                               f"{pct(c['success_end'])} % | {p['gained']} | {p['lost']} | {p['sign_test_p']:.3g} |")
    goal = targets(cells)
    yes = lambda ok: "yes" if ok else "no"  # noqa: E731
    times = lambda r: "–" if r is None else f"{r:.2f}x"  # noqa: E731  (None: a start or a baseline at 0 %)
    goal_rows = ["| task | HinFlow start → end | strongest baseline | above every baseline | "
                 "HinFlow vs it, episode by episode (gained, lost, p) | ≥ 2x start | ≥ 1.45x baseline | "
                 "above start on every seed |", "|---" * 8 + "|"]
    for task, g in goal.items():
        if "strongest_baseline" not in g:
            continue
        v = g.get("vs_strongest_baseline")
        versus = f"{v['gained']}, {v['lost']}, {v['sign_test_p']:.3g}" if v else "–"
        goal_rows.append(f"| {task} | {pct(g['hinflow_start'])} → {pct(g['hinflow_end'])} % | "
                         f"{g['strongest_baseline']} {pct(g['baseline_end'])} % | {yes(g['above_every_baseline'])} | "
                         f"{versus} | {yes(g['meets_2x_start'])} ({times(g['over_start'])}) | "
                         f"{yes(g['meets_1_45x_baseline'])} ({times(g['over_baseline'])}) | "
                         f"{yes(g['above_start_every_seed'])} |")
    episodes = sorted({(c["paired"] or {}).get("episodes") for c in cells})
    text = [f"# {exp.name}", "", exp.description, "",
            f"{len(cells)} cells from `{exp.results}`, built by `hinflow report {exp.path}`. Final success: each "
            f"cell's final evaluation ({', '.join(map(str, episodes))} episodes, env seeds from 0), mean ± std over "
            "seeds; the aggregate is the interquartile mean over every task's seeds with a stratified-bootstrap 95 % "
            "interval.", "", *rows, "", "Online methods, start against end on the same env seeds:", "", *paired_rows,
            "", "HinFlow against the paper's targets (means over seeds; episode by episode against the strongest "
            "baseline on the same env seeds, each training seed with the baseline's same seed, pooled):", "",
            *goal_rows, "", "![figure](figure.png) ([svg](figure.svg))", ""]
    (out / "table.md").write_text("\n".join(text))
    write_figure(cells, out, f"{exp.name}: success vs online env steps, mean ± std over seeds")
    machines = sorted({(c.get("machine") or {}).get("cpu", "?") for c in cells})
    (out / "report.json").write_text(json.dumps({
        "experiment": exp.name, "file": str(exp.path), "command": f"hinflow report {exp.path}", "cpus": machines,
        "table": table, "aggregate_iqm": aggregate, "targets": goal, "groups": groups(cells),
        "cells": [{k: v for k, v in c.items() if k not in OUTCOMES} for c in cells]}, indent=2) + "\n")
    return out / "table.md"
