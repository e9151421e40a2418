"""Which part of the learned planner's flows costs a pretrained Place Sphere policy its success, before any online
step? The same policy on the same env seeds with the shipped planner's flows, with hybrids of them and oracle flows
(hinflow.planner.hybrid: learned only near the expert's gripper events or only away from them, learned on one camera
and the oracle's on the other), and other policies on the learned flows. Each row is one
`hinflow diagnose stages` (the furthest stage of every episode), run as its own process; finished rows are kept,
so an interrupted study continues where it stopped. The summary pairs every row with the first on the same seeds
(sign test).

  python benchmarks/flow_anatomy_start.py run --name NAME --row LABEL POLICY PLANNER [--row ...] [--jobs 2]
  python benchmarks/flow_anatomy_start.py summary --name NAME     # -> benchmarks/results/flow_anatomy/NAME.json

PLANNER: `recorded` (the planner in the policy's checkpoint), `oracle`, or any planner spec (`hybrid:...`).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from _common import REPO, RESULTS, save_json, stamp

from hinflow.diagnose.paired import compare

OUT = RESULTS / "flow_anatomy"


def row_file(name: str, label: str) -> Path:
    return OUT / name / f"{label}.json"


def stages_command(policy: str, planner: str, episodes: int, out: Path) -> list[str]:
    cmd = ["hinflow", "diagnose", "stages", "--policies", policy, "--episodes", str(episodes), "--out", str(out)]
    return cmd + ([] if planner == "recorded" else ["--planner", planner])


def run(args) -> None:
    plan = {}
    for label, policy, planner in args.row:
        out = row_file(args.name, label)
        if out.exists():
            print(f"{label}: done ({out.relative_to(REPO)})")
            continue
        plan[label] = (policy, planner)
    (OUT / args.name).mkdir(parents=True, exist_ok=True)
    listed = OUT / args.name / "rows.json"
    # the study's rows: those listed before (in their order, a label given again takes its new row), then new ones
    rows = {r[0]: r for r in (json.loads(listed.read_text()) if listed.exists() else [])}
    rows.update({r[0]: list(r) for r in args.row})
    listed.write_text(json.dumps(list(rows.values()), indent=2) + "\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # environment-bound rows side by side, a core each

    def one(label):
        tmp = row_file(args.name, label).with_suffix(".partial.json")
        tmp.unlink(missing_ok=True)
        policy, planner = plan[label]
        r = subprocess.run(stages_command(policy, planner, args.episodes, tmp), cwd=REPO, env=env,
                           capture_output=True, text=True)
        if r.returncode != 0:
            return f"{label}: failed\n{r.stderr[-2000:]}"
        result = json.loads(tmp.read_text())
        final = row_file(args.name, label).relative_to(REPO)
        result["command"] = " ".join(stages_command(policy, planner, args.episodes, final))  # the row as one reruns it
        save_json(row_file(args.name, label), result)
        tmp.unlink()
        return f"{label}: {result['results'][0]['counts']}"

    with ThreadPoolExecutor(args.jobs) as pool:
        for line in pool.map(one, list(plan)):
            print(line, flush=True)


def summary(args) -> None:
    listed = OUT / args.name / "rows.json"
    if not listed.exists():
        sys.exit(f"{listed.relative_to(REPO)}: no study {args.name!r} here (run it first)")
    rows = json.loads(listed.read_text())
    results, first = [], None
    for label, policy, planner in rows:
        f = row_file(args.name, label)
        if not f.exists():
            sys.exit(f"{f.relative_to(REPO)}: row {label} has not run (run it first)")
        probe = json.loads(f.read_text())
        (res,) = probe["results"]
        success = {e["seed"]: int(e["stage"] == "success") for e in res["per_episode"]}
        first = first or success
        results.append({"label": label, "policy": policy, "planner": planner, "command": probe["command"],
                        "git": probe["git"], "date": probe["date"], "episodes": res["episodes"],
                        "success": sum(success.values()) / len(success), "stages": res["counts"],
                        "vs_first_row": compare(first, success)})
    save_json(OUT / f"{args.name}.json", {"study": "flow_anatomy_start", **stamp(), "name": args.name,
                                           "stages": list(probe["stages"]), "rows": results})
    for r in results:
        v = r["vs_first_row"]
        print(f"{r['label']:>28}: {r['success']:.0%}  (+{v['gained']} -{v['lost']}, p = {v['sign_test_p']:.2g})  "
              f"{r['stages']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("--name", required=True)
    r.add_argument("--row", nargs=3, action="append", required=True, metavar=("LABEL", "POLICY", "PLANNER"))
    r.add_argument("--episodes", type=int, default=50)
    r.add_argument("--jobs", type=int, default=2)
    s = sub.add_parser("summary")
    s.add_argument("--name", required=True)
    args = ap.parse_args()
    run(args) if args.what == "run" else summary(args)


if __name__ == "__main__":
    main()
