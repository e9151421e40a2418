"""Where a probe's result goes: a JSON file (written atomically) with what made it, and a summary on stdout."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from hinflow.errors import HinflowError


def check_out(out: Path | None) -> None:
    """Refuse an output path that exists or whose folder cannot be written, before any work is done."""
    if out is None:
        return
    if out.exists():
        raise HinflowError(f"{out} exists; give another --out (nothing was overwritten)")
    parent = out.parent if str(out.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise HinflowError(f"{parent} is not a folder")


def _git_rev() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True, stderr=subprocess.DEVNULL,
                                       cwd=Path(__file__).parent).strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_result(out: Path | None, probe: str, payload: dict) -> dict:
    """Add the probe's name, date, git SHA and command line; write `out` (if given) atomically; return it."""
    result = {"probe": probe, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "git": _git_rev(),
              "command": " ".join(["hinflow"] + sys.argv[1:]), **payload}
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(result, indent=2) + "\n")
        tmp.replace(out)
        print(f"wrote {out}")
    return result
