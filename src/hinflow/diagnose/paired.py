"""Did one evaluation beat another? Paired comparison of `hinflow eval` outputs on the same seeds.

Each folder holds `episodes.csv` (one row per evaluation seed). Both policies of a pair were evaluated on the
same seeds, so the comparison is paired: per pair and pooled over pairs, the success rates, how many episodes
went fail -> success and success -> fail, and an exact two-sided sign test on those discordant episodes
(McNemar's exact test: the chance of a split at least this uneven if nothing changed). Per pair it also names
the episodes that changed and, where `episodes.csv` records steps, how many steps the successes took: whether the
episodes solved by both got faster, and whether the ones lost were the slow successes before.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from math import comb
from pathlib import Path

from hinflow.diagnose.output import check_out, write_result
from hinflow.errors import HinflowError
from hinflow.options import MaybePath


@dataclass
class PairedConfig:
    before: tuple[Path, ...]  # `hinflow eval` output folders, one per training seed
    after: tuple[Path, ...]  # the same number, in the same order
    label: str = ""  # what was compared, stored in the JSON
    out: MaybePath = None  # JSON file to write (default: print only)


def outcomes(eval_dir: Path) -> dict[int, int]:
    f = Path(eval_dir) / "episodes.csv"
    if not f.is_file():
        raise HinflowError(f"{f} not found: pass `hinflow eval` output folders")
    try:
        with open(f) as fh:
            return {int(r["seed"]): int(r["success"]) for r in csv.DictReader(fh)}
    except (KeyError, ValueError) as e:
        raise HinflowError(f"{f} is not an episodes.csv of `hinflow eval` ({e})") from None


def success_steps(eval_dir: Path) -> dict[int, int]:
    """Steps to the first success of each solved episode (the episode length where no first step is recorded);
    empty when `episodes.csv` records no steps."""
    with open(Path(eval_dir) / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    try:
        return {int(r["seed"]): int(r.get("first_success_step") or r["steps"]) for r in rows if int(r["success"])}
    except (KeyError, ValueError):
        return {}


def changes(before: dict, after: dict, steps_before: dict, steps_after: dict) -> dict:
    """Which episodes went fail -> success and success -> fail, and the steps to success around them."""
    seeds = sorted(set(before) & set(after))
    out = {"gained_seeds": [s for s in seeds if not before[s] and after[s]],
           "lost_seeds": [s for s in seeds if before[s] and not after[s]]}
    both = [s for s in seeds if before[s] and after[s] and s in steps_before and s in steps_after]
    if both:
        out["steps_solved_by_both"] = {"episodes": len(both),
                                       "mean_before": sum(steps_before[s] for s in both) / len(both),
                                       "mean_after": sum(steps_after[s] for s in both) / len(both)}
        out["steps_before_of_lost"] = [steps_before[s] for s in out["lost_seeds"] if s in steps_before]
    return out


def sign_test(gained: int, lost: int) -> float:
    """Two-sided exact binomial test of gained vs lost discordant pairs against p = 1/2."""
    n = gained + lost
    if n == 0:
        return 1.0
    tail = sum(comb(n, k) for k in range(min(gained, lost) + 1)) / 2**n
    return min(1.0, 2 * tail)


def compare(before: dict, after: dict) -> dict:
    seeds = sorted(set(before) & set(after))
    if not seeds:
        raise HinflowError("the two evaluations share no seeds")
    gained = sum(1 for s in seeds if not before[s] and after[s])
    lost = sum(1 for s in seeds if before[s] and not after[s])
    return {"episodes": len(seeds), "success_before": sum(before[s] for s in seeds) / len(seeds),
            "success_after": sum(after[s] for s in seeds) / len(seeds), "gained": gained, "lost": lost,
            "sign_test_p": sign_test(gained, lost)}


def pooled_compare(pairs) -> dict:
    """`compare` over several pairs at once: `pairs` yields (pair key, outcomes before, outcomes after), each
    outcome map keyed by evaluation seed. One paired sample per (pair key, seed), so one seed evaluated under two
    pairs (training seeds) counts twice, as the two episodes it was."""
    before, after = {}, {}
    for key, b, a in pairs:
        before.update({(key, int(s)): v for s, v in b.items()})
        after.update({(key, int(s)): v for s, v in a.items()})
    return compare(before, after)


def paired(cfg: PairedConfig) -> dict:
    if not cfg.before or len(cfg.before) != len(cfg.after):
        raise HinflowError("--before and --after need one folder per training seed each, in the same order")
    check_out(cfg.out)
    per_pair, both = [], []
    for i, (b, a) in enumerate(zip(cfg.before, cfg.after)):
        ob, oa = outcomes(b), outcomes(a)
        per_pair.append({"before": str(b), "after": str(a), **compare(ob, oa),
                         **changes(ob, oa, success_steps(b), success_steps(a))})
        both.append((i, ob, oa))
    return write_result(cfg.out, "paired", {"label": cfg.label, "per_pair": per_pair, "pooled": pooled_compare(both)})
