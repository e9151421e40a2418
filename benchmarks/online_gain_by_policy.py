"""Every online phase tried so far, grouped by the pretrained policy it started from.

Reads benchmarks/results/online_gain.json (one entry per online variant, paired 50-episode evaluations per training
seed) and, for each pretrained policy's evaluation folder (`before`), lists where each variant ended: is the
outcome of the online phase a property of the variant, or of the policy it starts from? Entries that compare two
pretrainings (label "pretraining only ...") are left out. The variants are not independent samples (several
continue one another), so this is a description, not a test.
Usage: python benchmarks/online_gain_by_policy.py -> benchmarks/results/online_gain_by_policy.json
"""
from __future__ import annotations

import json
from collections import defaultdict

import numpy as np

from _common import RESULTS, write


def main() -> None:
    entries = json.loads((RESULTS / "online_gain.json").read_text())["entries"]
    groups: dict[str, list[dict]] = defaultdict(list)
    for label, e in entries.items():
        if label.startswith("pretraining only"):
            continue
        for r in e["per_seed"]:
            groups[r["before"]].append({"variant": label, "after": r["after"], "success_after": r["success_after"],
                                        "gained": r["gained"], "lost": r["lost"], "start": r["success_before"]})
    policies = []
    for before, runs in sorted(groups.items()):
        start = runs[0]["start"]
        ends = np.array([r["success_after"] for r in runs])
        policies.append({"pretrained_eval": before, "success_start": start, "variants": len(runs),
                         "mean_end": float(ends.mean()), "min_end": float(ends.min()), "max_end": float(ends.max()),
                         "above_start": int((ends > start).sum()), "below_start": int((ends < start).sum()),
                         "runs": [{k: v for k, v in r.items() if k != "start"} for r in runs]})
    allruns = [(p["success_start"], r["success_after"]) for p in policies for r in p["runs"]]
    write("online_gain_by_policy", {
        "policies": policies,
        "all": {"runs": len(allruns), "mean_start": float(np.mean([s for s, _ in allruns])),
                "mean_end": float(np.mean([a for _, a in allruns])),
                "above_start": sum(a > s for s, a in allruns), "below_start": sum(a < s for s, a in allruns)}})


if __name__ == "__main__":
    main()
