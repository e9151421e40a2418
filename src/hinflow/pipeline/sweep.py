"""`hinflow sweep`: a grid of `hinflow run`s (tasks x methods x seeds x config fields) as Ray tasks.

Each task's shared data and planner are prepared first, in this process, so parallel runs never write the same
files; then every run is one Ray task with its stdout/stderr in <run>/run.log. Finished runs (summary.json
present) are skipped; a failed run is reported with its log and the others go on. By default Ray starts
locally with one run per core and torch threads split between them; `address` joins an existing cluster.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import os
import time
import traceback
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Annotated, Literal

import tyro

from hinflow.compute import Device, Precision
from hinflow.errors import HinflowError, check_at_least
from hinflow.methods import MethodName
from hinflow.options import MaybeInt, MaybePath, MaybeStr, TaskNames
from hinflow.pipeline.report import report
from hinflow.pipeline.run import RunConfig, prepare_task, run, run_dir


@dataclass
class SweepConfig:
    tasks: TaskNames = ("maniskill/place-sphere",)
    methods: tuple[MethodName, ...] = ("hinflow", "atm-seg", "bc")  # methods to run
    seeds: tuple[int, ...] = (0, 1, 2)  # training seeds of each (task, method)
    grid: tuple[str, ...] = ()  # config fields of `hinflow run`, e.g. flow_len=4,8,12,16 or policy.dim=32,64
    root: Path = Path("runs/sweep")  # as `hinflow run --root`; the report goes to <root>/report/
    preset: Literal["default", "cpu", "paper", "demo", "tiny"] = "default"  # as `hinflow run --preset`
    device: Device = "auto"  # every run's (auto: CUDA when present)
    precision: Precision = "auto"  # every run's: bf16 autocast over fp32 weights where measured faster
    address: Annotated[str | None, tyro.conf.arg(metavar="STR", help_behavior_hint=lambda d: "")] = None  # an existing Ray cluster ("auto", "ray://host:10001"); default: start one here
    workers: MaybeInt = None  # runs at a time on a local instance (default: one per core)
    threads_per_run: MaybeInt = None  # torch threads per run (default: cores / workers; 1 if the machine is shared)
    report: bool = True  # write <root>/report/ at the end
    progress: bool = True  # progress bars of the shared data and planner stages (each run logs without bars)
    # An experiment file (experiments/*.toml) instead of the grid above: its cells, --workers at a time (default:
    # the file's jobs), each in its own process; finished cells skipped, unfinished ones resumed
    experiment: MaybePath = None
    only: tuple[str, ...] = ()  # with --experiment: only the cells whose names match these shell patterns, run in their order
    cell: MaybeStr = None  # with --experiment: run this one cell here, in this process (what the runner starts)
    list: bool = False  # with --experiment: list its cells (those --only picks) and where each stands; run nothing

    def __post_init__(self) -> None:
        check_at_least(self, 1, "workers", "threads_per_run")


def parse_grid(entries) -> list[dict[str, str]]:
    """["a=1,2", "policy.dim=32,64"] -> every combination as {field: value} (values still strings)."""
    axes = []
    for e in entries:
        if "=" not in e:
            raise HinflowError(f"--grid entry {e!r} is not FIELD=V1,V2,...")
        name, values = e.split("=", 1)
        axes.append([(name.strip(), v.strip()) for v in values.split(",") if v.strip()])
    return [dict(combo) for combo in itertools.product(*axes)] if axes else [{}]


def _cast(old, text: str):
    if isinstance(old, bool):
        if text.lower() not in ("true", "false"):
            raise HinflowError(f"expected true/false, got {text!r}")
        return text.lower() == "true"
    if isinstance(old, Path):
        return Path(text)
    if isinstance(old, (int, float)) or old is None:
        try:
            return json.loads(text)
        except ValueError:
            if old is None:  # an optional field: a word stays a string
                return text
            raise HinflowError(f"expected a {type(old).__name__}, got {text!r}") from None
    return text


def set_field(cfg, dotted: str, text: str, _full: str | None = None):
    """A copy of dataclass `cfg` with the (possibly nested) field `dotted` set from its text form."""
    full = _full or dotted
    head, _, rest = dotted.partition(".")
    names = {f.name for f in fields(cfg)}
    if head not in names:
        raise HinflowError(f"unknown config field {full!r}; fields here: {', '.join(sorted(names))}")
    value = getattr(cfg, head)
    if rest:
        if not is_dataclass(value):
            raise HinflowError(f"{head!r} has no sub-fields (in {full!r})")
        return replace(cfg, **{head: set_field(value, rest, text, full)})
    try:
        return replace(cfg, **{head: _cast(value, text)})
    except HinflowError as e:
        raise HinflowError(f"{full}: {e}") from None


def sweep_configs(cfg: SweepConfig, threads: int) -> list[RunConfig]:
    runs = []
    for task, method, seed, point in itertools.product(cfg.tasks, cfg.methods, cfg.seeds, parse_grid(cfg.grid)):
        rc = RunConfig(task=task, method=method, seed=seed, root=cfg.root, preset=cfg.preset, threads=threads,
                       eval_workers=threads,  # runs already share the cores
                       device=cfg.device, precision=cfg.precision, progress=False,
                       tag="_".join(f"{k.split('.')[-1]}={v}" for k, v in point.items()))
        for k, v in point.items():
            rc = set_field(rc, k, v)
        runs.append(rc)
    return runs


def _run_logged(rc: RunConfig) -> dict:
    """One run inside a Ray worker, its output in <run>/run.log; never raises (failures are results)."""
    out = run_dir(rc)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "run.log"
    with open(log, "a") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        try:
            s = run(rc)
            return {"run": str(out), "status": "done", "success": s["eval"]["success_rate"], "wall_s": s["wall_s"]}
        except BaseException as e:  # noqa: BLE001 - a failed run must not stop the sweep
            traceback.print_exc()
            return {"run": str(out), "status": "failed", "error": f"{type(e).__name__}: {e}", "log": str(log)}


def sweep(cfg: SweepConfig) -> dict:
    if cfg.experiment is not None:
        return sweep_experiment(cfg)
    if cfg.only or cfg.cell or cfg.list:
        raise HinflowError("--only, --cell and --list are about an experiment file's cells: add --experiment FILE")
    import ray

    cores = os.cpu_count() or 1
    workers = cfg.workers or cores
    threads = cfg.threads_per_run or max(1, cores // workers)
    runs = sweep_configs(cfg, threads)
    todo = [rc for rc in runs if not (run_dir(rc) / "summary.json").exists()]
    results = [{"run": str(run_dir(rc)), "status": "skipped (finished before)"} for rc in runs if rc not in todo]
    t0 = time.perf_counter()
    if todo:
        for rc in todo:  # data and planner are shared per task: made here, serially; later calls only check
            prepare_task(replace(rc, threads=cores, progress=cfg.progress))
        if cfg.address:
            ray.init(address=cfg.address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": str(threads)}})
        try:
            remote = ray.remote(num_cpus=1)(_run_logged)
            results += ray.get([remote.remote(rc) for rc in todo])
        finally:
            ray.shutdown()
    summary = {"runs": results, "wall_s": time.perf_counter() - t0, "workers": workers, "threads_per_run": threads,
               "failed": [r for r in results if r["status"] == "failed"]}
    cfg.root.mkdir(parents=True, exist_ok=True)
    (cfg.root / "sweep.json").write_text(json.dumps(summary, indent=2) + "\n")
    if cfg.report:
        summary["report"] = str(report(cfg.root / "runs", cfg.root / "report"))
    return summary


def sweep_experiment(cfg: SweepConfig) -> dict:
    """`hinflow sweep --experiment FILE`: its cells (or `--cell NAME` alone, in this process)."""
    from hinflow.pipeline.experiment import load_experiment, run_cell, run_experiment

    exp = load_experiment(cfg.experiment)
    if cfg.list:
        from hinflow.pipeline.experiment import cell_status

        rows = [(c.name, cell_status(exp, c)) for c in exp.select(cfg.only)]
        return {"done": [], "skipped": [], "failed": [], "cells": rows}
    if cfg.cell is not None:
        summary = run_cell(exp, exp.cell(cfg.cell), threads=cfg.threads_per_run or 1)
        return {"done": [cfg.cell], "skipped": [], "failed": [], "summary": summary}
    return run_experiment(exp, cfg.only, cfg.workers, cfg.progress)
