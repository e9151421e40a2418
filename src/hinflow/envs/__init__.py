from hinflow.envs.base import VIEWS, EnvConfigError, check_image_size  # noqa: F401
from hinflow.envs.factory import make_env  # noqa: F401
