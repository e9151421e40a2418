import pytest

from hinflow.envs.base import EnvConfigError, check_image_size
from hinflow.tasks import TASKS, UnknownTaskError, get_task


def test_paper_point_counts_and_horizons():
    ps, pct, pc = get_task("PlaceSphere-v1"), get_task("PullCubeTool-v1"), get_task("PokeCube-v1")
    assert (ps.horizon, pct.horizon, pc.horizon) == (150, 250, 200)
    assert [b.count for b in ps.bodies] == [16, 10, 6]
    assert [b.count for b in pct.bodies] == [16, 8, 8]
    assert [b.count for b in pc.bodies] == [10, 8, 8, 6]
    libero = {t: get_task(f"libero/{t}") for t in ("place-butter", "place-book", "hide-chocolate", "close-microwave")}
    assert [s.horizon for s in libero.values()] == [250, 200, 300, 300]
    assert [[b.count for b in s.bodies] for s in libero.values()] == [[16, 16], [16, 16], [16, 8, 8], [16, 8, 8]]
    for spec in TASKS.values():
        assert spec.third_points == 32 and spec.wrist_points == 32
        if spec.backend == "maniskill":
            assert spec.rotation_dofs == () and spec.control_mode == "pd_ee_delta_pos"


def test_task_tokens_are_fixed():
    """Recorded datasets store the token: adding a task must never renumber the existing ones."""
    from hinflow.tasks import task_index

    assert [task_index(f"maniskill/{t}") for t in ("place-sphere", "poke-cube", "pull-cube-tool")] == [0, 1, 2]
    assert sorted(task_index(t) for t in TASKS) == list(range(len(TASKS)))


def test_unknown_task_lists_choices():
    with pytest.raises(UnknownTaskError) as e:
        get_task("PlaceSpere-v1")
    msg = str(e.value)
    assert "PlaceSpere-v1" in msg
    for name in TASKS:
        assert name in msg


@pytest.mark.parametrize("bad", [0, 100, 127, 1024, -16])
def test_bad_image_size_lists_choices(bad):
    with pytest.raises(EnvConfigError, match="valid sizes.*64.*128"):
        check_image_size(bad)


def test_good_image_sizes():
    assert check_image_size(128) == 128 and check_image_size(64) == 64
