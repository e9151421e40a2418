"""`hinflow run`: every stage of one experiment, skipping stages whose outputs exist.

    collect videos + demos (shared per task) -> train planner (shared per task) -> pretrain (per run)
    -> online (HinFlow) -> final evaluation -> summary.json
Online VPT replaces pretrain + online with its own stage (IDM on demos, BC on pseudo-labelled videos, online
refits). Layout: <root>/data/<task>/{videos,demos}, <root>/planner/<task>/,
<root>/runs/<task>/<method>_seed<seed>[__<tag>]/.
"""
from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

import tyro

from hinflow.agent import HinFlowAgent
from hinflow.compute import Device, Precision, threads_for
from hinflow.data.collect import check_point_sets, check_task_variant, collect
from hinflow.data.hdf5 import episode_files
from hinflow.errors import HinflowError, check_at_least, check_positive, check_within
from hinflow.eval.rollouts import evaluate
from hinflow.experts import check_state_expert
from hinflow.methods import MethodName, get_method
from hinflow.options import MaybeFloat, MaybeInt, MaybePath, TaskName
from hinflow.planner.checkpoint import planner_config
from hinflow.planner.folder import WEIGHTS_FILE, fit_problems, is_planner_folder, read_planner_config, sha256
from hinflow.planner.hybrid import hybrid_spec, is_hybrid, parse_hybrid
from hinflow.planner.oracle import ORACLE
from hinflow.planner.perturbed import is_perturbed, parse_perturbed, perturbed_spec
from hinflow.planner.shipped import shipped_folder, shipped_for
from hinflow.planner.track_transformer import PlannerConfig
from hinflow.policy.configuration import PolicyConfig
from hinflow.resume import STATE_FILE, check_resume_config
from hinflow.runlog import config_differences, read_config
from hinflow.tasks import get_task
from hinflow.tracking.factory import TrackerName
from hinflow.train.online import OnlineConfig, online
from hinflow.train.online_vpt import OnlineVPTConfig, online_vpt
from hinflow.train.planner import RESUME_MAY_DIFFER as PLANNER_MAY_DIFFER
from hinflow.train.planner import TrainPlannerConfig, train_planner
from hinflow.train.pretrain import RESUME_MAY_DIFFER as PRETRAIN_MAY_DIFFER
from hinflow.train.pretrain import PretrainConfig, pretrain


@dataclass
class RunConfig:
    task: TaskName = "maniskill/place-sphere"
    method: MethodName = "hinflow"  # the method run (docs/usage.md)
    seed: int = 0  # training seed of every stage (the data and the planner are shared by all seeds)
    root: Path = Path("runs")  # data/, planner/ and runs/ of every task and method go here
    # the budget: "cpu" (= "default") is sized for a 2-core CPU within the hour; "paper" has the paper's sizes and
    # schedule (a GPU); "demo" is a few-minute version; "tiny" is for tests (docs/usage.md)
    preset: Literal["default", "cpu", "paper", "demo", "tiny"] = "default"
    # Overrides of the preset's budget; each one unset is the preset's.
    videos: MaybeInt = None  # action-free videos collected for the planner (default: the preset's)
    demos: MaybeInt = None  # action-labelled demos for the policy (default: the preset's)
    planner_steps: MaybeInt = None  # planner updates (default: the preset's)
    pretrain_steps: MaybeInt = None  # behaviour-cloning updates (default: the preset's)
    online_steps: MaybeInt = None  # env steps of the online phase (default: the preset's)
    utd: MaybeFloat = None  # online policy updates per env step (default: the preset's)
    # episodes of the final evaluation, env seeds 0, 1, ... (default: the preset's)
    eval_episodes: MaybeInt = None
    # env steps between evaluations during the online phase (default: the preset's)
    online_eval_every: MaybeInt = None
    # episodes of each evaluation during the online phase (default: the preset's)
    online_eval_episodes: MaybeInt = None
    # Every online and evaluation episode stops here instead of at the task's horizon (default: the preset's; only
    # the tiny preset, for tests, sets one: its numbers are no result anyway).
    episode_steps: MaybeInt = None
    # stages to redo although their outputs exist (the planner is shared by the task's runs; later stages of this
    # run are redone with it)
    retrain: Annotated[tuple[Literal["planner", "pretrain", "online"], ...],
                       tyro.conf.arg(help_behavior_hint=lambda d: "(default: none)")] = ()
    # the flows the policy acts on: "shipped", the task's shipped planner (models/planners/<task>/, listed by
    # `hinflow planners`) where it fits this run's planner settings, else one trained as with "train"; "train"
    # (or "learned"), one trained on the task's videos in <root>/planner/<task>/ (videos collected first); "oracle",
    # the scripted expert run ahead from each state in a copy of the simulator (hinflow.planner.oracle: no videos,
    # no planner; its runs go to <method>_oracle_seed<k>); "hybrid:KIND:K[:PATH]", oracle flows except within K
    # steps of the expert's gripper events, where the learned planner's are used (KIND learned-at-events), or the
    # converse (oracle-at-events); the learned part is PATH or the task's shipped planner (hinflow.planner.hybrid;
    # runs go to <method>_<KIND><K>_seed<k>); "perturbed:KIND:SIZE:PLANNER", the oracle or a hybrid bent the ways
    # learned planners err (KIND lag, bias, walk, held or blur: hinflow.planner.perturbed; runs go to
    # <method>_<planner's>-<KIND><SIZE>_seed<k>); or a planner folder or planner.pt of this task
    planner: str = "shipped"
    tracker: TrackerName = "gt"  # relabels online rollouts (the planner's videos are labelled in simulation)
    tracker_checkpoint: MaybePath = None  # CoTracker3 checkpoint file for --tracker cotracker
    # The paper's flow-perturbation study: the planner's flows bent by Gaussian noise of this many pixels (at 128 px)
    # in the online phase and the final evaluation, never in the hindsight labels (`hinflow sweep --grid
    # flow_noise=0,8,16,24`). 0 = off.
    flow_noise: float = 0.0
    flow_len: MaybeInt = None  # future flow steps the policy reads (default: the method's)
    # HinFlow online: a weight average that acts, is evaluated and exported (default: the preset's)
    ema_decay: MaybeFloat = None
    # HinFlow online: share of each batch from the demos, 0 = uniform (default: the preset's)
    demo_fraction: MaybeFloat = None
    # HinFlow online: episodes stepped in worker processes while the learner updates (default: the preset's)
    env_workers: MaybeInt = None
    # query-point draws stored per demo step (collect --point-sets); rollouts follow (default: the preset's)
    point_sets: MaybeInt = None
    # updates between the planner's and pretraining's training-state checkpoints (default: the preset's)
    checkpoint_every: MaybeInt = None
    eval_workers: int = 2  # processes for the final evaluation (one per core here)
    collect_workers: int = 2  # expert processes collecting a task's videos and demos (one per core here)
    tag: str = ""  # appended to the run folder name (sweeps over config fields)
    threads: int = 0  # torch threads of the learner; 0 = the cores free when the run starts
    device: Device = "auto"  # where every stage trains and acts in-process (auto: CUDA when present)
    precision: Precision = "auto"  # bf16 autocast over fp32 weights; auto: bf16 only where measured faster
    progress: bool = True  # progress bars of every stage on stderr
    # "pretrain": stop once the policy is pretrained (data, planner and pretraining only; no summary.json): an
    # experiment evaluates its start then, before the online phase
    until: Literal["end", "pretrain"] = "end"
    policy: PolicyConfig = field(default_factory=PolicyConfig)  # the CPU presets' policy ("paper": its own)

    def __post_init__(self) -> None:
        check_at_least(self, 1, "videos", "demos", "planner_steps", "pretrain_steps", "online_steps", "eval_episodes",
                       "online_eval_every", "online_eval_episodes", "point_sets", "collect_workers", "flow_len",
                       "checkpoint_every", "episode_steps")
        check_at_least(self, 0, "env_workers", "eval_workers", "threads", "flow_noise")
        check_positive(self, "utd")
        check_within(self, "ema_decay", 0, 1, high_open=True)
        check_within(self, "demo_fraction", 0, 1)
        inner = parse_perturbed(self.planner)[2] if is_perturbed(self.planner) else self.planner
        if is_perturbed(self.planner) and inner != "oracle" and not is_hybrid(inner):
            raise HinflowError(f"--planner {self.planner}: perturbed flows bend oracle or hybrid flows")
        if is_hybrid(inner):
            learned = parse_hybrid(inner, need_path=False)[2]
            if learned and not Path(learned).exists():
                raise HinflowError(f"--planner {self.planner}: no such learned planner {learned}")
        elif (not is_perturbed(self.planner) and self.planner not in PLANNER_CHOICES
              and not Path(self.planner).exists()):  # a sweep's --grid gives text
            raise HinflowError(f"--planner {self.planner}: expected {', '.join(PLANNER_CHOICES)}, or a planner folder "
                               f"or planner.pt (no such path)")
        if self.planner == "shipped" and self.planner_steps is not None:
            raise HinflowError("--planner-steps sizes a planner training: add --planner train (the shipped planner "
                               "is trained already)")


PLANNER_CHOICES = ("shipped", "train", "learned", "oracle")


_CPU_MODELS = dict(models="cpu", planner_batch=32, planner_lr=5e-4, policy_batch=32, seed_steps=0, online_lr=2e-4)
_SMALL_MODELS = dict(_CPU_MODELS, models="small")  # the 64 px planner: seconds-long tests

PRESETS = {
    # CPU default, sized by measurement for a 2-core machine (docs/performance.md, "Budgets").
    # 20,000 online steps with the EMA ended clearly above the pretrained start in the learner's process
    # (docs/experiments/2026-12-13-place-sphere-v1-ema-and-learning-rate.md); one env worker makes them fit the
    # hour. With it 3 seeds did not gain, and neither did the in-process loop on the same exploration-noise
    # streams: the outcome is luck at this budget (docs/experiments/2026-12-14-place-sphere-v1-*).
    # The planner: 128 px (64 image tokens), 18,000 updates in 51 min on one core
    # (docs/experiments/2026-12-15-place-sphere-planner-128px.md).
    "cpu": dict(videos=300, demos=5, planner_steps=18_000, pretrain_steps=3000, online_steps=20_000, utd=0.5,
                ema_decay=0.999, demo_fraction=0.0, env_workers=1, eval_episodes=50, online_eval_every=5000, online_eval_episodes=10,
                point_sets=1, checkpoint_every=500, episode_steps=None, **_CPU_MODELS),
    # The paper's sizes and schedule (appendix; the authors' conf/): planner 128 px, dim 384, depth 8, dropout 0.2,
    # batch 64, lr 1e-4; policy at the paper's size, batch 64, 10k pretraining updates; 80k online steps with one
    # update per step after 4,000 seed steps, 10-episode evaluations every 2,500 steps. The authors train the
    # planner ~1,000 epochs (~10^6 updates on 300 videos); 100k updates here. Env stepping in 4 worker processes
    # keeps a GPU learner fed. For a GPU: on this 2-core CPU one paper planner update takes seconds.
    "paper": dict(videos=300, demos=5, planner_steps=100_000, pretrain_steps=10_000, online_steps=80_000, utd=1.0,
                  ema_decay=0.0, demo_fraction=0.0, env_workers=4, eval_episodes=50, online_eval_every=2500, online_eval_episodes=10,
                  point_sets=16, checkpoint_every=1000, models="paper", planner_batch=64, planner_lr=1e-4, policy_batch=64,
                  seed_steps=4000, online_lr=5e-4, episode_steps=None),  # the authors' online AdamW rate
    # make demo: the task's shipped planner (the CPU planner: no videos, no planner training), so its minutes go to
    # pretraining and the online phase (docs/experiments/2026-12-23-place-sphere-shipped-planner.md); a task without
    # one trains a planner for 300 updates on 20 videos instead
    "demo": dict(videos=20, demos=5, planner_steps=300, pretrain_steps=1500, online_steps=1000, utd=0.5,
                 ema_decay=0.999, demo_fraction=0.0, env_workers=1, eval_episodes=10, online_eval_every=1000, online_eval_episodes=5,
                 point_sets=1, checkpoint_every=250, episode_steps=None, **_CPU_MODELS),
    "tiny": dict(videos=2, demos=2, planner_steps=5, pretrain_steps=5, online_steps=40, utd=0.5,
                 ema_decay=0.0, demo_fraction=0.0, env_workers=0, eval_episodes=1, online_eval_every=20, online_eval_episodes=1,
                 point_sets=1, checkpoint_every=5, episode_steps=30, **_SMALL_MODELS),
}
PRESETS["default"] = PRESETS["cpu"]  # the CPU preset's earlier name


def budget(cfg: RunConfig) -> dict:
    b = dict(PRESETS[cfg.preset])
    for k in b:
        if getattr(cfg, k, None) is not None:
            b[k] = getattr(cfg, k)
    return b


def model_configs(cfg: RunConfig, b: dict):
    """(planner config, policy config) of the preset's model sizes."""
    if b["models"] == "paper":
        return PlannerConfig.paper(), PolicyConfig.paper()
    return (PlannerConfig.small() if b["models"] == "small" else PlannerConfig()), cfg.policy


def needs_simulator(cfg: RunConfig) -> bool:
    """Whether the run's flows are read from the simulator's state (oracle, hybrid or perturbed): nothing to
    deploy."""
    return cfg.planner == "oracle" or is_hybrid(cfg.planner) or is_perturbed(cfg.planner)


def run_dir(cfg: RunConfig) -> Path:
    short = get_task(cfg.task).name.split("/")[-1]
    return cfg.root / "runs" / short / (f"{cfg.method}{planner_label(cfg.planner)}_seed{cfg.seed}" +
                                        (f"__{cfg.tag}" if cfg.tag else ""))


def planner_label(planner: str) -> str:
    """What a run folder's name says of flows read from the simulator ("" for a learned planner)."""
    if planner == "oracle":
        return "_oracle"
    if is_hybrid(planner):
        kind, k, _ = parse_hybrid(planner, need_path=False)
        return f"_{kind}{k}"
    if is_perturbed(planner):
        kind, size, inner = parse_perturbed(planner)
        return f"{planner_label(inner)}-{kind}{size:g}"
    return ""


def check_oracle(cfg: RunConfig) -> None:
    """Flows read from the simulator (oracle, hybrid, perturbed) replace the planner of a method that acts on planner
    flows and trains on hindsight ones."""
    method = get_method(cfg.method)
    if not method.use_flows or method.pipeline == "online-vpt":
        raise HinflowError(f"--planner {cfg.planner}: method {method.name} acts on no planner flows")
    if method.train_flows == "planner":
        raise HinflowError(f"--planner {cfg.planner}: method {method.name} trains on a planner's predictions over its "
                           f"demos' frames, and the oracle plans in a live simulator; use a learned planner")
    check_state_expert(cfg.task)


def check_planner_task(planner: Path, task: str) -> None:
    """A planner found in a run root must have been trained on the task's own videos (planners from before
    tasks were recorded are taken as they are: their root's data folders were checked first)."""
    tasks = planner_config(planner)["tasks"]
    if tasks is not None and task not in tasks:
        raise HinflowError(f"{planner} was trained on videos of {', '.join(tasks)}, not of {task}: "
                           f"remove it or choose another --root")


def given_planner(path: Path, task: str, model: PlannerConfig) -> Path:
    """`--planner PATH`: a planner folder or planner.pt, refused in one line where it plans for another task or
    variant, or sees images of another size than this run's planner settings."""
    cfg = planner_config(path)
    cfg["tasks"] = cfg["tasks"] or [task]  # a planner.pt from before tasks were recorded is taken at its word
    problems = fit_problems(cfg, task, model, fields_checked=("image_size",))
    if problems:
        raise HinflowError(f"--planner {path} {'; '.join(problems)}")
    return path


def choose_planner(cfg: RunConfig, b: dict) -> tuple[str, Path]:
    """(where the run's planner comes from: shipped | train | oracle | given, its path). The shipped planner is
    taken where it fits the preset's planner; where it does not, the run trains one and says why."""
    spec = get_task(cfg.task)
    model = model_configs(cfg, b)[0]
    if cfg.planner == "oracle":
        return "oracle", Path(ORACLE)
    if is_perturbed(cfg.planner):
        kind, size, inner = parse_perturbed(cfg.planner)
        return "perturbed", Path(perturbed_spec(kind, size, str(choose_planner(replace(cfg, planner=inner), b)[1])))
    if is_hybrid(cfg.planner):
        kind, k, learned = parse_hybrid(cfg.planner, need_path=False)
        if learned:
            learned = given_planner(Path(learned), spec.name, model)
        else:
            learned, why = shipped_for(spec.name, model)
            if learned is None:
                raise HinflowError(f"--planner {cfg.planner}: {why}; name the learned planner: "
                                   f"hybrid:{kind}:{k}:PATH")
        return "hybrid", Path(hybrid_spec(kind, k, learned))
    if cfg.planner not in PLANNER_CHOICES:
        return "given", given_planner(Path(cfg.planner), spec.name, model)
    if cfg.planner == "shipped" and get_method(cfg.method).use_flows:
        folder, why = shipped_for(spec.name, model)
        if folder is not None:
            return "shipped", folder
        print(f"[hinflow run] {why}: training one on the task's videos (--planner train)", flush=True)
    return "train", cfg.root / "planner" / spec.name.split("/")[-1] / "planner.pt"


def planner_source(cfg: RunConfig, planner: Path) -> str:
    """Which of choose_planner's sources prepare_task's planner path is (without choosing again)."""
    if str(planner) == ORACLE:
        return "oracle"
    if is_perturbed(planner):
        return "perturbed"
    if is_hybrid(planner):
        return "hybrid"
    if cfg.planner not in PLANNER_CHOICES:
        return "given"
    return "shipped" if is_planner_folder(planner) and planner == shipped_folder(cfg.task) else "train"


def planner_record(source: str, path: Path) -> dict:
    """What summary.json and a run folder's planner.json say of the planner: its source, name, path and sha256."""
    if source == "perturbed":  # the record of what it bends, named with the bend
        kind, size, inner = parse_perturbed(str(path))
        record = planner_record("hybrid" if is_hybrid(inner) else "oracle", Path(inner))
        return {**record, "source": source, "name": f"{kind}:{size:g}:{record['name']}", "spec": str(path)}
    if source == "oracle":
        return {"source": source, "name": ORACLE, "path": None, "sha256": None, "spec": ORACLE}
    spec = str(path)
    name = None
    if source == "hybrid":  # the record names the learned part; `spec` is what the stages were given
        kind, k, learned = parse_hybrid(spec)
        path, name = Path(learned), f"{kind}:{k}"
    weights = path / WEIGHTS_FILE if is_planner_folder(path) else path
    return {"source": source, "name": name or (path.name if path.is_dir() else path.parent.name), "path": str(path),
            "sha256": sha256(weights) if weights.exists() else None, "spec": spec}


def check_same_planner(out: Path, record: dict, retrain: tuple[str, ...]) -> None:
    """A run folder's stages act on one planner: a folder made with another (by sha256) is redone only on
    --retrain. The record is (re)written once the check passes."""
    path = out / "planner.json"
    if path.exists() and not {"pretrain", "online"} & set(retrain):
        old = json.loads(path.read_text())
        if old.get("sha256") != record["sha256"] or old.get("source") != record["source"]:
            raise HinflowError(f"{out} was run on the {old.get('source')} planner {old.get('path')} (sha256 "
                               f"{str(old.get('sha256'))[:12]}), this run's is the {record['source']} planner "
                               f"{record['path']} ({str(record['sha256'])[:12]}): give another --root or --tag, "
                               f"or --retrain pretrain")
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2) + "\n")


def clear_stage(folder: Path, why: str = "an interrupted stage's remains") -> None:
    """`hinflow run` owns its stage folders. One without its stage's final output is the remains of an interrupted
    stage, whose metrics and logs would mix with the retry's; it is removed before the stage runs again."""
    if folder.exists():
        print(f"[hinflow run] removing {folder} ({why})", flush=True)
        shutil.rmtree(folder)


def resume_or_clear(folder: Path, cfg, may_differ: set[str]):
    """An interrupted stage's folder: continued from its checkpoint where it was started with this run's settings
    (returns `cfg` with resume set), else cleared to start again (returns `cfg`)."""
    if (folder / STATE_FILE).exists():
        try:
            check_resume_config(folder, cfg, may_differ)
        except HinflowError:
            clear_stage(folder, "an interrupted stage with other settings")
            return cfg
        print(f"[hinflow run] resuming {folder} from its checkpoint", flush=True)
        return replace(cfg, resume=True)
    clear_stage(folder)
    return cfg


def check_reuse(folder: Path, stage: str, new, keys: tuple[str, ...]) -> None:
    """A finished stage is reused only if its recorded config (config.json) asked for what this run asks for."""
    old = read_config(folder)
    if old is None:  # made before stages recorded their config: nothing to compare
        return
    # keys the record lacks were not recorded then; paths are not compared (a root may be moved or renamed)
    diff = [f"{k} {was!r} (this run: {now!r})" for k, was, now in config_differences(old, new, [k for k in keys if k in old])]
    if diff:
        raise HinflowError(f"{folder} was made with {'; '.join(diff)}: give another --root, or --retrain {stage}")


def used_budget(data: Path, planner: Path | None, out: Path) -> dict:
    """What the run's outputs were actually made with, read back from the data and the stages' config.json."""
    used = {kind: len(episode_files(data / kind)) if (data / kind).is_dir() else 0 for kind in ("videos", "demos")}
    for name, folder, key in (("planner_steps", planner.parent if planner else None, "steps"),
                              ("pretrain_steps", out / "pretrain", "steps"), ("online_steps", out / "online", "env_steps")):
        recorded = read_config(folder) if folder is not None else None
        used[name] = recorded.get(key) if recorded else None  # None: no such stage, or made before configs were kept
    if planner is not None and is_planner_folder(planner):  # a shipped or given planner folder records its own
        used["planner_steps"] = read_planner_config(planner).get("steps")
    return used


def prepare_task(cfg: RunConfig, stage=None) -> tuple[Path, Path]:
    """The data and planner a task's runs share: collect videos + demos if missing, train the planner if missing
    (sweeps call this once per task before starting runs in parallel). Returns (data folder, planner path)."""
    stage = stage or (lambda name, fn: fn())
    spec = get_task(cfg.task)
    b = budget(cfg)
    short = spec.name.split("/")[-1]
    data = cfg.root / "data" / short
    method = get_method(cfg.method)
    source, chosen = choose_planner(cfg, b)
    if source in ("oracle", "hybrid", "perturbed"):
        check_oracle(cfg)
    # videos train the planner (and are Online VPT's pseudo-labelled data): a shipped or given planner needs none
    need_videos = method.pipeline == "online-vpt" or (source == "train" and method.use_flows)
    kinds = (("videos", b["videos"], 1),) * need_videos + (("demos", b["demos"], b["point_sets"]),)
    for kind, n, sets in kinds:
        have = len(episode_files(data / kind)) if (data / kind).is_dir() else 0
        check_point_sets(data / kind, kind, sets)  # also when nothing is collected: no silent reuse
        check_task_variant(data / kind, spec.name)
        if have > n:  # every stage reads the whole folder: more episodes than asked would change the experiment
            raise HinflowError(f"{data / kind} holds {have} {kind}, this run asks for {n}: give --{kind} {have}, or "
                               f"another --root")
        if have < n:
            stage(f"collect {kind}", lambda kind=kind, n=n, have=have, sets=sets: collect(
                spec.name, n, kind, data / kind, resume=have > 0, workers=cfg.collect_workers, point_sets=sets,
                progress=cfg.progress))
    if source != "train":
        return data, chosen
    planner, planner_dir = chosen, chosen.parent  # <root>/planner/<task>/planner.pt
    pcfg = TrainPlannerConfig(data=(data / "videos",), out=planner_dir, steps=b["planner_steps"], threads=cfg.threads,
                              batch_size=b["planner_batch"], lr=b["planner_lr"], model=model_configs(cfg, b)[0],
                              device=cfg.device, precision=cfg.precision, progress=cfg.progress,
                              checkpoint_every=b["checkpoint_every"])
    if "planner" in cfg.retrain:
        clear_stage(planner_dir, "--retrain planner")
    if planner.exists():
        check_planner_task(planner, spec.name)
        check_reuse(planner_dir, "planner", pcfg, ("steps", "batch_size", "lr", "model"))
    if method.use_flows and not planner.exists():
        pcfg = resume_or_clear(planner_dir, pcfg, PLANNER_MAY_DIFFER)
        stage("train planner", lambda: train_planner(pcfg))
    return data, planner


def online_config(cfg: RunConfig, b: dict, policy: Path, planner: Path, data: Path, out: Path) -> OnlineConfig:
    """The HinFlow online phase of a run: the preset's budget (`b`, from `budget`) with the run's own settings."""
    return OnlineConfig(policy=policy, planner=planner, demos=data / "demos", out=out / "online",
                        env_steps=b["online_steps"], utd=b["utd"], eval_every=b["online_eval_every"],
                        eval_episodes=b["online_eval_episodes"], episode_steps=b["episode_steps"],
                        seed=cfg.seed, threads=max(1, cfg.threads - b["env_workers"]),  # a worker takes a core
                        tracker=cfg.tracker, tracker_checkpoint=cfg.tracker_checkpoint, env_workers=b["env_workers"],
                        flow_noise=cfg.flow_noise, ema_decay=b["ema_decay"], demo_fraction=b["demo_fraction"],
                        batch_size=b["policy_batch"], seed_steps=b["seed_steps"], lr=b["online_lr"],
                        device=cfg.device, precision=cfg.precision,
                        resume=(out / "online" / "checkpoint.pt").exists(), progress=cfg.progress)


def run(cfg: RunConfig) -> dict:
    spec = get_task(cfg.task)
    method = get_method(cfg.method)
    b = budget(cfg)
    # Threads are decided once, before this run's own stages load the machine (free_cores reads the load average).
    cfg = replace(cfg, threads=threads_for(1, cfg.threads))
    policy_cfg = model_configs(cfg, b)[1]
    times: dict[str, float] = {}

    def stage(name, fn):
        t = time.perf_counter()
        print(f"[hinflow run] {name} ...", flush=True)
        res = fn()
        times[name] = time.perf_counter() - t
        return res

    # a stage redone makes every later stage of this run stale
    order = ("planner", "pretrain", "online")
    first = min((order.index(s) for s in cfg.retrain), default=len(order))
    cfg = replace(cfg, retrain=order[first:])
    data, planner = prepare_task(cfg, stage)
    out = run_dir(cfg)
    used_planner = planner_record(planner_source(cfg, planner), planner) if method.use_flows else None
    if used_planner is not None:
        check_same_planner(out, used_planner, cfg.retrain)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"task": spec.name, "method": method.name, "seed": cfg.seed, "tag": cfg.tag, "planner": cfg.planner,
                     "planner_used": used_planner, "budget": b}
    if "online" in cfg.retrain:
        clear_stage(out / "online", "--retrain")
    if method.pipeline == "online-vpt":  # its own pretraining: IDM on demos, BC on pseudo-labelled videos
        vpt_summary = out / "online" / "summary.json"  # a finished Online VPT stage is not redone
        vcfg = OnlineVPTConfig(
            demos=data / "demos", videos=data / "videos", out=out / "online", max_videos=b["videos"],
            env_steps=b["online_steps"], iteration_steps=b["online_eval_every"], idm_steps=b["pretrain_steps"],
            idm_finetune_steps=b["pretrain_steps"] // 6, policy_steps=b["pretrain_steps"],
            policy_finetune_steps=b["pretrain_steps"] // 3, eval_episodes=b["online_eval_episodes"], seed=cfg.seed,
            episode_steps=b["episode_steps"],
            threads=cfg.threads, policy=policy_cfg, batch_size=b["policy_batch"], device=cfg.device,
            precision=cfg.precision, progress=cfg.progress)
        if vpt_summary.exists():
            check_reuse(out / "online", "online", vcfg, ("max_videos", "env_steps", "iteration_steps", "idm_steps",
                                                         "policy_steps", "batch_size", "seed", "policy"))
            res = json.loads(vpt_summary.read_text())
        elif (out / "online" / STATE_FILE).exists():  # stopped after an iteration: continue from there
            res = stage("online-vpt", lambda: online_vpt(replace(vcfg, resume=True)))
        else:
            clear_stage(out / "online")
            res = stage("online-vpt", lambda: online_vpt(vcfg))
        summary["online"] = {k: res[k] for k in ("success_start", "success_end", "env_steps", "history")}
        final_policy = out / "online" / "policy.pt"
    else:
        policy = out / "pretrain" / "policy.pt"
        prcfg = PretrainConfig(
            demos=data / "demos", method=method.name, planner=planner if method.use_flows else None,
            out=out / "pretrain", steps=b["pretrain_steps"], seed=cfg.seed, threads=cfg.threads, policy=policy_cfg,
            flow_len=cfg.flow_len, batch_size=b["policy_batch"], device=cfg.device, precision=cfg.precision,
            progress=cfg.progress, checkpoint_every=b["checkpoint_every"])
        if "pretrain" in cfg.retrain:
            clear_stage(out / "pretrain", "--retrain")
        if policy.exists():
            check_reuse(out / "pretrain", "pretrain", prcfg, ("method", "steps", "batch_size", "lr", "seed", "policy",
                                                             "flow_len", "frame_stack"))
        else:
            prcfg = resume_or_clear(out / "pretrain", prcfg, PRETRAIN_MAY_DIFFER)
            stage("pretrain", lambda: pretrain(prcfg))
        final_policy = policy
    if cfg.until == "pretrain":
        return {**summary, "pretrained": str(final_policy) if method.pipeline != "online-vpt" else None}
    if method.pipeline == "hinflow":
        started = (out / "online" / "checkpoint.pt").exists()
        done = read_config(out / "online") if started else None  # None for a run from before config.json
        if not started:
            clear_stage(out / "online")
        elif done is not None and done.get("env_steps", 0) > b["online_steps"]:
            raise HinflowError(f"{out / 'online'} ran {done['env_steps']} online steps, this run asks for "
                               f"{b['online_steps']}: give --online-steps {done['env_steps']} or more, or --retrain online")
        ocfg = online_config(cfg, b, policy, planner, data, out)
        res = stage("online", lambda: online(ocfg))
        summary["online"] = {k: res[k] for k in ("success_start", "success_end", "env_steps", "updates", "history")}
        final_policy = out / "online" / "policy.pt"
    clear_stage(out / "eval", "the final evaluation is redone, on the same seeds")
    ev = stage("evaluate", lambda: evaluate(final_policy, planner if method.use_flows else None,
                                            b["eval_episodes"], 0, out / "eval", videos=2,
                                            workers=cfg.eval_workers, progress=cfg.progress,
                                            max_steps=b["episode_steps"], flow_noise=cfg.flow_noise))
    summary["eval"] = ev
    clear_stage(out / "agent", "the agent is saved again from the final policy")
    summary["agent"] = None  # an agent on oracle flows needs the simulator: there is nothing to deploy
    if not needs_simulator(cfg):
        summary["agent"] = str(HinFlowAgent.from_checkpoint(final_policy, planner if method.use_flows else None)
                               .save_pretrained(out / "agent"))
    summary["used"] = used_budget(data, planner if method.use_flows and not needs_simulator(cfg) else None, out)
    summary["stage_s"] = times
    summary["wall_s"] = sum(times.values())
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
