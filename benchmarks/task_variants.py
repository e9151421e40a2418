"""What each ManiSkill task's live env does, stock (-v1) and paper variant: object xy ranges over many resets,
the third-person camera's eye and look-at point recovered from its extrinsics, the horizon, the proprio.

Measured from the simulator (hinflow.envs.task_facts), not read from the registry, so the two can be compared.
Usage: python benchmarks/task_variants.py [--resets 200]   -> benchmarks/results/task_variants.json
"""
from __future__ import annotations

import argparse

from _common import write

TASKS = [f"maniskill/{t}{v}" for t in ("place-sphere", "pull-cube-tool", "poke-cube") for v in ("", "-v1")]


def main() -> None:
    from hinflow.envs.task_facts import measure_task

    p = argparse.ArgumentParser()
    p.add_argument("--resets", type=int, default=200)
    p.add_argument("--tasks", nargs="*", default=TASKS)
    args = p.parse_args()
    write("task_variants", {"resets": args.resets, "tasks": {t: measure_task(t, args.resets) for t in args.tasks}})


if __name__ == "__main__":
    main()
