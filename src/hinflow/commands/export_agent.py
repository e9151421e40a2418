"""export-agent: a policy checkpoint and its planner -> a deployable agent folder (config.json + model.safetensors)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hinflow.options import MaybePath


@dataclass
class ExportAgent:
    """Save a trained policy and its planner as one agent folder that loads with HinFlowAgent.from_pretrained."""

    policy: Path  # a policy checkpoint (pretrain's or online's policy.pt)
    out: Path  # new folder for config.json and model.safetensors
    planner: MaybePath = None  # default: the planner the policy checkpoint records

    def run(self) -> None:
        from hinflow.agent import HinFlowAgent
        from hinflow.runlog import check_new_out

        check_new_out(self.out, "agent")  # before loading anything
        agent = HinFlowAgent.from_checkpoint(self.policy, self.planner)
        print(f"{agent.save_pretrained(self.out)}: {agent.meta['method']} agent for {agent.meta['task']}")
