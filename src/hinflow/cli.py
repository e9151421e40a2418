"""`hinflow` command line: one subcommand per stage of the paper; each is a thin wrapper over a library call."""
from __future__ import annotations

import sys

import tyro

from hinflow.errors import HinflowError

from hinflow.commands.collect import Collect
from hinflow.commands.dataset_info import DatasetInfo
from hinflow.commands.diagnose import Diagnose
from hinflow.commands.export_agent import ExportAgent
from hinflow.commands.import_videos import ImportVideos
from hinflow.commands.interop import Export, Import
from hinflow.commands.planners import Planners, ShipPlanner
from hinflow.commands.show_flows import ShowFlows
from hinflow.commands.sweep import Report, Sweep
from hinflow.commands.train import Eval, Online, OnlineVPT, Pretrain, Run, TrainPlanner


COMMANDS = {
    "collect": Collect, "import-videos": ImportVideos, "dataset-info": DatasetInfo, "show-flows": ShowFlows,
    "train-planner": TrainPlanner, "pretrain": Pretrain, "online": Online, "online-vpt": OnlineVPT, "eval": Eval, "run": Run,
    "export-agent": ExportAgent, "export": Export, "import": Import, "sweep": Sweep, "report": Report, "diagnose": Diagnose,
    "planners": Planners, "ship-planner": ShipPlanner,
}


def parse(argv: list[str] | None = None):
    """The command object for `argv`. tyro reports a bad option in a multi-line box; that becomes one line here
    (`hinflow: error: ...`), like every other error, with `--help` as the place to look."""
    import contextlib
    import io
    import re

    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="hinflow", description=__doc__, args=argv)
    except SystemExit as e:
        text = captured.getvalue()
        if e.code in (0, None) or not text.strip():
            sys.stderr.write(text)
            raise
        # rich draws a box on a terminal (its title in the top border) and plain sections elsewhere (the title
        # first); either way the section after the title is the message, and later ones repeat the help
        raw = [ln.strip() for ln in text.splitlines()]
        boxed = any(ln.startswith("╭") for ln in raw)
        sections, current = [], []
        for ln in raw:
            row = re.sub(r"^[│┃|]\s*|\s*[│┃|]$", "", ln).strip()
            if not row or ln.startswith(("╭", "╰")) or set(row) <= set("─━-"):  # a border, rule or blank line
                if current:
                    sections.append(current)
                current = []
            else:
                current.append(row)
        if current:
            sections.append(current)
        body = sections if boxed else sections[1:] or sections
        what = re.sub(r"\s+", " ", " ".join(body[0])).strip() if body else text.strip()
        command = next((a for a in (argv if argv is not None else sys.argv[1:]) if a in COMMANDS), None)
        where = f"hinflow {command} --help" if command else "hinflow --help"
        print(f"hinflow: error: {what} (see {where})", file=sys.stderr)
        raise SystemExit(2) from None


def main() -> None:
    from hinflow.resume import catch_interrupts

    catch_interrupts()
    try:  # options are checked while parsing (the configs' __post_init__), before any work or folder is made
        cmd = parse()
        cmd.run()
    except HinflowError as e:
        print(f"hinflow: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt as e:
        from tqdm import tqdm

        from hinflow.resume import Interrupted

        for bar in list(getattr(tqdm, "_instances", [])):  # their last redraw would otherwise follow this line
            bar.close()
        if isinstance(e, Interrupted):  # a stage that knows where it stopped
            print(f"\nhinflow: {e.message}", file=sys.stderr)
        else:
            print("\nhinflow: interrupted; what was written is kept (checkpoints and episode files are written "
                  "atomically): collect, train-planner, pretrain and online continue with --resume, hinflow run "
                  "reuses finished stages and resumes interrupted ones", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
