"""The README and docs/ say only what is true of the code: links resolve, every documented command parses, the
CLI reference is current, the README's quickstart runs, and no label of how the work was done is left."""
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = sorted((ROOT / "docs").rglob("*.md"))
PAGES = [ROOT / "README.md", *DOCS]


def _tracked_text_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    files = []
    for name in out:
        p = ROOT / name
        if p.suffix.lower() in {".png", ".jpg", ".jpeg", ".mp4", ".h5", ".pt", ".gif"} or not p.is_file():
            continue
        try:
            files.append((p, p.read_text()))
        except UnicodeDecodeError:
            continue
    return files


# Built from pieces so that this file does not match itself.
_WORK_LABELS = [re.compile(p) for p in (r"\b[Ss]" + r"ession[ -]?\d", r"\b[Ss]" + r"essions? \d", r"runs/s\d+(sweep)?\b",
                                        r"\bwork" + r" period", r"\b[Ss]" + r"ession\b(?!\")")]


def test_no_work_period_labels_or_private_run_folders_anywhere():
    """README, docs, code, tests, scripts, benchmarks and their JSON name experiments, never when work was done."""
    found = []
    for path, text in _tracked_text_files():
        for i, line in enumerate(text.splitlines(), 1):
            line = re.sub(r'scope="\w+"', "", line)  # a pytest fixture's scope argument, not a label
            if any(p.search(line) for p in _WORK_LABELS):
                found.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()[:120]}")
    assert not found, "\n".join(found[:20])


def test_readme_is_a_landing_page():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    first_block = text.split("```bash", 1)[1].split("```", 1)[0]
    assert [ln.split()[:2] for ln in first_block.strip().splitlines()] == [["make", "demo"], ["make", "test"]]


def _links(page: Path):
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        if not target.startswith(("http://", "https://", "mailto:")):
            yield target


def test_every_relative_link_and_image_resolves():
    broken = []
    for page in PAGES:
        for target in _links(page):
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
            elif anchor and dest.suffix == ".md":
                slugs = {_slug(h) for h in re.findall(r"^#+ (.+)$", dest.read_text(), re.M)}
                if anchor not in slugs:
                    broken.append(f"{page.relative_to(ROOT)} -> {target} (no such heading)")
    assert not broken, "\n".join(broken)


def _slug(heading: str) -> str:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    s = re.sub(r"[`*]", "", heading.strip().lower())
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def test_docs_index_links_every_page():
    index = ROOT / "docs" / "index.md"
    linked = {(index.parent / t.partition("#")[0]).resolve() for t in _links(index)}
    missing = [str(p.relative_to(ROOT)) for p in DOCS if p != index and p.resolve() not in linked]
    assert not missing, f"docs/index.md does not link: {missing}"


def test_every_experiment_page_has_its_parts():
    for page in sorted((ROOT / "docs" / "experiments").glob("*.md")):
        assert re.match(r"\d{4}-\d{2}-\d{2}-[a-z0-9-]+\.md$", page.name), page.name
        text = page.read_text()
        for part in ("**Question.**", "**Machine.**", "**Commands", "## Result", "## Conclusion"):
            assert part in text, f"{page.name} lacks {part}"
        assert re.search(r"\bgit [0-9a-f]{7}", text), f"{page.name} names no git SHA"


def test_cli_reference_is_generated_from_the_current_commands():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "cli_reference.py"), "--check"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def _documented_commands() -> list[tuple[str, str]]:
    """Every `hinflow ...` line in a bash block of the README and docs, continuation lines joined."""
    out = []
    for page in PAGES:
        for block in re.findall(r"```bash\n(.*?)```", page.read_text(), re.S):
            for cmd in block.replace("\\\n", " ").splitlines():
                cmd = cmd.split(" #")[0].strip()
                if cmd.startswith("hinflow "):
                    out.append((page.name, cmd))
    return out


def test_every_documented_command_parses():
    """Each documented command line is valid for its command (options exist, values fit); `...` lines elide
    required options, so only their command and the options shown are checked."""
    import tyro

    from hinflow.cli import COMMANDS

    assert len(_documented_commands()) >= 25
    bad = []
    for page, cmd in _documented_commands():
        argv = shlex.split(cmd)[1:]
        elided = "..." in argv
        try:
            if elided:  # check the command and each option shown against its --help
                help_text = _help(argv[: argv.index("...")])
                for opt in [a for a in argv[argv.index("...") + 1:] if a.startswith("--")]:
                    assert opt in help_text, f"{opt} not an option"
            else:
                with open(os.devnull, "w") as null, _redirect_stderr(null):
                    tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="hinflow", args=argv)
        except (SystemExit, AssertionError) as e:
            bad.append(f"{page}: {cmd} ({e})")
    assert not bad, "\n".join(bad)


def _redirect_stderr(f):
    import contextlib

    return contextlib.redirect_stderr(f)


def _help(argv: list[str]) -> str:
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from cli_reference import help_text
    finally:
        sys.path.pop(0)
    return help_text(argv)


@pytest.mark.e2e
def test_readme_quickstart_runs_at_tiny_size(tmp_path, tiny_run_root):
    """The README's Python snippet, then its CLI quickstart at tiny size in the same folder (the sweep line is
    only parsed, above: it would repeat the runs nine times). It starts from the shared root, whose fixture ran
    the same tiny HinFlow run through every stage from an empty folder: the snippet reuses it."""
    from conftest import copy_root

    copy_root(tiny_run_root, tmp_path / "runs")
    text = (ROOT / "README.md").read_text()
    snippet = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert 'preset="tiny"' in snippet
    snippet = snippet.replace('root=Path("runs/api")', 'root=Path("runs")').replace("runs/api/", "runs/")
    (tmp_path / "snippet.py").write_text(snippet)
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    r = subprocess.run([sys.executable, "snippet.py"], cwd=tmp_path, capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "final success:" in r.stdout and "seed 123 succeeded:" in r.stdout
    quick = re.search(r"## Quickstart\n\n```bash\n(.*?)```", text, re.S).group(1).replace("\\\n", " ")
    hinflow = str(Path(sys.executable).parent / "hinflow")
    ran = 0
    for line in quick.splitlines():
        cmd = line.split(" #")[0].strip()
        if not cmd or cmd.startswith("hinflow sweep"):
            continue
        cmd = cmd.replace("--episodes 50", "--episodes 1")
        if cmd.startswith("hinflow run"):
            cmd += " --preset tiny"
        if cmd.startswith("hinflow diagnose flow-gap"):
            cmd += " --episodes 1"
        r = subprocess.run([hinflow, *shlex.split(cmd)[1:]], cwd=tmp_path, capture_output=True, text=True,
                           timeout=900, env=env)
        assert r.returncode == 0, f"{cmd}\n{r.stderr[-3000:]}"
        ran += 1
    assert ran == 5
    assert (tmp_path / "runs" / "runs" / "place-sphere" / "atm-seg_seed0" / "summary.json").exists()
