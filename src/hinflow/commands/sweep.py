"""sweep and report: many runs as Ray tasks, and paper-style curves and tables from their folders."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from hinflow.pipeline.sweep import SweepConfig
from hinflow.options import MaybePath


@dataclass
class Sweep:
    """Run a grid of `hinflow run`s (tasks x methods x seeds x --grid FIELD=V1,V2) on Ray; finished runs are skipped."""

    cfg: Annotated[SweepConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=SweepConfig)

    def run(self) -> None:
        from hinflow.pipeline.sweep import sweep

        s = sweep(self.cfg)
        for r in s["runs"]:
            print(f"{r['status']:>26}  {r['run']}" + (f"  ({r['error']}; log: {r['log']})" if r["status"] == "failed" else ""))
        print(f"{len(s['runs'])} runs, {len(s['failed'])} failed, {s['wall_s']:.0f} s" +
              (f"; report: {s['report']}" if "report" in s else ""))


@dataclass
class Report:
    """Curves (mean ± std over seeds, aligned on env steps) and a final-success table from finished runs."""

    runs_dir: tyro.conf.Positional[Path]
    out: MaybePath = None  # default: <runs_dir>/../report

    def run(self) -> None:
        from hinflow.pipeline.report import report

        print(report(self.runs_dir, self.out or self.runs_dir.parent / "report"))
