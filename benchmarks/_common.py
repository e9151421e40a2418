"""Shared bits of the benchmarks: machine facts and JSON output under benchmarks/results/."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results"


def machine() -> dict:
    from hinflow.compute import cpu_bf16, cpu_name

    return {"cpu": cpu_name(), "cpu_bf16": cpu_bf16(), "cores": os.cpu_count(), "python": sys.version.split()[0],
            "load_avg_1m_at_start": os.getloadavg()[0]}


def git_rev() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True, stderr=subprocess.DEVNULL).strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def command() -> str:
    """The command line as a reader would type it from the repository root, however the script was started
    (oracle_flows.py --jobs starts its cells by this checkout's absolute path)."""
    script = Path(sys.argv[0]).resolve()
    if script.is_relative_to(REPO):
        script = script.relative_to(REPO)
    return " ".join(["python", script.as_posix()] + sys.argv[1:])


def stamp(git: str | None = None) -> dict:
    """What every result records of its making: when, which code (`git`, default HEAD now), where, and how."""
    return {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "git": git or git_rev(), "machine": machine(),
            "command": command()}


def save_json(path: Path, payload: dict) -> Path:
    """Write through a temporary file, so a reader never sees half a result."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(path)
    return path


def write(name: str, payload: dict) -> Path:
    payload = {"benchmark": name, **stamp(), **payload}
    path = save_json(RESULTS / f"{name}.json", payload)
    print(json.dumps(payload, indent=2))
    return path


def save_figure(fig, path: Path) -> Path:
    """Lay out, write and close a matplotlib figure, saying where it went."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    print(f"wrote {path}")
    return path


def experiment_cells(experiment: str) -> list[dict]:
    """The finished cells of an experiment file (its path from the repository root, which each cell is tagged
    with as `experiment_file`); none where it has no results yet."""
    from hinflow.pipeline.experiment import load_experiment
    from hinflow.pipeline.experiment_report import read_cells

    results = REPO / load_experiment(REPO / experiment).results
    if not (results.is_dir() and any(results.glob("*.json"))):
        return []
    return [{**c, "experiment_file": experiment} for c in read_cells(results)]

