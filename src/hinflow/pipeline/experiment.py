"""Experiments as files: a committed TOML file names a grid of `hinflow run` cells, and `hinflow sweep --experiment
FILE` runs them, a few at a time, each in its own process, writing one JSON summary per finished cell.

    name = "learned_planner_loop"                    # what the study is called in its results
    description = "..."                              # one line: the question
    root = "runs/learned-planner-loop"               # run folders (data, planners, runs, logs): not committed
    results = "benchmarks/results/learned_planner_loop/cells"   # one <cell>.json per finished cell: committed
    report = "benchmarks/results/learned_planner_loop"          # where `hinflow report FILE` writes (optional)
    jobs = 2                                         # cells at once (default: one per core); threads = cores // jobs
    [run]                                            # `hinflow run` fields every cell shares
    preset = "cpu"
    [grid]                                           # every combination is a cell, in file order
    demos = [1, 5]
    seed = [0, 1, 2]
    [[variant]]                                      # optional: named sets of fields, each crossed with the grid
    name = "flow16"
    flow_len = 16

Several grids, written `[[grid]]` instead of `[grid]`, give the union of their cells (e.g. one seed on every row,
three seeds on a few): a cell is named by its grid's fields, so grids over the same fields name alike.

Resuming: a finished cell (its JSON present) is skipped; an unfinished one is started again and `hinflow run`
continues each stage from its checkpoint. Cells that differ only after pretraining (flow noise, the online phase's
settings) pretrain once: the first one started pretrains, the others wait for it and copy its folder. Cells whose
data differ (demos, videos, point sets) get a root each, named by those fields.

A cell's summary pairs its start with its end: an online method's starting policy (HinFlow's pretrained one,
Online VPT's first fit) is evaluated on the final evaluation's env seeds with the same flows, so the online
phase's effect is a paired comparison; an offline method's start is its end.
"""
from __future__ import annotations

import fnmatch
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from hinflow.errors import HinflowError
from hinflow.methods import get_method
from hinflow.pipeline.run import RunConfig, budget, planner_label, prepare_task, run, run_dir
from hinflow.pipeline.sweep import set_field

FILE_KEYS = {"name", "description", "root", "results", "report", "jobs", "run", "grid", "variant"}
DATA_FIELDS = ("videos", "demos", "point_sets")  # cells that differ in these cannot share a data folder
# fields that change nothing before the online phase: cells differing only in these share one pretraining
AFTER_PRETRAINING = {"flow_noise", "online_steps", "utd", "ema_decay", "demo_fraction", "env_workers", "tracker",
                     "tracker_checkpoint", "online_eval_every", "online_eval_episodes", "eval_episodes", "tag",
                     "threads", "eval_workers", "progress", "retrain", "collect_workers", "until"}
START_EVAL = "eval_start"  # the starting policy's evaluation, beside the run's own eval/
ATTEMPTS = "attempts.json"  # each process's start and last heartbeat: a cell's wall time across sittings


@dataclass(frozen=True)
class Cell:
    name: str  # <task>_<method>[_oracle]_seed<k>[__<field>=<value>_...]: its results file's name
    config: RunConfig
    fields: dict  # the grid's and the variant's values that tell this cell apart
    variant: str  # "" when the file has no variants


@dataclass(frozen=True)
class Experiment:
    path: Path
    name: str
    description: str
    root: Path
    results: Path
    report: Path
    jobs: int | None
    cells: tuple[Cell, ...]

    def cell(self, name: str) -> Cell:
        for c in self.cells:
            if c.name == name:
                return c
        raise HinflowError(f"{self.path}: no cell {name!r}; its cells: {', '.join(c.name for c in self.cells)}")

    def select(self, patterns: tuple[str, ...] = ()) -> list[Cell]:
        """The cells whose names match any of the shell patterns (all cells without patterns), in the patterns' order:
        the first pattern's cells first, so a long grid can be run in the order its results are wanted."""
        if not patterns:
            return list(self.cells)
        chosen = []
        for p in patterns:
            chosen += [c for c in self.cells if fnmatch.fnmatchcase(c.name, p) and c not in chosen]
        if not chosen:
            raise HinflowError(f"--only {' '.join(patterns)} matches no cell of {self.path}")
        return chosen

    def done(self, cell: Cell) -> bool:
        return (self.results / f"{cell.name}.json").exists()


def _text(value) -> str:
    """A TOML value as the text `hinflow run`'s field parser reads."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (str, int)):
        return str(value)
    raise HinflowError(f"{value!r}: a field's value must be a string, number or true/false")


def _apply(cfg: RunConfig, values: dict, where: str) -> RunConfig:
    for key, value in values.items():
        try:
            cfg = set_field(cfg, key, _text(value))
        except HinflowError as e:
            raise HinflowError(f"{where}: {e}") from None
    return cfg


def _label(key: str, value) -> str:
    return f"{key.split('.')[-1]}={_text(value)}"


def load_experiment(path: str | Path) -> Experiment:
    """Parse and check an experiment file; every problem is one HinflowError line naming the file."""
    import itertools

    path = Path(path)
    if not path.is_file():
        raise HinflowError(f"{path}: no such experiment file")
    try:
        spec = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise HinflowError(f"{path}: not a TOML file ({e})") from None
    unknown = sorted(set(spec) - FILE_KEYS)
    if unknown:
        raise HinflowError(f"{path}: unknown key(s) {', '.join(unknown)}; an experiment file has {', '.join(sorted(FILE_KEYS))}")
    for key in ("name", "root", "results"):
        if not isinstance(spec.get(key), str) or not spec[key]:
            raise HinflowError(f"{path}: `{key}` must be given, as a string")
    for key in ("description", "report"):
        if key in spec and not isinstance(spec[key], str):
            raise HinflowError(f"{path}: `{key}` must be a string")
    jobs = spec.get("jobs")
    if jobs is not None and (not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1):
        raise HinflowError(f"{path}: `jobs` must be a whole number >= 1, got {jobs!r}")
    shared, grids = spec.get("run", {}), spec.get("grid", {})
    grids = [grids] if isinstance(grids, dict) else grids  # [[grid]]: several grids, their cells in file order
    if not isinstance(shared, dict) or not isinstance(grids, list) or not grids \
            or not all(isinstance(g, dict) for g in grids):
        raise HinflowError(f"{path}: [run] must be a table and [grid] a table or [[grid]] a list of tables")
    for grid in grids:
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise HinflowError(f"{path}: [grid] {key} must be a non-empty list of values")
        both = sorted(set(shared) & set(grid))
        if both:
            raise HinflowError(f"{path}: {', '.join(both)} in both [run] and [grid]")
    if "root" in shared or "tag" in shared or any("root" in g or "tag" in g for g in grids):
        raise HinflowError(f"{path}: a cell's root and tag follow from the file: set neither in [run] or [grid]")
    variants = spec.get("variant", [{"name": ""}])
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise HinflowError(f"{path}: [[variant]] entries must be tables")
    names = [v.get("name") for v in variants]
    if len(variants) > 1 or names != [""]:
        bad = [n for n in names if not isinstance(n, str) or not re.fullmatch(r"[a-z0-9][a-z0-9-]*", n)]
        if bad or len(set(names)) != len(names):
            raise HinflowError(f"{path}: every [[variant]] needs a unique name of lower-case letters, digits and "
                               f"dashes (got {names})")
    base = _apply(RunConfig(), shared, f"{path} [run]")
    combos = [dict(zip(grid, values)) for grid in grids for values in itertools.product(*grid.values())]
    planned = []
    for combo in combos:
        for variant in variants:
            extra = {k: v for k, v in variant.items() if k != "name"}
            clash = sorted(set(extra) & (set(combo) | {"root", "tag"}))
            if clash:
                raise HinflowError(f"{path}: variant {variant['name']!r} sets {', '.join(clash)}, which the grid or "
                                   f"the file decides")
            values = {**combo, **extra}
            where = f"{path} [grid]" + (f" variant {variant['name']}" if variant["name"] else "")
            planned.append((_apply(base, values, where), values, combo, variant["name"]))
    # a data field that takes several values across the cells gets a root per value: data folders hold one count
    data_axes = [k for k in DATA_FIELDS if len({budget(cfg)[k] for cfg, *_ in planned}) > 1]
    root = Path(spec["root"])
    cells = []
    for cfg, values, combo, variant in planned:  # named by the variant and the grid's values (not the variant's)
        labels = [_label(k, Path(str(v)).name if k == "planner" else v) for k, v in combo.items()
                  if k not in ("task", "method", "seed") and not (k == "planner" and planner_label(cfg.planner))]
        tag = "_".join(([variant] if variant else []) + labels)
        sub = "_".join(_label(k, budget(cfg)[k]) for k in data_axes)
        cfg = replace(cfg, root=root / sub if sub else root, tag=tag)
        cells.append(Cell(f"{get_short(cfg.task)}_{run_dir(cfg).name}", cfg, values, variant))
    seen = [c.name for c in cells]
    if len(set(seen)) != len(seen):
        raise HinflowError(f"{path}: two cells would share a name ({sorted(n for n in seen if seen.count(n) > 1)[0]})")
    return Experiment(path, spec["name"], spec.get("description", ""), root, Path(spec["results"]),
                      Path(spec.get("report", Path(spec["results"]).parent)), jobs, tuple(cells))


def get_short(task: str) -> str:
    from hinflow.tasks import get_task

    return get_task(task).name.split("/")[-1]


def pretrain_key(cfg: RunConfig) -> str:
    """Cells with equal keys have equal pretraining (the run's fields that act before the online phase). The
    planner counts only for a method that pretrains on its predictions: the others' policies merely record it,
    and every later stage is given the cell's own."""
    after = AFTER_PRETRAINING | ({"planner"} if get_method(cfg.method).train_flows != "planner" else set())
    d = {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name not in after}
    return json.dumps(d, default=lambda x: asdict(x) if hasattr(x, "__dataclass_fields__") else str(x), sort_keys=True)


def pretraining_done(cfg: RunConfig) -> bool:
    from hinflow.resume import STATE_FILE

    folder = run_dir(cfg) / "pretrain"
    return (folder / "policy.pt").exists() and not (folder / STATE_FILE).exists()


def _machine() -> dict:
    from hinflow.compute import cpu_bf16, cpu_name

    return {"cpu": cpu_name(), "cpu_bf16": cpu_bf16(), "cores": os.cpu_count(), "python": sys.version.split()[0],
            "load_avg_1m_at_start": os.getloadavg()[0]}


def _save_json(path: Path, payload) -> None:
    """Through a temporary file: a reader never sees half a summary."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(path)


class _Heartbeat:
    """Appends this process's attempt to <run>/attempts.json and refreshes its end every `every_s`, so a cell
    interrupted and resumed later still knows how long it ran in all."""

    def __init__(self, out: Path, every_s: float = 30.0):
        self.path, self.every_s = out / ATTEMPTS, every_s
        self.attempts = json.loads(self.path.read_text()) if self.path.exists() else []
        now = time.time()
        self.attempts.append({"start": now, "last": now})
        self._stop = threading.Event()
        self._beat()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _beat(self) -> None:
        self.attempts[-1]["last"] = time.time()
        _save_json(self.path, self.attempts)

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            self._beat()

    def stop(self) -> float:
        """Ends the heartbeat; returns the seconds of every attempt together."""
        self._stop.set()
        self._thread.join()
        self._beat()
        return sum(a["last"] - a["start"] for a in self.attempts)


def cell_status(exp: Experiment, cell: Cell) -> str:
    """"finished", "started" (its run folder exists: it resumes), or "not started"."""
    if exp.done(cell):
        return "finished"
    return "started" if run_dir(cell.config).exists() else "not started"


def start_policy(cfg: RunConfig) -> Path | None:
    """The policy an online method starts its online phase from (None for an offline method)."""
    pipeline = get_method(cfg.method).pipeline
    if pipeline == "hinflow":
        return run_dir(cfg) / "pretrain" / "policy.pt"
    if pipeline == "online-vpt":
        from hinflow.train.online_vpt import START_POLICY

        return run_dir(cfg) / "online" / START_POLICY
    return None


def run_cell(exp: Experiment, cell: Cell, threads: int = 1) -> dict:
    """Run (or finish) one cell in this process and write its summary; a finished cell is read back."""
    from hinflow.diagnose.paired import compare, outcomes
    from hinflow.eval.rollouts import evaluate
    from hinflow.runlog import provenance

    result = exp.results / f"{cell.name}.json"
    if result.exists():
        return json.loads(result.read_text())
    # the command that makes (or finishes) this cell on its own, as a reader types it
    command = f"hinflow sweep --experiment {exp.path} --only {shlex.quote(cell.name)}"
    started = {"date_start": time.strftime("%Y-%m-%d %H:%M:%S"), **provenance(), "command": command,
               "machine": _machine()}
    cfg = replace(cell.config, threads=threads, eval_workers=threads, progress=False)
    out = run_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "pretrain" / "policy.pt").exists():  # a sibling's finished pretraining is this cell's too
        key = pretrain_key(cfg)
        for other in exp.cells:
            if other.name != cell.name and pretrain_key(other.config) == key and pretraining_done(other.config):
                shutil.rmtree(out / "pretrain", ignore_errors=True)
                shutil.copytree(run_dir(other.config) / "pretrain", out / "pretrain")
                print(f"[experiment] {cell.name}: pretraining copied from {other.name}", flush=True)
                break
    b = budget(cfg)
    folder = out / START_EVAL

    def evaluate_start(summary: dict) -> None:
        """The starting policy on the final evaluation's seeds and flows (once: a resumed cell keeps it)."""
        if (folder / "episodes.csv").exists():
            return
        shutil.rmtree(folder, ignore_errors=True)
        planner = Path(summary["planner_used"]["spec"]) if get_method(cfg.method).use_flows else None
        evaluate(start_policy(cfg), planner, b["eval_episodes"], 0, folder, videos=0, workers=max(1, threads),
                 progress=False, max_steps=b["episode_steps"], flow_noise=cfg.flow_noise)

    beat = _Heartbeat(out)
    try:
        pipeline = get_method(cfg.method).pipeline
        if pipeline == "hinflow":  # its start is known before the online phase: evaluated first
            evaluate_start(run(replace(cfg, until="pretrain")))
        summary = run(cfg)
        end = outcomes(out / "eval")
        if pipeline == "offline":  # no online phase: the start is the end
            start = end
        else:
            evaluate_start(summary)  # Online VPT's start is made by its online stage
            start = outcomes(folder)
    finally:
        wall = beat.stop()
    pair = compare(start, end)
    online = summary.get("online", {})
    curve = [[h["env_steps"], h["success_rate"]] for h in online.get("history", [])]
    payload = {
        "experiment": exp.name, "cell": cell.name, "task": summary["task"], "method": summary["method"],
        "seed": cfg.seed, "variant": cell.variant, "fields": cell.fields, "planner": summary.get("planner_used"),
        **started, "date_end": time.strftime("%Y-%m-%d %H:%M:%S"),
        "success_start": pair["success_before"], "success_end": pair["success_after"], "paired": pair,
        "curve": curve, "online_steps": online.get("env_steps", 0),
        "outcomes_start": {str(k): v for k, v in sorted(start.items())},
        "outcomes_end": {str(k): v for k, v in sorted(end.items())},
        "wall_s": wall, "attempts": len(json.loads((out / ATTEMPTS).read_text())),
        "stage_s_last_attempt": summary["stage_s"], "budget": summary["budget"], "run": str(out),
        "config": json.loads(json.dumps(asdict(cfg), default=str)),
    }
    _save_json(result, payload)
    return payload


def side_by_side(cells: list, jobs: int, command, may_start, log_of, poll_s: float = 10.0, say=print) -> list:
    """Run `cells` as subprocesses (`command(cell)`), at most `jobs` at once, a cell starting only when
    `may_start(cell, running)` allows; returns the cells whose process failed."""
    import signal

    waiting, running, failed = list(cells), {}, []
    try:
        while waiting or running:
            for cell, (proc, log) in list(running.items()):
                if proc.poll() is not None:
                    log.close()
                    del running[cell]
                    if proc.returncode:
                        failed.append(cell)
                    say(f"{cell}: {'failed, exit ' + str(proc.returncode) if proc.returncode else 'done'} ({log.name})")
            for cell in list(waiting):
                if len(running) >= jobs:
                    break
                if not may_start(cell, list(running)):
                    continue
                waiting.remove(cell)
                path = log_of(cell)
                path.parent.mkdir(parents=True, exist_ok=True)
                log = open(path, "a")  # a resumed cell's log goes on after its earlier attempts
                running[cell] = (subprocess.Popen(command(cell), stdout=log, stderr=subprocess.STDOUT), log)
                say(f"{cell}: started ({path})")
            if waiting or running:
                time.sleep(poll_s)
    finally:  # interrupted (Ctrl-C, an error here): the cells stop as on Ctrl-C, at their last checkpoint
        for cell, (proc, log) in running.items():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for cell, (proc, log) in running.items():
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
            log.close()
    return failed


def prepare(exp: Experiment, cells: list[Cell], threads: int, progress: bool) -> None:
    """Collect every root's data and train any planner the cells share, here and one at a time, so cells running
    side by side never write the same files."""
    seen = set()
    for c in cells:
        key = (c.config.root, c.config.task, c.config.planner, get_method(c.config.method).pipeline,
               get_method(c.config.method).use_flows)
        if key not in seen:
            seen.add(key)
            prepare_task(replace(c.config, threads=threads, progress=progress))


def run_experiment(exp: Experiment, only: tuple[str, ...] = (), jobs: int | None = None, progress: bool = True,
                   poll_s: float = 10.0) -> dict:
    """Every selected cell not finished yet, `jobs` at a time; returns {"done", "skipped", "failed"} cell names."""
    cores = os.cpu_count() or 1
    jobs = jobs or exp.jobs or cores
    threads = max(1, cores // jobs)
    cells = exp.select(only)
    todo = [c for c in cells if not exp.done(c)]
    skipped = [c.name for c in cells if exp.done(c)]
    for name in skipped:
        print(f"[experiment] {name}: finished before, skipped", flush=True)
    if not todo:
        return {"done": [], "skipped": skipped, "failed": []}
    prepare(exp, todo, cores, progress)
    by_name = {c.name: c for c in todo}

    def may_start(name: str, running: list[str]) -> bool:
        key = pretrain_key(by_name[name].config)
        twins = [r for r in running if pretrain_key(by_name[r].config) == key]
        return not twins or pretraining_done(by_name[twins[0]].config)

    def command(name: str) -> list[str]:
        return [sys.executable, "-m", "hinflow.cli", "sweep", "--experiment", str(exp.path), "--cell", name,
                "--threads-per-run", str(threads)]

    failed = side_by_side([c.name for c in todo], jobs, command, may_start, lambda n: exp.root / "logs" / f"{n}.log",
                          poll_s, say=lambda m: print(f"[experiment] {m}", flush=True))
    return {"done": [c.name for c in todo if c.name not in failed], "skipped": skipped, "failed": failed}
