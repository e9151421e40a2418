"""Run one of this folder's scripts beside the real readers (`make interop`) and return the JSON it printed."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
INTEROP = Path(sys.prefix) / "interop"  # where `make interop` installs requirements-interop.txt


def run_real(script: str, *args, timeout: int = 900, path: tuple = ()) -> dict:
    """`path`: more folders for the script's PYTHONPATH (a checkout of a reader that is not on the index)."""
    if not (INTEROP / ".installed").exists():
        raise RuntimeError(f"the real readers are not installed in {INTEROP}: run `make interop`")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(INTEROP), *map(str, path)])}
    r = subprocess.run([sys.executable, str(HERE / script), *map(str, args)], capture_output=True, text=True,
                       env=env, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"{script} failed:\n{r.stderr[-4000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])
