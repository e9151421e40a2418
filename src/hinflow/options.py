"""Option types for the configs' command-line help (tyro reads the annotations; at run time they are plain types).

An option whose default is "decided elsewhere" (the preset's, the method's, the task's) is None in its config;
tyro would print it as `{None}|INT ... (default: None)`. These print as `INT` and leave the default to the
option's own help text, which says what None means.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro

from hinflow.tasks import TASKS


def _hint(default: str) -> str:
    return "" if default == "None" else f"(default: {default})"


MaybeInt = Annotated[int | None, tyro.conf.arg(metavar="INT", help_behavior_hint=_hint)]
MaybeFloat = Annotated[float | None, tyro.conf.arg(metavar="FLOAT", help_behavior_hint=_hint)]
MaybePath = Annotated[Path | None, tyro.conf.arg(metavar="PATH", help_behavior_hint=_hint)]
MaybeStr = Annotated[str | None, tyro.conf.arg(metavar="STR", help_behavior_hint=_hint)]


def task_names() -> str:
    return ", ".join(TASKS)


TaskName = Annotated[str, tyro.conf.arg(metavar="TASK", help=f"a registered task: {task_names()} (or an alias; "
                                                            f"docs/tasks.md)")]
TaskNames = Annotated[tuple[str, ...], tyro.conf.arg(metavar="TASK [TASK ...]", help=f"registered tasks: {task_names()} "
                                                                               f"(or aliases; docs/tasks.md)")]
