"""Methods as data: what differs between HinFlow and the offline baselines is a handful of fields."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from hinflow.errors import HinflowError

MethodName = Literal["hinflow", "atm-seg", "atm-grid", "bc", "online-vpt"]
PretrainMethod = Literal["hinflow", "atm-seg", "atm-grid", "bc"]  # those that pretrain by BC on the demos


@dataclass(frozen=True)
class Method:
    name: str
    use_flows: bool  # False: plain BC (flows zeroed in training and acting)
    third_query: str  # "seg": task-centric points on the third-person view; "grid": the fixed grid
    train_flows: str  # "gt": flows from the dataset (tracker); "planner": the planner's predictions; "none"
    flow_len: int
    frame_stack: int
    pipeline: str = "offline"  # "offline": BC on demos; "hinflow": + online hindsight; "online-vpt": IDM + videos
    paper_frame_stack: int = 2  # what the paper used (the CPU default keeps 2 for every method: cost)
    title: str = ""  # as the paper's figures name it


METHODS = {
    m.name: m
    for m in [
        Method("hinflow", True, "seg", "gt", flow_len=8, frame_stack=2, pipeline="hinflow", title="HinFlow"),
        Method("atm-seg", True, "seg", "gt", flow_len=16, frame_stack=2, paper_frame_stack=10, title="ATM (seg)"),
        Method("atm-grid", True, "grid", "planner", flow_len=16, frame_stack=2, paper_frame_stack=10,
               title="ATM (grid)"),
        Method("bc", False, "seg", "none", flow_len=16, frame_stack=2, paper_frame_stack=10, title="BC"),
        Method("online-vpt", False, "seg", "none", flow_len=16, frame_stack=2, pipeline="online-vpt",
               title="Online VPT"),
    ]
}


assert tuple(METHODS) == get_args(MethodName), "MethodName must list the registered methods"


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise HinflowError(f"unknown method {name!r}; valid methods: {', '.join(METHODS)}")
    return METHODS[name]
