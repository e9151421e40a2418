"""Did one evaluation beat another? Paired comparison of `hinflow eval` outputs on the same seeds.

Each folder holds `episodes.csv` (one row per evaluation seed). Both policies of a pair were evaluated on the
same seeds, so the comparison is paired: per pair and pooled over pairs, the success rates, how many episodes
went fail -> success and success -> fail, and an exact two-sided sign test on those discordant episodes
(McNemar's exact test: the chance of a split at least this uneven if nothing changed).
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
        per_pair.append({"before": str(b), "after": str(a), **compare(ob, oa)})
        both.append((i, ob, oa))
    return write_result(cfg.out, "paired", {"label": cfg.label, "per_pair": per_pair, "pooled": pooled_compare(both)})
