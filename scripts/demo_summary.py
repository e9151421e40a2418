"""What `make demo` just did, from its run's summary.json: the planner it used, the budget, the success it
reached, and what that number is not. Usage: python scripts/demo_summary.py runs/demo/runs/place-sphere/hinflow_seed0/summary.json"""
from __future__ import annotations

import json
import sys


def main() -> None:
    s = json.load(open(sys.argv[1]))
    planner, ev = s["planner_used"], s["eval"]
    source = (f"the shipped planner ({planner['name']}, sha256 {planner['sha256'][:12]})" if planner["source"] == "shipped"
              else f"a {planner['source']} planner ({planner['path']})")
    print(f"What you just saw: HinFlow on {s['task']} from {source}: {s['budget']['demos']} demos, "
          f"{s['budget']['pretrain_steps']:,} pretraining updates, {s['online']['env_steps']:,} online steps "
          f"(success {s['online']['success_start']:.0%} -> {s['online']['success_end']:.0%} on its "
          f"{s['budget']['online_eval_episodes']}-episode checks). Final success: {ev['success_rate']:.0%} of "
          f"{ev['episodes']} evaluation episodes (env seeds {ev['seeds']}). That is a rough estimate at a fraction of "
          f"the CPU default's budget, not a measurement of the method; everything is in runs/demo/.")


if __name__ == "__main__":
    main()
