import os
import shutil

import numpy as np
import pytest

os.environ.setdefault("HINFLOW_CACHE", os.path.join(os.path.dirname(__file__), "..", ".cache", "hinflow"))

# CLI flags of the tiny models tiny_pipeline builds (seconds to train), for tests that run the commands themselves
TINY_PLANNER = ["--image-size", "32", "--patch-size", "16", "--dim", "32", "--depth", "1", "--heads", "2"]
TINY_POLICY = ["--image-size", "32", "--dim", "32", "--spatial-depth", "1", "--temporal-depth", "1", "--heads", "2",
               "--head-hidden", "64", "--conv-channels", "8"]

# Tiers, applied from the fixtures a test uses (and its own marks): `unit` needs no simulator, `sim` builds
# ManiSkill or LIBERO envs, `e2e` runs whole commands end to end (also `sim`), `libero` needs `make libero`.
# `make test` runs every tier; `make test-fast` runs `unit`.
SIM_FIXTURES = {"place_sphere_env", "expert_episode", "tiny_pipeline", "tiny_run_root", "libero_butter_env",
                "libero_butter_episode", "libero_env"}
LIBERO_FIXTURES = {"libero_butter_env", "libero_butter_episode", "libero_env"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        names = set(item.fixturenames)
        if names & LIBERO_FIXTURES and not item.get_closest_marker("libero"):
            item.add_marker(pytest.mark.libero)
        needs_sim = names & SIM_FIXTURES or any(item.get_closest_marker(m) for m in ("libero", "e2e"))
        if needs_sim and not item.get_closest_marker("sim"):
            item.add_marker(pytest.mark.sim)
        if not any(item.get_closest_marker(m) for m in ("sim", "e2e", "libero")):
            item.add_marker(pytest.mark.unit)


class _SharedTinyRootStarter:
    """Under pytest-xdist, the first worker starts making the shared tiny root (`tiny_run_root`) in the background as
    soon as it has collected (after deselection: hence last), beside the first tests, so that no worker sits idle
    for the minute it takes when its first end-to-end test needs it."""

    builder = None  # the background process, where this worker started one

    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, config, items):
        worker = getattr(config, "workerinput", {}).get("workerid")
        if worker != "gw0" or not any("tiny_run_root" in item.fixturenames for item in items):
            return
        import subprocess
        import sys

        root = config._tmp_path_factory.getbasetemp().parent / "tiny_root"
        make = f"import conftest; conftest.shared_tiny_root({str(root)!r})"
        self.builder = subprocess.Popen([sys.executable, "-c", make], cwd=os.path.dirname(__file__),
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def pytest_unconfigure(self, config):
        if self.builder is not None and self.builder.poll() is None:  # the run ended (or was stopped) first
            self.builder.kill()
            self.builder.wait()


def pytest_configure(config):
    config.pluginmanager.register(_SharedTinyRootStarter())


@pytest.fixture(autouse=True)
def _unit_tests_build_no_env(request, monkeypatch):
    """A test in the `unit` tier that builds an env is in the wrong tier: it fails, naming the mark it needs."""
    if request.node.get_closest_marker("unit"):
        def refuse(*args, **kwargs):
            raise RuntimeError("a unit-tier test built a simulator env: mark it @pytest.mark.sim")

        import hinflow.envs.factory

        # make_env is bound by name in many modules; the backend constructor behind it is looked up at call time
        monkeypatch.setattr(hinflow.envs.factory, "build_backend_env", refuse)


@pytest.fixture(scope="session")
def place_sphere_env():
    """One ManiSkill env per pytest run: the first construction in a process costs ~7 s (renderer setup)."""
    from hinflow.envs import make_env

    env = make_env("maniskill/place-sphere")
    yield env
    env.close()


def _expert_episode(env, seed: int):
    from hinflow.experts import expert_episode

    return expert_episode(env, seed, rng=np.random.default_rng(0))


@pytest.fixture(scope="session")
def expert_episode(place_sphere_env):
    """A scripted PlaceSphere episode: the gripper and the sphere both move, and the wrist camera moves."""
    return _expert_episode(place_sphere_env, seed=3)


@pytest.fixture(scope="session")
def tiny_pipeline(tmp_path_factory):
    """Two 64 px PlaceSphere demos, a tiny planner and a tiny pretrained HinFlow policy (seconds, not minutes)."""
    from hinflow.train.pretrain import PretrainConfig, pretrain
    from hinflow.data.collect import collect
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner
    from hinflow.policy.configuration import PolicyConfig

    root = tmp_path_factory.mktemp("tiny")
    demos = root / "demos"
    collect("maniskill/place-sphere", 2, "demos", demos, image_size=64, progress=False)
    planner_cfg = TrainPlannerConfig(data=(demos,), out=root / "planner", steps=5, batch_size=8, val_fraction=0.0,
                                     model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2),
                                     progress=False, threads=1)
    train_planner(planner_cfg)
    policy_cfg = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64,
                              conv_channels=8)
    pretrain(PretrainConfig(demos=demos, out=root / "policy", steps=5, batch_size=8, policy=policy_cfg,
                            planner=root / "planner" / "planner.pt", progress=False, threads=1))
    return {"root": root, "demos": demos, "planner": root / "planner" / "planner.pt", "policy": root / "policy" / "policy.pt"}


def _make_tiny_run(root):
    import json
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "run", "--task", "maniskill/place-sphere", "--method",
                        "hinflow", "--preset", "tiny", "--root", str(root), "--threads", "1", "--collect-workers", "1",
                        "--no-progress"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((root / "runs" / "place-sphere" / "hinflow_seed0" / "summary.json").read_text())
    assert set(summary["stage_s"]) == {"collect videos", "collect demos", "train planner", "pretrain", "online",
                                       "evaluate"}
    assert (root / "runs" / "place-sphere" / "hinflow_seed0" / "agent" / "model.safetensors").exists()


@pytest.fixture(scope="session")
def tiny_run_root(tmp_path_factory, worker_id):
    """A root made by `hinflow run --preset tiny --method hinflow` on PlaceSphere, once per pytest run: every stage
    from an empty folder through the CLI (2 videos and 2 demos collected, a planner trained, the policy pretrained,
    40 online steps, an evaluation, the agent saved). End-to-end tests copy it (`copy_root`) instead of collecting
    and training their own; under pytest-xdist it is made once for all the processes."""
    if worker_id == "master":  # no xdist
        root = tmp_path_factory.mktemp("tiny_root")
        _make_tiny_run(root)
        return root
    return shared_tiny_root(tmp_path_factory.getbasetemp().parent / "tiny_root")  # shared by this run's processes


def shared_tiny_root(root):
    """The tiny root at `root`, made by whichever process of the run comes first (a worker, or the one
    `_SharedTinyRootStarter` started); the others wait for it. A failed attempt is made again by the next."""
    from pathlib import Path

    from filelock import FileLock

    root = Path(root)
    with FileLock(str(root) + ".lock"):
        if not (root / "DONE").exists():
            shutil.rmtree(root, ignore_errors=True)  # what a failed attempt left
            root.mkdir()
            _make_tiny_run(root)
            (root / "DONE").touch()
    return root


def copy_root(root, dest):
    import shutil

    shutil.copytree(root, dest, dirs_exist_ok=True)
    return dest


@pytest.fixture(scope="session")
def libero_butter_env():
    """The LIBERO Place Butter scene (needs `make libero`); building it costs ~15 s."""
    from hinflow.envs import make_env

    env = make_env("libero/place-butter")
    yield env
    env.close()


@pytest.fixture(scope="session")
def libero_env(libero_butter_env):
    """task -> that LIBERO task's scene, built once (~15 s each), rendering every pass when handed out."""
    from hinflow.envs import make_env

    envs = {"libero/place-butter": libero_butter_env}

    def get(task: str):
        if task not in envs:
            envs[task] = make_env(task)
        envs[task].render_only(None)
        return envs[task]

    yield get
    for env in envs.values():
        if env is not libero_butter_env:
            env.close()


@pytest.fixture(scope="session")
def libero_butter_episode(libero_butter_env):
    """The scripted expert placing the butter from LIBERO's init state 0: gripper, butter and wrist camera move."""
    return _expert_episode(libero_butter_env, seed=0)


def force_success(monkeypatch, value: bool) -> None:
    """Every ManiSkill step from now on reports success = `value`, whatever the simulator says (for tests that
    no success signal reaches a learner)."""
    from hinflow.envs.maniskill import ManiSkillEnv

    real_step = getattr(ManiSkillEnv.step, "real_step", ManiSkillEnv.step)

    def step(self, action):
        obs, r, term, trunc, info = real_step(self, action)
        return obs, r, term, trunc, {**info, "success": value}

    step.real_step = real_step
    monkeypatch.setattr(ManiSkillEnv, "step", step)
