"""planners and ship-planner: the shipped flow planners (models/planners/<task>/), listed and made."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hinflow.options import MaybeStr, TaskName


def _pct(x) -> str:
    return "—" if x is None else f"{x:.0%}"


def _px(x) -> str:
    return "—" if x is None else f"{x:.2f}"


@dataclass
class Planners:
    """List the shipped planners: task, updates (in all, for a fine-tune), held-out error @16 beside zero motion and
    constant velocity, the wrist camera's error @8 on plans from the videos' first frames, grasp and release
    discrimination, training time and CPU, and the weights' sha256."""

    def run(self) -> None:
        from hinflow.planner.shipped import list_shipped, models_root

        rows = list_shipped()
        if not rows:
            print(f"no shipped planners in {models_root() / 'planners'}")
            return
        tasks = [f"{r['task']} ({r['env_id']})" for r in rows]
        nw, tw = max(16, *(len(r["name"]) for r in rows)), max(42, *map(len, tasks))  # LIBERO's env ids are long
        print(f"{'name':<{nw}} {'task (env)':<{tw}} {'updates':>8} {'err@16 px (zero / const)':>26} "
              f"{'start wrist@8':>13} {'grasp':>6} {'release':>8}  {'trained':<8} sha256")
        for r, task in zip(rows, tasks):
            err = r["px_err_at_16"]
            ref = f"{_px(err['planner'])} ({_px(err['zero_motion'])} / {_px(err['constant_velocity'])})"
            disc = r["event_discrimination"]
            print(f"{r['name']:<{nw}} {task:<{tw}} {r['steps']:>8,} {ref:>26} "
                  f"{_px(r['start_wrist_px_at_8']):>13} {_pct(disc['grasp']):>6} {_pct(disc['release']):>8}  "
                  f"{r['wall_s'] / 60:>5.1f} min "
                  f"{r['sha256'][:12]}  [{r['cpu']}]")


@dataclass
class ShipPlanner:
    """Make a finished train-planner folder the shipped planner of its task: models/planners/<task>/ with
    config.json, model.safetensors, card.json and README.md. An existing one is replaced only by a better one."""

    train_dir: Path  # a finished `hinflow train-planner --event-episodes N` output folder
    task: TaskName = "maniskill/place-sphere"
    # the commands that made the videos and the planner, for the card (default: the ones the folders record)
    commands: tuple[str, ...] = ()
    git: MaybeStr = None  # the git SHA it was trained at (default: the one planner_eval.json records)
    replace: bool = False  # replace the shipped planner, if this one measures better on the cards

    def run(self) -> None:
        from hinflow.planner.shipped import read_card, ship_planner

        dest = ship_planner(self.train_dir, self.task, list(self.commands) or None, self.git, self.replace)
        card = read_card(dest)
        print(f"{dest}: shipped planner of {card['task']} ({card.get('total_steps', card['steps']):,} updates, "
              f"sha256 {card['sha256'][:12]})")
