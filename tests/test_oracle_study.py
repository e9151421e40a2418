"""The oracle-flow study's scheduler (benchmarks/oracle_flows.py run --jobs): cells side by side, a seed pretrained
once."""
import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _study():
    sys.path.insert(0, str(BENCH))  # the script imports its neighbour _common
    spec = importlib.util.spec_from_file_location("oracle_flows", BENCH / "oracle_flows.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_seeds_later_cells_wait_for_its_pretraining_and_no_more_than_jobs_run_at_once(tmp_path):
    study = _study()
    marks = tmp_path / "marks"
    marks.mkdir()

    def command(cell):  # a fake cell: records its start and end; the seed's first one "pretrains" for a while
        noise, seed = cell
        code = (f"import time, pathlib; m = pathlib.Path({str(marks)!r}); t = time.time();"
                f"(m / 'start_{noise:g}_{seed}').write_text(repr(t));"
                f"first = not (m / 'pretrained_{seed}').exists(); time.sleep(0.6 if first else 0.3);"
                f"first and (m / 'pretrained_{seed}').touch(); time.sleep(0.2);"
                f"(m / 'end_{noise:g}_{seed}').write_text(repr(time.time()));"
                f"raise SystemExit(3 if {noise} == 24 else 0)")
        return [sys.executable, "-c", code]

    cells = [(8.0, 0), (16.0, 0), (24.0, 0), (8.0, 1)]
    failed = study.run_side_by_side(cells, 2, command, lambda s: (marks / f"pretrained_{s}").exists(),
                                    tmp_path / "logs", poll_s=0.05)

    assert failed == [(24.0, 0)]  # a failing cell is reported, the others still run
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == sorted(f"noise{n:g}_seed{s}.log" for n, s in cells)
    start = {p.name[6:]: float(p.read_text()) for p in marks.glob("start_*")}
    end = {p.name[4:]: float(p.read_text()) for p in marks.glob("end_*")}
    assert set(start) == set(end) == {"8_0", "16_0", "24_0", "8_1"}
    pretrained_0 = (marks / "pretrained_0").stat().st_mtime
    assert start["16_0"] >= pretrained_0 - 0.05 and start["24_0"] >= pretrained_0 - 0.05
    assert start["8_1"] < start["16_0"]  # another seed's cell takes the free slot while seed 0 pretrains
    spans = [(start[k], end[k]) for k in start]
    for t0, _ in spans:  # at no cell's start were more than `jobs` cells running
        assert sum(a <= t0 + 1e-6 and t0 < b for a, b in spans) <= 2


def test_a_cell_records_its_command_as_typed_from_the_repository_root_even_when_started_by_absolute_path(monkeypatch):
    _study()  # puts benchmarks/ on the path, as running a script there does
    import _common

    monkeypatch.setattr(sys, "argv", [str(BENCH / "oracle_flows.py"), "run", "--noise", "8", "--seeds", "0"])
    assert _common.command() == "python benchmarks/oracle_flows.py run --noise 8 --seeds 0"
    monkeypatch.setattr(sys, "argv", ["benchmarks/oracle_flows.py", "summary"])  # started from the root
    assert _common.command() == "python benchmarks/oracle_flows.py summary"
