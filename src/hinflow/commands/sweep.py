"""sweep and report: many runs as Ray tasks, and paper-style curves and tables from their folders."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from hinflow.errors import HinflowError
from hinflow.pipeline.sweep import SweepConfig
from hinflow.options import MaybePath


@dataclass
class Sweep:
    """Run a grid of `hinflow run`s (tasks x methods x seeds x --grid FIELD=V1,V2) on Ray, or an experiment file's
    cells (--experiment FILE); finished runs and cells are skipped."""

    cfg: Annotated[SweepConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=SweepConfig)

    def run(self) -> None:
        from hinflow.pipeline.sweep import sweep

        s = sweep(self.cfg)
        if self.cfg.experiment is not None:
            for name, status in s.get("cells", []):
                print(f"{status:>12}  {name}")
            if self.cfg.list:
                return
            if self.cfg.cell is None:
                print(f"{len(s['done'])} cells done, {len(s['skipped'])} finished before, {len(s['failed'])} failed")
            if s["failed"]:
                raise HinflowError(f"{len(s['failed'])} cell(s) failed: {', '.join(s['failed'])}; their logs are in "
                                   f"the experiment root's logs/")
            return
        for r in s["runs"]:
            print(f"{r['status']:>26}  {r['run']}" + (f"  ({r['error']}; log: {r['log']})" if r["status"] == "failed" else ""))
        print(f"{len(s['runs'])} runs, {len(s['failed'])} failed, {s['wall_s']:.0f} s" +
              (f"; report: {s['report']}" if "report" in s else ""))


@dataclass
class Report:
    """Curves (mean ± std over seeds, aligned on env steps) and a final-success table from finished runs, or from an
    experiment file's committed cells (the paper-style figure, the table with IQM and 95 % CIs, paired tests)."""

    runs_dir: tyro.conf.Positional[Path]  # a folder of `hinflow run` folders, or an experiment file (*.toml)
    out: MaybePath = None  # default: <runs_dir>/../report, or the experiment file's `report`

    def run(self) -> None:
        if self.runs_dir.suffix == ".toml":
            from hinflow.pipeline.experiment import load_experiment
            from hinflow.pipeline.experiment_report import experiment_report

            print(experiment_report(load_experiment(self.runs_dir), self.out))
            return
        from hinflow.pipeline.report import report

        print(report(self.runs_dir, self.out or self.runs_dir.parent / "report"))
