"""The perturbed-oracle online summary (benchmarks/flow_anatomy_online.py): one row per perturbation, its seeds
pooled into one paired test against its own start and one against the unbent oracle's end on the same seeds."""
import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture()
def study(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))  # the script imports its neighbour _common
    spec = importlib.util.spec_from_file_location("flow_anatomy_online", BENCH / "flow_anatomy_online.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cell(name, seed, planner, start, end, demos=None):
    fields = {"seed": seed, "planner": planner, **({"demos": demos, "flow_noise": 0.0} if demos else {})}
    return {"cell": name, "seed": seed, "fields": fields, "git": "abc", "machine": {"cpu": "X"}, "wall_s": 10.0,
            "success_start": sum(start) / len(start), "success_end": sum(end) / len(end),
            "paired": {"sign_test_p": 0.5},
            "outcomes_start": {str(i): v for i, v in enumerate(start)},
            "outcomes_end": {str(i): v for i, v in enumerate(end)}}


def test_a_perturbation_s_seeds_pool_into_one_row_paired_with_its_start_and_the_oracle(study, monkeypatch):
    bent = [_cell("lag4_s0", 0, "perturbed:lag:4:oracle", [0, 0, 0, 0], [1, 1, 0, 0]),
            _cell("lag4_s1", 1, "perturbed:lag:4:oracle", [0, 0, 1, 0], [1, 0, 1, 1]),
            _cell("bias4_s0", 0, "perturbed:bias:4:oracle", [0, 0, 0, 0], [1, 1, 1, 1]),
            _cell("learned", 0, "hybrid:learned-third:0:p", [0, 0, 0, 0], [0, 0, 0, 0])]  # not a perturbation
    oracle = [_cell("oracle_s0", 0, "oracle", [0] * 4, [1] * 4, demos=1),
              _cell("oracle_s1", 1, "oracle", [0] * 4, [1, 1, 1, 0], demos=1),
              _cell("oracle_5demos", 1, "oracle", [1] * 4, [1] * 4, demos=5)]  # other demos: not the baseline
    monkeypatch.setattr(study, "experiment_cells", lambda f: bent if f == study.STUDY else oracle)
    rows, base = study.rows()
    assert [(r["kind"], r["size"], r["seeds"]) for r in rows] == [("bias", 4.0, [0]), ("lag", 4.0, [0, 1])]
    lag = rows[1]
    assert lag["success_end"] == [0.5, 0.75] and lag["end_mean"] == pytest.approx(0.625)
    # start vs end over all 8 (training seed, env seed) pairs: 4 gained, 0 lost (seed 1's env seed 2 stayed a success)
    assert (lag["pooled"]["episodes"], lag["pooled"]["gained"], lag["pooled"]["lost"]) == (8, 4, 0)
    # end vs the oracle's end of the same training seed: seed 0 lost 2, seed 1 lost env seed 1, gained env seed 3
    assert (lag["against_oracle"]["gained"], lag["against_oracle"]["lost"]) == (1, 3)
    assert [b["seed"] for b in base] == [0, 1]
