"""Did the online phase raise success? Paired comparison of two evaluations on the same seeds, per training seed.

Each evaluation folder is a `hinflow eval` output (episodes.csv: one row per evaluation seed). Both policies of a
pair were evaluated on the same seeds, so the comparison is paired: per training seed and pooled over them, the
success rates, how many episodes went fail -> success and success -> fail, and an exact two-sided sign test on
those discordant episodes (McNemar's exact test; chance of a split at least this uneven if the online phase
changed nothing).
Usage: python benchmarks/online_gain.py --label L --before B0 B1 B2 --after A0 A1 A2
       -> benchmarks/results/online_gain.json (entries of other labels are kept)
"""
from __future__ import annotations

import argparse
import csv
import json
from math import comb
from pathlib import Path

from _common import RESULTS, write


def outcomes(eval_dir: Path) -> dict[int, int]:
    f = eval_dir / "episodes.csv"
    if not f.exists():
        raise SystemExit(f"{f} not found: pass `hinflow eval` output folders")
    with open(f) as fh:
        return {int(r["seed"]): int(r["success"]) for r in csv.DictReader(fh)}


def sign_test(gained: int, lost: int) -> float:
    """Two-sided exact binomial test of gained vs lost discordant pairs against p = 1/2."""
    n = gained + lost
    if n == 0:
        return 1.0
    tail = sum(comb(n, k) for k in range(min(gained, lost) + 1)) / 2**n
    return min(1.0, 2 * tail)


def compare(before: dict[int, int], after: dict[int, int]) -> dict:
    seeds = sorted(set(before) & set(after))
    if not seeds:
        raise SystemExit("the two evaluations share no seeds")
    gained = sum(1 for s in seeds if not before[s] and after[s])
    lost = sum(1 for s in seeds if before[s] and not after[s])
    return {"episodes": len(seeds), "success_before": sum(before[s] for s in seeds) / len(seeds),
            "success_after": sum(after[s] for s in seeds) / len(seeds), "gained": gained, "lost": lost,
            "sign_test_p": sign_test(gained, lost)}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--label", required=True)
    p.add_argument("--before", nargs="+", type=Path, required=True)
    p.add_argument("--after", nargs="+", type=Path, required=True)
    args = p.parse_args()
    if len(args.before) != len(args.after):
        raise SystemExit("--before and --after need one folder per training seed each, in the same order")
    per_seed, pooled_b, pooled_a = [], {}, {}
    for i, (b, a) in enumerate(zip(args.before, args.after)):
        ob, oa = outcomes(b), outcomes(a)
        per_seed.append({"before": str(b), "after": str(a), **compare(ob, oa)})
        pooled_b.update({(i, s): v for s, v in ob.items()})  # pooled: one paired sample per (training seed, eval seed)
        pooled_a.update({(i, s): v for s, v in oa.items()})
    pooled = compare(pooled_b, pooled_a)
    prev = RESULTS / "online_gain.json"
    entries = json.loads(prev.read_text())["entries"] if prev.exists() else {}
    entries[args.label] = {"per_seed": per_seed, "pooled": pooled,
                           "command": " ".join(["python benchmarks/online_gain.py", "--label", repr(args.label), "--before",
                                                *map(str, args.before), "--after", *map(str, args.after)])}
    write("online_gain", {"entries": entries})


if __name__ == "__main__":
    main()
