"""`hinflow` command line: one subcommand per stage of the paper; each is a thin wrapper over a library call."""
from __future__ import annotations

import sys

import tyro

from hinflow.errors import HinflowError

from hinflow.commands.collect import Collect
from hinflow.commands.dataset_info import DatasetInfo
from hinflow.commands.diagnose import Diagnose
from hinflow.commands.import_videos import ImportVideos
from hinflow.commands.show_flows import ShowFlows
from hinflow.commands.sweep import Report, Sweep
from hinflow.commands.train import Eval, Online, OnlineVPT, Pretrain, Run, TrainPlanner


COMMANDS = {
    "collect": Collect, "import-videos": ImportVideos, "dataset-info": DatasetInfo, "show-flows": ShowFlows,
    "train-planner": TrainPlanner, "pretrain": Pretrain, "online": Online, "online-vpt": OnlineVPT, "eval": Eval, "run": Run,
    "sweep": Sweep, "report": Report, "diagnose": Diagnose,
}


def main() -> None:
    try:  # options are checked while parsing (the configs' __post_init__), before any work or folder is made
        cmd = tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="hinflow", description=__doc__)
        cmd.run()
    except HinflowError as e:
        print(f"hinflow: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print("hinflow: interrupted; what was written is kept (checkpoints and episode files are written atomically): "
              "collect and online continue with --resume, hinflow run reuses finished stages", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
