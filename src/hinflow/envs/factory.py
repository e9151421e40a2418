"""make_env: task name -> gymnasium env of the right backend."""
from __future__ import annotations

from hinflow.tasks import get_task


def make_env(task: str, image_size: int = 128, **kwargs):
    spec = get_task(task)
    return build_backend_env(spec, image_size, **kwargs)


def build_backend_env(spec, image_size: int, **kwargs):
    """The backend's env class for `spec`; each backend is imported only when a task of it is built (LIBERO is an
    optional install, and importing a simulator costs seconds)."""
    if spec.backend == "maniskill":
        from hinflow.envs.maniskill import ManiSkillEnv

        return ManiSkillEnv(spec, image_size=image_size, **kwargs)
    if spec.backend == "libero":
        from hinflow.envs.libero import LiberoEnv

        return LiberoEnv(spec, image_size=image_size, **kwargs)
    raise NotImplementedError(f"backend {spec.backend!r} of task {spec.name!r} is not available")
