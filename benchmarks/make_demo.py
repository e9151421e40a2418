"""How long `make demo` takes on a fresh clone: clone this repository into a temporary folder and time it there.

The clone has no .venv, so setup (venv, pinned packages from pip's cache or the index, light robot meshes) is
part of the time, as for a new user. Usage: python benchmarks/make_demo.py -> benchmarks/results/make_demo.json
"""
from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

from _common import write

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "hinflow"
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        t0 = time.perf_counter()
        r = subprocess.run(["make", "demo"], cwd=clone, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"make demo failed ({r.returncode}):\n{r.stderr[-3000:]}")
        summary = json.loads((clone / "runs/demo/runs/place-sphere/hinflow_seed0/summary.json").read_text())
        tail = [line for line in r.stdout.splitlines() if line.strip()][-2:]
    write("make_demo", {"wall_s": round(wall, 1), "hinflow_run_stage_s": {k: round(v, 1) for k, v in summary["stage_s"].items()},
                        "final_success": summary["eval"]["success_rate"], "last_two_lines": tail})


if __name__ == "__main__":
    main()
