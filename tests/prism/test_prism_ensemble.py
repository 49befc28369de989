"""Several trained policies acting as one: `combine_actions`, `PolicyEnsemble`, `write_ensemble`."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from prism_synthetic import random_observation

from prism import (
    CheckpointError,
    ConfigError,
    ObservationError,
    Policy,
    PolicyEnsemble,
    PRISMConfig,
    Trainer,
    combine_actions,
    load_acting,
    load_policy,
    write_ensemble,
)

MakeConfig = Callable[..., PRISMConfig]


def _turn(angle: float, axis: int = 2) -> np.ndarray:
    q = np.zeros(4)
    q[0], q[1 + axis] = np.cos(angle / 2), np.sin(angle / 2)
    return q


def test_combine_actions_averages_positions_fingers_and_orientations() -> None:
    """xyz and finger are the mean; turns of ±10° about one axis average to no turn, whichever
    sign each quaternion carries; one member's action comes back unchanged."""
    a = np.concatenate([[0.01, 0.0, -0.02], _turn(0.2), [1.0]])
    b = np.concatenate([[0.03, 0.02, 0.0], -_turn(-0.2), [0.0]])  # −q: the same orientation
    out = combine_actions(np.stack([a, b]))
    np.testing.assert_allclose(out[:3], [0.02, 0.01, -0.01], atol=1e-7)
    np.testing.assert_allclose(out[3:7], [1.0, 0.0, 0.0, 0.0], atol=1e-6)
    assert out[7] == pytest.approx(0.5) and out.dtype == np.float32
    np.testing.assert_allclose(combine_actions(a[None]), a, atol=1e-7)
    batch = combine_actions(np.stack([np.stack([a, a]), np.stack([b, a])]))  # (M, B, 8)
    assert batch.shape == (2, 8)
    np.testing.assert_allclose(batch[1], a, atol=1e-6)
    with pytest.raises(ObservationError, match=r"\(M, \.\.\., 8\).*\(2, 7\)"):
        combine_actions(np.zeros((2, 7)))


@pytest.fixture(scope="module")
def two_runs(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two 3-step runs of the synthetic dataset, training seeds 0 and 1."""
    root = tmp_path_factory.mktemp("ensemble")
    outs = []
    for seed in (0, 1):
        cfg = PRISMConfig(
            out=root / f"s{seed}", steps=3, batch_size=8, seed=seed, num_workers=0,
            checkpoint_every=0, progress=False,
        )  # fmt: skip
        Trainer(cfg).fit(dataset_dir)
        outs.append(cfg.out)
    return outs


def test_ensemble_acts_as_its_members_combined(two_runs: list[Path], tmp_path: Path) -> None:
    """write_ensemble → load_acting: each action is `combine_actions` of the members' for both
    branches, one observation or a batch; the members differ, so it is neither of them."""
    path = write_ensemble(tmp_path / "ens", two_runs)
    assert json.loads(path.read_text())["members"] == [str(p.resolve()) for p in two_runs]
    ensemble = load_acting(tmp_path / "ens")
    assert isinstance(ensemble, PolicyEnsemble) and len(ensemble.members) == 2
    members = [load_policy(p) for p in two_runs]
    assert ensemble.stats.image_size == members[0].stats.image_size
    assert ensemble.rotation_action == "delta" and ensemble.step == 3
    for obs in (random_observation(seed=3), random_observation(batch=4, seed=4)):
        for mode in ("onboard", "privileged"):
            got = ensemble.act(obs, mode=mode)  # type: ignore[arg-type]
            each = np.stack([m.act(obs, mode=mode) for m in members])  # type: ignore[arg-type]
            np.testing.assert_array_equal(got, combine_actions(each))
            assert np.abs(each[0] - each[1]).max() > 1e-4
    assert isinstance(load_acting(two_runs[0]), Policy)  # a run folder is one policy
    assert isinstance(load_acting(path), PolicyEnsemble)  # the file itself


def test_ensemble_refuses_what_cannot_act_together(
    two_runs: list[Path], dataset_dir: Path, make_config: MakeConfig, tmp_path: Path
) -> None:
    """Members of another rotation action, a single member, or a broken file are named."""
    target = make_config(steps=1, rotation_action="target", out=tmp_path / "target")
    Trainer(target).fit(dataset_dir)
    with pytest.raises(ConfigError, match=r"rotation_action: 'delta' .* against 'target'"):
        write_ensemble(tmp_path / "bad", [two_runs[0], target.out])
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ConfigError, match="at least two policies, got 1"):
        write_ensemble(tmp_path / "one", two_runs[:1])
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "ensemble.json").write_text('{"runs": []}')
    with pytest.raises(CheckpointError, match="not an ensemble file"):
        load_acting(tmp_path / "broken")
