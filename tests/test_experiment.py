"""Experiments as files (hinflow.pipeline.experiment): parsing and checking, cell names and roots, shared
pretraining, the side-by-side scheduler, and a tiny experiment run end to end, resumed and reported."""
import json
import sys
import time
from pathlib import Path

import pytest

from hinflow.errors import HinflowError
from hinflow.pipeline.experiment import load_experiment, pretrain_key, side_by_side

REPO = Path(__file__).resolve().parent.parent


def _write(tmp_path, text, name="exp.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


HEAD = 'name = "t"\nroot = "runs/t"\nresults = "res/t"\n'


def test_cells_are_the_grid_crossed_with_the_variants_each_named_and_rooted_by_what_tells_it_apart(tmp_path):
    exp = load_experiment(_write(tmp_path, HEAD + """
[run]
task = "maniskill/place-sphere"
planner = "oracle"
[grid]
demos = [1, 5]
seed = [0, 1]
flow_noise = [0, 8.0]
[[variant]]
name = "plain"
[[variant]]
name = "flow16"
flow_len = 16
"""))
    assert len(exp.cells) == 2 * 2 * 2 * 2
    c = exp.cell("place-sphere_hinflow_oracle_seed1__flow16_demos=5_flow_noise=8")  # the variant names its fields
    assert (c.config.seed, c.config.demos, c.config.flow_noise, c.config.flow_len) == (1, 5, 8.0, 16)
    assert c.config.root == Path("runs/t/demos=5")  # a data folder holds one demo count
    assert c.variant == "flow16" and c.fields == {"demos": 5, "seed": 1, "flow_noise": 8.0, "flow_len": 16}
    assert exp.results == Path("res/t") and exp.report == Path("res")
    assert [x.name for x in exp.select(("*seed0__plain_demos=1_*",))] == [
        "place-sphere_hinflow_oracle_seed0__plain_demos=1_flow_noise=0",
        "place-sphere_hinflow_oracle_seed0__plain_demos=1_flow_noise=8"]
    # the patterns' order is the run order; a cell two patterns match comes once, where the first put it
    assert [x.name for x in exp.select(("*seed1__plain_demos=1_flow_noise=8", "*seed0__plain_demos=1_*",
                                        "*seed1__plain_demos=1_*"))] == [
        "place-sphere_hinflow_oracle_seed1__plain_demos=1_flow_noise=8",
        "place-sphere_hinflow_oracle_seed0__plain_demos=1_flow_noise=0",
        "place-sphere_hinflow_oracle_seed0__plain_demos=1_flow_noise=8",
        "place-sphere_hinflow_oracle_seed1__plain_demos=1_flow_noise=0"]
    # cells that differ only after pretraining share one; other demos, seeds or flow lengths do not
    key = {x.name: pretrain_key(x.config) for x in exp.cells}
    assert key["place-sphere_hinflow_oracle_seed0__plain_demos=1_flow_noise=0"] == \
        key["place-sphere_hinflow_oracle_seed0__plain_demos=1_flow_noise=8"]
    assert len(set(key.values())) == 2 * 2 * 2
    with pytest.raises(HinflowError, match="--only nope matches no cell"):
        exp.select(("nope",))


def test_one_root_when_no_data_field_varies(tmp_path):
    exp = load_experiment(_write(tmp_path, HEAD + '[grid]\nmethod = ["bc", "hinflow"]\nseed = [0]\n'))
    assert [c.name for c in exp.cells] == ["place-sphere_bc_seed0", "place-sphere_hinflow_seed0"]
    assert {c.config.root for c in exp.cells} == {Path("runs/t")}


def test_several_grids_give_the_union_of_their_cells_in_file_order(tmp_path):
    exp = load_experiment(_write(tmp_path, HEAD + """
[run]
task = "maniskill/place-sphere"
[[grid]]
seed = [0]
planner = ["oracle", "perturbed:lag:2:oracle", "perturbed:lag:4:oracle"]
[[grid]]
seed = [1, 2]
planner = ["perturbed:lag:4:oracle"]
"""))
    assert [c.name for c in exp.cells] == [
        "place-sphere_hinflow_oracle_seed0", "place-sphere_hinflow_oracle-lag2_seed0",
        "place-sphere_hinflow_oracle-lag4_seed0", "place-sphere_hinflow_oracle-lag4_seed1",
        "place-sphere_hinflow_oracle-lag4_seed2"]
    assert {c.config.root for c in exp.cells} == {Path("runs/t")}
    assert len({pretrain_key(c.config) for c in exp.cells}) == 3  # one pretraining per seed


@pytest.mark.parametrize("body, match", [
    ("[grid]\nseed = []\n", r"\[grid\] seed must be a non-empty list"),
    ("grid = [1]\n", r"\[\[grid\]\] a list of tables"),
    ("[[grid]]\nseed = [0]\n[[grid]]\nseed = [0, 1]\n", "two cells would share a name"),
    ("[run]\nseed = 1\n[[grid]]\ndemos = [1]\n[[grid]]\nseed = [0]\n", "seed in both"),
    ("[grid]\nnope = [1]\n", "unknown config field 'nope'"),
    ("[run]\nseed = 1\n[grid]\nseed = [0]\n", "seed in both"),
    ("[run]\nroot = 'x'\n", "root and tag follow from the file"),
    ("[grid]\nseed = ['x']\n", "expected a int"),
    ("jobs = 0\n", "`jobs` must be a whole number"),
    ("colour = 1\n", "unknown key"),
    ("[[variant]]\nname = 'A B'\n", "unique name"),
    ("[grid]\nflow_len = [8]\n[[variant]]\nname = 'a'\nflow_len = 16\n", "variant 'a' sets flow_len"),
    ("[run\n", "not a TOML file"),
])
def test_a_bad_experiment_file_is_refused_in_one_line_naming_it(tmp_path, body, match):
    path = _write(tmp_path, HEAD + body)
    with pytest.raises(HinflowError, match=match) as e:
        load_experiment(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_a_missing_name_or_file_is_refused(tmp_path):
    with pytest.raises(HinflowError, match="`name` must be given"):
        load_experiment(_write(tmp_path, 'root = "r"\nresults = "s"\n'))
    with pytest.raises(HinflowError, match="no such experiment file"):
        load_experiment(tmp_path / "none.toml")


def test_the_committed_experiment_files_load_with_the_cells_they_promise():
    cells = {p.stem: load_experiment(p).cells for p in sorted((REPO / "experiments").glob("*.toml"))}
    assert len(cells["main-maniskill"]) == len(cells["main-maniskill-paper"]) == 3 * 5 * 3
    assert len(cells["learned-planner-loop"]) == 2 * 3 * 2 and len(cells["oracle-flows"]) == 2 * 3 * 4
    assert len(cells["learned-planner-first-steps"]) == 2 * 3  # on the planner committed beside the file
    main = cells["main-maniskill"]
    assert {(c.config.preset, c.config.demos) for c in main} == {("cpu", 5)}
    assert {c.config.method for c in main} == {"bc", "atm-grid", "atm-seg", "online-vpt", "hinflow"}
    assert {c.config.preset for c in cells["main-maniskill-paper"]} == {"paper"}
    anatomy = cells["flow-anatomy"]  # perturbed flows: named by them, pretrained once per seed
    assert len(anatomy) == 10 + 3 * 2  # one seed on every row, three on the rows that bite
    assert len({pretrain_key(c.config) for c in anatomy if c.config.seed == 0}) == 1
    assert "place-sphere_hinflow_oracle-bias32_seed2" in {c.name for c in anatomy}
    assert {"place-sphere_hinflow_oracle-lag8_seed0", "place-sphere_hinflow_oracle-held8_seed2"} <= {c.name for c in anatomy}


def test_cells_side_by_side_wait_for_a_twins_pretraining_and_never_exceed_jobs(tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()
    cells = ["a0", "b0", "c0", "a1"]  # the letter is the cell, the digit its pretraining key

    def command(cell):  # a fake cell: records its start and end; the key's first one "pretrains" for a while
        key = cell[1]
        code = (f"import time, pathlib; m = pathlib.Path({str(marks)!r}); (m / 'start_{cell}').write_text(repr(time.time()));"
                f"first = not (m / 'pretrained_{key}').exists(); time.sleep(0.6 if first else 0.3);"
                f"first and (m / 'pretrained_{key}').touch(); time.sleep(0.2);"
                f"(m / 'end_{cell}').write_text(repr(time.time())); raise SystemExit(3 if {cell!r} == 'c0' else 0)")
        return [sys.executable, "-c", code]

    def may_start(cell, running):
        return not any(r[1] == cell[1] for r in running) or (marks / f"pretrained_{cell[1]}").exists()

    failed = side_by_side(cells, 2, command, may_start, lambda c: tmp_path / "logs" / f"{c}.log", poll_s=0.05,
                          say=lambda m: None)
    assert failed == ["c0"]  # a failing cell is reported, the others still run
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == sorted(f"{c}.log" for c in cells)
    start = {p.name[6:]: float(p.read_text()) for p in marks.glob("start_*")}
    end = {p.name[4:]: float(p.read_text()) for p in marks.glob("end_*")}
    assert set(start) == set(end) == set(cells)
    pretrained_0 = (marks / "pretrained_0").stat().st_mtime
    assert start["b0"] >= pretrained_0 - 0.05 and start["c0"] >= pretrained_0 - 0.05
    assert start["a1"] < start["b0"]  # another key's cell takes the free slot meanwhile
    spans = list(zip(start.values(), (end[k] for k in start)))
    for t0, _ in spans:
        assert sum(a <= t0 + 1e-6 and t0 < b for a, b in spans) <= 2


@pytest.mark.e2e
def test_a_tiny_experiment_runs_each_cell_once_pairs_its_start_with_its_end_and_reports(tmp_path, tiny_run_root,
                                                                                      capsys):
    import shutil
    import subprocess

    from conftest import copy_root

    root = copy_root(tiny_run_root, tmp_path / "root")  # the tiny preset's data and planner
    shutil.rmtree(root / "runs")
    path = _write(tmp_path, f"""name = "tiny"
root = "{root}"
results = "{tmp_path / 'cells'}"
report = "{tmp_path / 'report'}"
jobs = 2
[run]
preset = "tiny"
planner = "train"
collect_workers = 1
[grid]
method = ["bc", "hinflow"]
seed = [0]
""")
    t = time.time()
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "sweep", "--experiment", str(path), "--no-progress"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "2 cells done, 0 finished before, 0 failed" in r.stdout
    cells = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "cells").glob("*.json")}
    assert set(cells) == {"place-sphere_bc_seed0", "place-sphere_hinflow_seed0"}
    hf, bc = cells["place-sphere_hinflow_seed0"], cells["place-sphere_bc_seed0"]
    run = Path(hf["run"])
    assert (run / "eval_start" / "episodes.csv").exists() and hf["paired"]["episodes"] == 1
    assert hf["online_steps"] >= 40 and hf["curve"][0][0] == 0 and hf["curve"][-1][0] == hf["online_steps"]
    assert bc["outcomes_start"] == bc["outcomes_end"] and bc["curve"] == [] and bc["online_steps"] == 0
    for c in cells.values():
        assert c["machine"]["cpu"] and c["git"] and c["command"] == f"hinflow sweep --experiment {path} --only {c['cell']}"
        assert 0 < c["wall_s"] <= time.time() - t and c["attempts"] == 1
    assert (root / "logs" / "place-sphere_hinflow_seed0.log").exists()

    from hinflow.cli import parse
    from hinflow.pipeline.experiment import run_experiment

    exp = load_experiment(path)
    assert run_experiment(exp) == {"done": [], "skipped": sorted(cells), "failed": []}  # nothing is run again
    capsys.readouterr()
    parse(["sweep", "--experiment", str(path), "--list", "--only", "*bc*"]).run()
    assert capsys.readouterr().out.split() == ["finished", "place-sphere_bc_seed0"]
    parse(["report", str(path)]).run()
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert {c["method"] for c in report["cells"]} == {"bc", "hinflow"}
    assert (tmp_path / "report" / "figure.png").exists() and (tmp_path / "report" / "figure.svg").exists()
    assert "| HinFlow |" in (tmp_path / "report" / "table.md").read_text()


def _fake_cell(results, task, method, seed, start, end, online_steps=20_000):
    from hinflow.methods import get_method

    online = get_method(method).pipeline != "offline"
    cell = {"cell": f"{task.split('/')[-1]}_{method}_seed{seed}", "task": task, "method": method, "seed": seed,
            "variant": "", "success_start": start if online else end, "success_end": end,
            "curve": [[0, 0.1], [5100, 0.3], [online_steps, 0.9]] if online else [], "online_steps": online_steps * online,
            "paired": {"episodes": 50, "gained": 10, "lost": 2, "sign_test_p": 0.04}, "wall_s": 60.0, "git": "abc",
            "outcomes_start": {str(k): int(k < 50 * (start if online else end)) for k in range(50)},
            "outcomes_end": {str(k): int(k < 50 * end) for k in range(50)},
            "command": "hinflow sweep ...", "machine": {"cpu": "test CPU"}, "planner": None}
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{cell['cell']}.json").write_text(json.dumps(cell))


def test_the_report_tabulates_aggregates_and_checks_the_papers_targets_from_the_cells_alone(tmp_path):
    import numpy as np
    from scipy import stats

    from hinflow.pipeline.experiment_report import curve, experiment_report, iqm_with_ci

    path = _write(tmp_path, f'name = "fig"\nroot = "{tmp_path}/runs"\nresults = "{tmp_path}/cells"\n'
                            f'report = "{tmp_path}/out"\n[grid]\nmethod = ["bc", "hinflow"]\n')
    tasks = ("maniskill/place-sphere", "maniskill/poke-cube")
    for t, task in enumerate(tasks):
        for seed in range(3):
            _fake_cell(tmp_path / "cells", task, "bc", seed, 0.0, 0.2 + 0.02 * seed)
            _fake_cell(tmp_path / "cells", task, "hinflow", seed, 0.2, 0.5 + 0.1 * seed + 0.1 * t)
    experiment_report(load_experiment(path))
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["table"]["HinFlow"]["maniskill/poke-cube"]["mean"] == pytest.approx(0.7)
    hinflow_finals = [0.5, 0.6, 0.7, 0.6, 0.7, 0.8]
    agg = rep["aggregate_iqm"]["HinFlow"]
    assert agg["how"] == "rliable" and agg["runs"] == 6
    assert agg["iqm"] == pytest.approx(stats.trim_mean(hinflow_finals, 0.25))
    assert agg["ci95"][0] <= agg["iqm"] <= agg["ci95"][1] and agg["ci95"][1] - agg["ci95"][0] > 0
    goal = rep["targets"]["maniskill/place-sphere"]
    assert goal["strongest_baseline"] == "BC" and goal["baseline_end"] == pytest.approx(0.22)
    assert goal["over_start"] == pytest.approx(3.0) and goal["meets_2x_start"] and goal["meets_1_45x_baseline"]
    assert goal["above_start_every_seed"] and goal["above_every_baseline"]
    # HinFlow's end against BC's on the same env seeds, training seed by training seed; both succeed on a prefix
    # of the env seeds, so HinFlow gains the difference of their counts and loses none
    versus = goal["vs_strongest_baseline"]
    ends = {m: [sum(json.loads((tmp_path / "cells" / f"place-sphere_{m}_seed{s}.json").read_text())["outcomes_end"]
                    .values()) for s in range(3)] for m in ("bc", "hinflow")}
    assert versus["seeds"] == [0, 1, 2] and versus["episodes"] == 150 and versus["lost"] == 0
    assert versus["gained"] == sum(ends["hinflow"]) - sum(ends["bc"]) > 40 and versus["sign_test_p"] < 1e-9
    row = next(g for g in rep["groups"] if g["task"] == "maniskill/place-sphere" and g["label"] == "HinFlow")
    assert row["seeds"] == [0, 1, 2] and row["success_end"] == pytest.approx([0.5, 0.6, 0.7])
    assert row["pooled"]["episodes"] == 150 and row["pooled"]["success_before"] == pytest.approx(0.2)
    assert row["pooled"]["gained"] == (25 - 10) + (30 - 10) + (35 - 10) and row["pooled"]["lost"] == 0
    assert "outcomes_start" not in rep["cells"][0]
    table = (tmp_path / "out" / "table.md").read_text()
    assert "| HinFlow | 60 ± 8 % (n=3) | 70 ± 8 % (n=3) |" in table
    assert sum(line.startswith("| maniskill/") for line in table.splitlines()) == 6 + 2  # online cells, then targets
    assert "| maniskill/place-sphere | 20 → 60 % | BC 22 % | yes |" in table
    assert (tmp_path / "out" / "figure.svg").exists()
    # the curve runs from the paired start to the final evaluation, the online phase's own checks between
    cell = json.loads((tmp_path / "cells" / "place-sphere_hinflow_seed0.json").read_text())
    assert curve(cell) == [(0.0, 0.2), (5100.0, 0.3), (20000.0, 0.5)]
    # tasks with different numbers of runs: scipy's bootstrap, each task resampled on its own
    uneven = iqm_with_ci({"m": {"a": [0.1, 0.2, 0.3], "b": [0.9, 0.8]}}, reps=500)["m"]
    assert uneven["how"] == "scipy" and uneven["iqm"] == pytest.approx(stats.trim_mean([0.1, 0.2, 0.3, 0.9, 0.8], 0.25))
    assert uneven["ci95"][0] <= uneven["iqm"] <= uneven["ci95"][1]
    assert np.isfinite(uneven["ci95"]).all()
    # a task with a single run is in every resample as it is
    one = iqm_with_ci({"m": {"a": [0.1, 0.2, 0.3], "b": [0.9]}}, reps=500)["m"]
    assert one["iqm"] == pytest.approx(stats.trim_mean([0.1, 0.2, 0.3, 0.9], 0.25)) and one["runs"] == 4
    assert 0.1 - 1e-9 <= one["ci95"][0] <= one["iqm"] <= one["ci95"][1] <= 0.3 + 1e-9  # IQM of [.1,.1,.1,.9] to [.3,.3,.3,.9]


def test_the_aggregate_interval_is_the_same_in_every_report_of_the_same_cells():
    """rliable's stratified bootstrap resamples from numpy's global generator whatever random_state it is given; the
    report seeds that generator for the call and leaves it as it found it."""
    import numpy as np

    from hinflow.pipeline.experiment_report import iqm_with_ci

    scores = {"BC": {"a": [0.16, 0.18, 0.16], "b": [0.10, 0.28, 0.18], "c": [0.12, 0.14, 0.14]}}
    np.random.seed(1)
    first = iqm_with_ci(scores, reps=500)["BC"]["ci95"]
    after_first = np.random.random()
    np.random.seed(2)
    assert iqm_with_ci(scores, reps=500)["BC"]["ci95"] == first
    np.random.seed(1)
    iqm_with_ci(scores, reps=500)
    assert np.random.random() == after_first  # the caller's generator untouched


def test_the_report_refuses_a_results_folder_without_cells(tmp_path):
    from hinflow.pipeline.experiment_report import experiment_report

    path = _write(tmp_path, f'name = "x"\nroot = "r"\nresults = "{tmp_path}/none"\n')
    with pytest.raises(HinflowError, match="no cell summaries yet"):
        experiment_report(load_experiment(path))
    (tmp_path / "none").mkdir()
    (tmp_path / "none" / "bad.json").write_text('{"task": 1}')
    with pytest.raises(HinflowError, match="not a cell summary"):
        experiment_report(load_experiment(path))
