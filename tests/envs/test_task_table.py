"""The task table: one row per task, and every other task list derived from it."""

import gymnasium as gym
import numpy as np
import pytest

import morphgym
from morphgym import TASK_TABLE, EnvConfigError, MorphEnv, TaskSpec
from morphgym.experts.pick import PickExpert
from morphgym.tasks import PickTask
from optimize.evaluate import PAPER_EPISODES
from optimize.search import TASK_GROUPS

ROWS = {spec.name: spec for spec in TASK_TABLE}


def test_order_indices_and_env_ids():
    """The rows are reach, pick, place, close at indices 0–3 with the MorphX-v0 ids."""
    assert [(s.name, s.index, s.env_id) for s in TASK_TABLE] == [
        ("reach", 0, "MorphReach-v0"),
        ("pick", 1, "MorphPick-v0"),
        ("place", 2, "MorphPlace-v0"),
        ("close", 3, "MorphClose-v0"),
    ]


def test_paper_episodes():
    """The paper evaluates 500 reach episodes per design and 200 of each other task."""
    assert [s.paper_episodes for s in TASK_TABLE] == [500, 200, 200, 200]


def test_task_classes_agree_with_their_rows():
    """Each row's task class carries the row's name and index."""
    assert [(s.task_class.name, s.task_class.index) for s in TASK_TABLE] == [
        (s.name, s.index) for s in TASK_TABLE
    ]


def test_a_row_at_the_wrong_index_is_refused():
    """A row whose task class sits at another index raises EnvConfigError."""
    with pytest.raises(EnvConfigError, match="PickTask"):
        TaskSpec("pick", 0, "MorphPick-v0", PickTask, PickExpert, 200, "pick")


def test_derived_lists_equal_the_table():
    """TASKS, ENV_IDS, PAPER_EPISODES and TASK_GROUPS read off the table."""
    assert morphgym.TASKS == ("reach", "pick", "place", "close")
    assert morphgym.TASKS == tuple(s.name for s in TASK_TABLE)
    assert morphgym.ENV_IDS == {s.name: s.env_id for s in TASK_TABLE}
    assert PAPER_EPISODES == {s.name: s.paper_episodes for s in TASK_TABLE}
    assert TASK_GROUPS == {
        "reach": ("reach",),
        "manipulation": ("pick", "place", "close"),
        "all": ("reach", "pick", "place", "close"),
    }


def test_prism_schema_has_the_table_order():
    """prism's own copy of the task names (it may not import morphgym) is the table's order."""
    from prism.schema import TASKS

    assert tuple(s.name for s in TASK_TABLE) == TASKS


def test_prism_schema_has_the_env_privileged_table():
    """prism's copy of the privileged table is morphgym's (the writer's): names, order, widths and
    types; and the widths are those of the env's observation space."""
    from morphgym.schema import PRIVILEGED_KEYS, PRIVILEGED_SIZES
    from prism import schema

    assert schema.PRIVILEGED_SIZES == PRIVILEGED_SIZES
    assert list(schema.PRIVILEGED_SIZES) == list(PRIVILEGED_SIZES)  # the flattening order
    assert schema.PRIVILEGED_KEYS == PRIVILEGED_KEYS and isinstance(PRIVILEGED_KEYS, tuple)
    env = gym.make("MorphReach-v0", image_size=16)
    try:
        space = env.observation_space["privileged"]
        assert {k: space[k].shape for k in space} == {k: (w,) for k, w in PRIVILEGED_SIZES.items()}
    finally:
        env.close()


def test_prism_schema_has_the_dataset_format():
    """prism reads the format name and version that morphgym's writer stamps on every file."""
    from morphgym.schema import FORMAT, FORMAT_VERSION, READ_VERSIONS
    from prism import schema

    assert (schema.DATASET_FORMAT, schema.DATASET_FORMAT_VERSION) == (FORMAT, FORMAT_VERSION)
    assert (FORMAT, FORMAT_VERSION) == ("morphgym-dataset", 3)  # docs/dataset.md's title
    assert schema.DATASET_FORMAT_VERSIONS == READ_VERSIONS  # both read formats 2 and 3


def test_old_modules_still_export_the_schema():
    """morphgym.env and morphgym.dataset re-export the schema's names, the same objects."""
    from morphgym import dataset, env, schema

    assert env.PRIVILEGED_SIZES is schema.PRIVILEGED_SIZES
    assert env.PRIVILEGED_KEYS is schema.PRIVILEGED_KEYS
    assert dataset.PRIVILEGED_KEYS is schema.PRIVILEGED_KEYS
    assert (dataset.FORMAT, dataset.FORMAT_VERSION) == (schema.FORMAT, schema.FORMAT_VERSION)


@pytest.mark.parametrize("task", ROWS)
def test_env_id_makes_that_task(task):
    """gym.make(row.env_id) builds a MorphEnv of that task whose one-hot is 1 at row.index."""
    spec = ROWS[task]
    env = gym.make(spec.env_id, image_size=16)
    try:
        assert isinstance(env.unwrapped, MorphEnv)
        assert env.unwrapped.task_name == spec.name
        obs, _ = env.reset(seed=0)
        expected = np.zeros(len(TASK_TABLE), dtype=np.float32)
        expected[spec.index] = 1.0
        np.testing.assert_array_equal(obs["task"], expected)
    finally:
        env.close()


def test_schema_is_the_documented_one():
    """docs/dataset.md's table of ``obs/privileged/*`` (order and widths) and its format version
    are morphgym.schema's: the page, the writer and (by the pin above) prism's reader agree."""
    import re
    from pathlib import Path

    from morphgym import schema

    page = (Path(__file__).resolve().parents[2] / "docs" / "dataset.md").read_text()
    rows = re.findall(r"^\| `obs/privileged/(\w+)` \| \(T, (\d+)\) \|", page, flags=re.M)
    assert {k: int(w) for k, w in rows} == schema.PRIVILEGED_SIZES
    assert [k for k, _ in rows] == list(schema.PRIVILEGED_KEYS)
    assert f"| `format_version` | int | `{schema.FORMAT_VERSION}`" in page
    assert f"`{schema.FORMAT}`" in page
