"""Layers import one way: core <- library <- training <- pipeline <- cli (scripts/import_layers.py)."""
import importlib.util
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "import_layers.py"


def test_no_lower_layer_imports_a_higher_one():
    r = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "library" in r.stdout and "imports between hinflow modules" in r.stdout


def test_the_check_finds_an_upward_import_and_an_unplaced_module(tmp_path, monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location("import_layers", SCRIPT)
    layers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(layers)
    pkg = tmp_path / "hinflow"
    (pkg / "envs").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "envs" / "__init__.py").write_text("")
    (pkg / "envs" / "bad.py").write_text("def f():\n    from hinflow.pipeline.run import run\n")
    (pkg / "stray.py").write_text("")
    monkeypatch.setattr(layers, "SRC", tmp_path)
    assert layers.main() == 1
    err = capsys.readouterr().err
    assert "hinflow.envs.bad (library) imports hinflow.pipeline.run (pipeline)" in err
    assert "unplaced module" in err and "hinflow.stray" in err
