import subprocess
import sys

import imageio.v2 as imageio
import pytest


@pytest.mark.sim
def test_show_flows_writes_video_and_strip(tmp_path):
    out = tmp_path / "flows.mp4"
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "show-flows", "--task", "maniskill/poke-cube",
                        "--out", str(out), "--max-steps", "20", "--image-size", "64"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    frames = imageio.mimread(out, memtest=False)
    assert len(frames) == 21 and frames[0].shape == (256, 512, 3)  # 2 views x 4x upscale of 64 px
    assert imageio.imread(out.with_suffix(".png")).shape == (256, 512 * 6, 3)


@pytest.mark.sim
def test_place_sphere_env_prints_none_of_mani_skills_expected_warnings(tmp_path):
    """The light robot's re-registration and PlaceSphere's pose-less builders are on purpose; other warnings show."""
    code = ("import logging\n"
            "from hinflow.envs import make_env\n"
            "env = make_env('maniskill/place-sphere', image_size=64); env.reset(seed=0); env.close()\n"
            "from mani_skill.utils.logging_utils import logger\n"
            "logger.warning('No initial pose set for actor builder of x'); logger.warning('another warning shows')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "No initial pose set" not in r.stderr and "Overriding registered agent" not in r.stderr
    assert "another warning shows" in r.stderr


def test_unknown_task_is_one_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "show-flows", "--task", "nope", "--out", str(tmp_path / "x.mp4")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "unknown task 'nope'; valid tasks: " in r.stderr
    assert "maniskill/place-sphere" in r.stderr and "libero/place-butter" in r.stderr
    assert "Traceback" not in r.stderr



def _option_help(text: str) -> dict[str, str]:
    """--option -> its help text, from tyro's help output: an option line (name, metavar, two spaces, help), then
    deeply indented continuation lines; box borders, if the terminal has them, are ignored."""
    import re

    helps, current = {}, None
    for line in text.splitlines():
        body = line.replace("│", " ").rstrip()
        m = re.match(r" {1,4}(--[a-z][\w.-]*)(.*)", body)
        if m:
            current = m.group(1)
            parts = re.split(r"\s{2,}", m.group(2).strip(), maxsplit=1)
            helps[current] = parts[1] if len(parts) == 2 else ""
        elif current and re.match(r" {10,}\S", body):
            helps[current] += " " + body.strip()
        else:
            current = None
    return {opt: re.sub(r"\(default:.*", "", re.sub(r"\s+", " ", h)).strip() for opt, h in helps.items()}


def test_every_option_has_its_own_help_text(capsys):
    """tyro takes an option's help from the comment above its field when the field has none of its own, so a
    field without a comment can silently inherit its neighbour's text; that once gave --grad-clip the EMA's help."""
    from collections import defaultdict

    import tyro

    from hinflow.cli import COMMANDS

    checked = 0
    for name, command in COMMANDS.items():
        with pytest.raises(SystemExit):
            tyro.cli(command, args=["--help"], prog=f"hinflow {name}")
        owners = defaultdict(list)
        for opt, text in _option_help(capsys.readouterr().out).items():
            if len(text) > 25:  # short texts ("episodes", "paper: 64") may repeat on purpose
                owners[text].append(opt)
                checked += 1
        shared = {text[:60]: opts for text, opts in owners.items() if len(opts) > 1}
        assert not shared, f"hinflow {name}: options share one help text: {shared}"
    assert checked > 50  # the parser really read the option lines


def _help_pages(capsys):
    """(command, --help text) for every command and every diagnose probe."""
    import tyro

    from hinflow.cli import COMMANDS
    from hinflow.commands.diagnose import PROBES

    pages = []
    for name, command in COMMANDS.items():
        with pytest.raises(SystemExit):
            tyro.cli(command, args=["--help"], prog=f"hinflow {name}")
        pages.append((name, capsys.readouterr().out))
    for probe in PROBES:
        with pytest.raises(SystemExit):
            tyro.cli(COMMANDS["diagnose"], args=[probe, "--help"], prog="hinflow diagnose")
        pages.append((f"diagnose {probe}", capsys.readouterr().out))
    return pages


# Commands that draw no progress bar (they print a few lines, or JSON).
NO_BARS = {"dataset-info", "report", "diagnose", "export-agent", "planners", "ship-planner"}


def test_help_names_types_tasks_units_and_a_progress_switch(capsys):
    import re

    from hinflow.cli import COMMANDS
    from hinflow.tasks import TASKS

    pages = _help_pages(capsys)
    for name, text in pages:
        assert "{None}" not in text, f"hinflow {name}: an option prints as {{None}}|TYPE"
        assert "(default: None)" not in text, f"hinflow {name}: the default of an unset option prints as None"
        for opt, help_ in _option_help(text).items():
            if not opt.startswith("--no-"):
                assert help_, f"hinflow {name} {opt} has no help text"
        if "--task " in text or "--tasks " in text:  # the valid tasks are listed, not left to a failing run
            flat = re.sub(r"[\s│]+", " ", text)
            assert all(t in flat for t in TASKS), f"hinflow {name}: --task does not list the tasks"
    by_name = dict(pages)
    for name in COMMANDS:
        if name not in NO_BARS:
            assert "--no-progress" in by_name[name], f"hinflow {name} draws progress bars but has no --no-progress"
    assert "env steps between evaluations" in by_name["online"]
