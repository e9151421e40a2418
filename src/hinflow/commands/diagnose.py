"""diagnose: probes that say where the flows or the policy fall short on your task (`hinflow.diagnose`)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated, Union

import tyro

from hinflow.diagnose.flow_following import FlowFollowingConfig
from hinflow.diagnose.flow_gap import FlowGapConfig
from hinflow.diagnose.idm_error import IdmErrorConfig
from hinflow.diagnose.paired import PairedConfig
from hinflow.diagnose.release_probe import ReleaseProbeConfig
from hinflow.diagnose.rollout_stats import RolloutStatsConfig
from hinflow.diagnose.stages import StagesConfig

Probe = Union[
    Annotated[FlowGapConfig, tyro.conf.subcommand("flow-gap", description="Action error and flow length/aim: planner's flows vs the demo's achieved flows.")],
    Annotated[FlowFollowingConfig, tyro.conf.subcommand("flow-following", description="How far an online run's achieved flows are from what the planner asked, early vs late.")],
    Annotated[ReleaseProbeConfig, tyro.conf.subcommand("release-probe", description="PlaceSphere: counterfactual release/hold/lower flows at chosen steps; what the policy does with each.")],
    Annotated[StagesConfig, tyro.conf.subcommand("stages", description="PlaceSphere: the furthest stage each evaluation episode reached.")],
    Annotated[RolloutStatsConfig, tyro.conf.subcommand("rollout-stats", description="Gripper use, lowest TCP and target motion of an online run's rollouts (no simulator).")],
    Annotated[IdmErrorConfig, tyro.conf.subcommand("idm-error", description="Online VPT: its IDM's actions against the expert's on demos it was trained on and held-out ones.")],
    Annotated[PairedConfig, tyro.conf.subcommand("paired", description="Paired comparison of two `hinflow eval` outputs on the same seeds (sign test).")],
]


PROBES = ("flow-gap", "flow-following", "release-probe", "stages", "rollout-stats", "idm-error", "paired")


@dataclass
class Diagnose:
    """Diagnostic probes (read only; nothing feeds training): `hinflow diagnose <probe> --help`."""

    probe: tyro.conf.OmitSubcommandPrefixes[Probe]

    def run(self) -> None:
        from hinflow.diagnose import flow_following, flow_gap, idm_error, paired, release_probe, rollout_stats, stages

        fn = {FlowGapConfig: flow_gap.flow_gap, FlowFollowingConfig: flow_following.flow_following,
              ReleaseProbeConfig: release_probe.release_probe, StagesConfig: stages.stages,
              RolloutStatsConfig: rollout_stats.rollout_stats, IdmErrorConfig: idm_error.idm_error,
              PairedConfig: paired.paired}[type(self.probe)]
        result = fn(self.probe)
        summary = {k: v for k, v in result.items()
                   if k not in ("episodes", "rows", "per_episode", "results", "runs", "idms")}
        if "results" in result:  # stages: the counts per policy
            summary["counts"] = {r["policy"]: r["counts"] for r in result["results"]}
        if "idms" in result:  # idm-error: the headline errors per IDM and demo folder
            summary["errors"] = {i: {f: {k: r[k] for k in ("mse", "mse_best_constant", "gripper_sign_agreement")}
                                     for f, r in per.items()} for i, per in result["idms"].items()}
        print(json.dumps(summary, indent=2))
