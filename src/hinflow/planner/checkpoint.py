"""Where a planner comes from: a planner folder (config.json + model.safetensors: a shipped planner, or any folder
of that layout), a `planner.pt` written by train-planner, the word `oracle` (the oracle planner of the env it
will plan in), a hybrid of the oracle and a learned planner (`hybrid:KIND:K:PATH`, hinflow.planner.hybrid), or
either of those bent the ways learned planners err (`perturbed:KIND:SIZE:PLANNER`, hinflow.planner.perturbed)."""
from __future__ import annotations

from hinflow.errors import HinflowError
from hinflow.planner.folder import is_planner_folder, load_planner_folder, read_planner_config
from hinflow.planner.hybrid import HybridPlanner, is_hybrid, parse_hybrid
from hinflow.planner.oracle import OraclePlanner, is_oracle
from hinflow.planner.perturbed import PerturbedPlanner, is_perturbed, parse_perturbed
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
from hinflow.runlog import load_checkpoint


def load_planner(path, env=None):
    """The planner, in eval mode. `path` = "oracle": the oracle planner (hinflow.planner.oracle) over `env`;
    "hybrid:...": the oracle with a learned planner's flows where the spec says (hinflow.planner.hybrid)."""
    if is_oracle(path):
        if env is None:
            raise HinflowError("the oracle planner plans in a live simulator: it is built beside an env (hinflow eval, "
                               "online or run with --planner oracle), not from a file")
        return OraclePlanner(env)
    if is_perturbed(path):
        kind, size, inner = parse_perturbed(path)
        return PerturbedPlanner(load_planner(inner, env), kind, size)
    if is_hybrid(path):
        kind, k, learned = parse_hybrid(path)
        if env is None:
            raise HinflowError(f"{path}: a hybrid planner plans in a live simulator: it is built beside an env")
        from hinflow.tasks import task_index

        return HybridPlanner(env, load_planner(learned), kind, k, task_index(env.spec_.name))
    if is_planner_folder(path):
        return load_planner_folder(path)
    ckpt = load_checkpoint(path, "planner")
    model = TrackTransformer(PlannerConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()


def planner_config(path) -> dict:
    """A planner's record without building it, for a folder or a planner.pt alike: {"model": its config,
    "tasks": the tasks whose videos it was trained on (None where a planner.pt predates the record),
    "env_ids": their env ids where recorded}."""
    if is_planner_folder(path):
        return read_planner_config(path)
    ckpt = load_checkpoint(path, "planner")
    tasks = ckpt.get("tasks")
    return {"model": ckpt["config"], "tasks": tasks,
            "env_ids": {t: ckpt["env_id"] for t in tasks or [] if "env_id" in ckpt}}


def check_planner_spec(path) -> None:
    """Load what of a planner argument can be loaded without an env (its files), so a bad one fails here, in one
    line, and not inside a worker process."""
    if is_oracle(path):
        return
    if is_perturbed(path):
        return check_planner_spec(parse_perturbed(path)[2])
    if is_hybrid(path):
        return check_planner_spec(parse_hybrid(path)[2])
    load_planner(path)
