import pytest

from hinflow.envs.base import EnvConfigError, check_image_size
from hinflow.tasks import TASKS, UnknownTaskError, get_task


@pytest.mark.parametrize("suffix", ["", "-v1"])
def test_paper_point_counts_and_horizons(suffix):
    ps, pct, pc = (get_task(f"maniskill/{t}{suffix}") for t in ("place-sphere", "pull-cube-tool", "poke-cube"))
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

    assert [task_index(f"maniskill/{t}-v1") for t in ("place-sphere", "poke-cube", "pull-cube-tool")] == [0, 1, 2]
    assert [task_index(f"maniskill/{t}") for t in ("place-sphere", "pull-cube-tool", "poke-cube")] == [7, 8, 9]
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


def test_plain_maniskill_names_are_the_paper_variants():
    for short, env in (("place-sphere", "PlaceSphere"), ("pull-cube-tool", "PullCubeTool"), ("poke-cube", "PokeCube")):
        paper, stock = get_task(f"maniskill/{short}"), get_task(f"maniskill/{short}-v1")
        assert (paper.env_id, stock.env_id) == (f"{env}-v2", f"{env}-v1")
        assert get_task(short) is paper and get_task(f"{env}-v1") is stock and get_task(f"{env}-v2") is paper
        assert paper.proprio == ("tcp_pose",)  # the paper's: no gripper field
        assert stock.proprio == ("tcp_pose", "gripper_opening")
        assert paper.expert == stock.expert and paper.bodies == stock.bodies


def test_records_without_env_id_belong_to_the_stock_tasks():
    """Data and checkpoints from before env ids were recorded said "maniskill/place-sphere" for PlaceSphere-v1."""
    from hinflow.tasks import TaskVariantError, check_same_task, recorded_task

    assert recorded_task("maniskill/place-sphere", None) == "maniskill/place-sphere-v1"
    assert recorded_task("maniskill/place-sphere", "PlaceSphere-v2") == "maniskill/place-sphere"
    assert recorded_task("maniskill/place-sphere", "PlaceSphere-v1") == "maniskill/place-sphere-v1"
    assert recorded_task("libero/place-book", None) == "libero/place-book"
    assert recorded_task("real/my-task", None) == "real/my-task"  # imports of unregistered tasks pass through
    with pytest.raises(TaskVariantError, match="PlaceSphere-v9"):
        recorded_task("maniskill/place-sphere", "PlaceSphere-v9")
    with pytest.raises(TaskVariantError, match="--task maniskill/place-sphere-v1"):
        check_same_task("maniskill/place-sphere-v1", "maniskill/place-sphere", "runs/data")
