"""The trainer: learning, regimes, logging, checkpoints and exact resume."""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from prism_synthetic import random_observation, write_shard

from prism import (
    PRIVILEGED_KEYS,
    PRIVILEGED_SIZES,
    AugmentConfig,
    CheckpointError,
    ConfigError,
    DatasetError,
    ModelConfig,
    Policy,
    PRISMConfig,
    Trainer,
    load_policy,
    snapshot_folder,
    snapshots,
)
from prism.trainer import learning_rate

MakeConfig = Callable[..., PRISMConfig]


def metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def train_records(run: Path) -> list[dict]:
    return [r for r in metrics(run) if "loss" in r]


def test_overfits_a_tiny_dataset(tiny_dir: Path, make_config: MakeConfig) -> None:
    """On 16 samples both BC losses fall to under a tenth of their start."""
    cfg = make_config(
        steps=150,
        batch_size=16,
        lr=2e-3,
        log_every=10,
        model=ModelConfig(embed_dim=32, morph_dim=8, hidden_dim=128),
        augment=AugmentConfig(prob=0.0),
    )
    Trainer(cfg).fit(tiny_dir)
    records = train_records(cfg.out)
    for term in ("bc_onboard", "bc_privileged"):
        assert records[-1][term] < 0.1 * records[0][term], (term, records[0], records[-1])


def test_training_reduces_the_alignment_distance(
    dataset_dir: Path, make_config: MakeConfig
) -> None:
    """‖z_R − z_P‖ shrinks under PRISM, and more than without the alignment term."""
    distances = {}
    for weight in (1.0, 0.0):
        cfg = make_config(
            steps=60, lr=1e-3, weight_align=weight, out=make_config().out / str(weight)
        )
        Trainer(cfg).fit(dataset_dir)
        records = train_records(cfg.out)
        distances[weight] = (records[0]["align_distance"], records[-1]["align_distance"])
    start, end = distances[1.0]
    assert end < 0.65 * start
    assert end < 0.65 * distances[0.0][1]


def test_checkpoint_round_trip(dataset_dir: Path, make_config: MakeConfig) -> None:
    """load_policy of the run folder or the file acts exactly as the trained policy."""
    cfg = make_config(steps=3)
    trained = Trainer(cfg).fit(dataset_dir)
    obs = random_observation(batch=3)
    for source in (cfg.out, cfg.out / "checkpoint.pt"):
        loaded = load_policy(source)
        assert loaded.step == 3 and loaded.config == trained.config
        for mode in ("onboard", "privileged"):
            np.testing.assert_array_equal(loaded.act(obs, mode=mode), trained.act(obs, mode=mode))
    payload = torch.load(cfg.out / "checkpoint.pt", weights_only=True)
    assert payload["format"] == "prism-checkpoint" and payload["step"] == 3
    assert PRISMConfig.from_dict(json.loads((cfg.out / "config.json").read_text())) == cfg
    assert json.loads((cfg.out / "stats.json").read_text())["num_samples"] == 60


def test_resume_takes_the_same_next_steps(dataset_dir: Path, make_config: MakeConfig) -> None:
    """A run killed after step 2 and resumed ends bit-identical to an uninterrupted one."""
    straight = make_config(steps=5, out=make_config().out / "straight")
    policy_straight = Trainer(straight).fit(dataset_dir)

    killed = make_config(steps=2, out=make_config().out / "killed")
    Trainer(killed).fit(dataset_dir)
    with (killed.out / "metrics.jsonl").open("a") as f:  # a line logged after the checkpoint
        f.write(json.dumps({"step": 3, "loss": 123.0}) + '\n{"step": 4, "lo')
    resumed = make_config(steps=5, out=killed.out, resume=True)
    policy_resumed = Trainer(resumed).fit(dataset_dir)

    for key, value in policy_straight.model.state_dict().items():
        assert torch.equal(value, policy_resumed.model.state_dict()[key]), key
    drop = ("time_s", "samples_per_s")
    expected = [{k: v for k, v in r.items() if k not in drop} for r in train_records(straight.out)]
    got = [{k: v for k, v in r.items() if k not in drop} for r in train_records(killed.out)]
    assert got == expected  # steps 1 … 5 once each, the same losses


def test_moving_average_of_the_weights(dataset_dir: Path, make_config: MakeConfig) -> None:
    """With ema_decay the policy acts with the average, kept in the checkpoint beside the
    optimiser's weights (load_policy chooses); a resumed run averages as an uninterrupted one."""
    plain = make_config(steps=5, out=make_config().out / "plain")
    policy_plain = Trainer(plain).fit(dataset_dir)
    assert "ema" not in torch.load(plain.out / "checkpoint.pt", weights_only=True)
    with pytest.raises(CheckpointError, match="no moving average"):
        load_policy(plain.out, weights="ema")

    straight = make_config(steps=5, ema_decay=0.5, out=make_config().out / "straight")
    policy = Trainer(straight).fit(dataset_dir)
    raw, ema = load_policy(straight.out, weights="raw"), load_policy(straight.out)
    obs = random_observation(batch=3)
    for mode in ("onboard", "privileged"):
        # the average only watches: the optimiser's weights are those of the plain run
        np.testing.assert_array_equal(raw.act(obs, mode=mode), policy_plain.act(obs, mode=mode))
        np.testing.assert_array_equal(ema.act(obs, mode=mode), policy.act(obs, mode=mode))
        assert not np.allclose(ema.act(obs, mode=mode), raw.act(obs, mode=mode))

    killed = make_config(steps=2, ema_decay=0.5, out=make_config().out / "killed")
    Trainer(killed).fit(dataset_dir)
    resumed = Trainer(make_config(steps=5, ema_decay=0.5, out=killed.out, resume=True))
    policy_resumed = resumed.fit(dataset_dir)
    for key, value in policy.model.state_dict().items():
        assert torch.equal(value, policy_resumed.model.state_dict()[key]), key
    with pytest.raises(ConfigError, match=r"ema_decay=1\.0"):
        make_config(ema_decay=1.0)
    with pytest.raises(ConfigError, match="weights='best'"):
        load_policy(straight.out, weights="best")  # type: ignore[arg-type]


def test_cosine_learning_rate(dataset_dir: Path, make_config: MakeConfig) -> None:
    """The cosine schedule starts at lr, halves it midway and ends near 0; Adam takes the rate of
    each step (the run ends elsewhere than a constant-rate one), and a run killed after its
    checkpoint resumes on the same curve to the bit."""
    cfg = make_config(steps=10, lr=1e-3, lr_schedule="cosine")
    rates = [learning_rate(cfg, step) for step in range(1, 11)]
    assert rates[0] == 1e-3 and rates[5] == pytest.approx(5e-4) and 0 < rates[-1] < 1e-4
    assert all(a > b for a, b in itertools.pairwise(rates))
    assert learning_rate(make_config(lr=1e-3), 4) == 1e-3

    straight = make_config(steps=5, lr_schedule="cosine", out=make_config().out / "straight")
    policy = Trainer(straight).fit(dataset_dir)
    constant = Trainer(make_config(steps=5, out=make_config().out / "constant")).fit(dataset_dir)
    obs = random_observation(batch=3)
    assert not np.allclose(policy.act(obs, mode="onboard"), constant.act(obs, mode="onboard"))

    def kill(policy: Policy, step: int) -> dict[str, float]:
        raise KeyboardInterrupt  # killed at step 3, after the checkpoint of step 2

    killed = make_config(
        steps=5, lr_schedule="cosine", checkpoint_every=2, out=make_config().out / "killed"
    )
    with pytest.raises(KeyboardInterrupt):
        Trainer(killed).fit(dataset_dir, eval_fn=kill, eval_every=3)
    resumed = make_config(steps=5, lr_schedule="cosine", out=killed.out, resume=True)
    policy_resumed = Trainer(resumed).fit(dataset_dir)
    for key, value in policy.model.state_dict().items():
        assert torch.equal(value, policy_resumed.model.state_dict()[key]), key
    with pytest.raises(ConfigError, match="lr_schedule='linear'"):
        make_config(lr_schedule="linear")


def test_weight_decay(dataset_dir: Path, make_config: MakeConfig) -> None:
    """weight_decay > 0 trains with AdamW: the weights end smaller than under Adam from the same
    start, and a run killed after its checkpoint resumes bit-identical to an uninterrupted one."""

    def norm(policy: Policy) -> float:
        return sum(float(p.detach().square().sum()) for p in policy.model.parameters())

    plain = Trainer(make_config(steps=5, lr=1e-3, out=make_config().out / "adam"))
    decayed_cfg = make_config(steps=5, lr=1e-3, weight_decay=5.0, out=make_config().out / "w")
    decayed = Trainer(decayed_cfg).fit(dataset_dir)
    assert norm(decayed) < 0.99 * norm(plain.fit(dataset_dir))

    def kill(policy: Policy, step: int) -> dict[str, float]:
        raise KeyboardInterrupt

    killed = make_config(
        steps=5, lr=1e-3, weight_decay=5.0, checkpoint_every=2, out=make_config().out / "k"
    )
    with pytest.raises(KeyboardInterrupt):
        Trainer(killed).fit(dataset_dir, eval_fn=kill, eval_every=3)
    resumed = Trainer(dataclasses.replace(killed, resume=True)).fit(dataset_dir)
    for key, value in decayed.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key
    with pytest.raises(ConfigError, match=r"weight_decay=-0\.1"):
        make_config(weight_decay=-0.1)


@pytest.mark.parametrize(
    ("regime", "terms", "modes"),
    [
        ("prism", {"bc_onboard", "bc_privileged", "align"}, ("onboard", "privileged")),
        ("two-stage", {"bc_onboard", "align"}, ("onboard", "privileged")),
        ("onboard-bc", {"bc_onboard"}, ("onboard",)),
        ("privileged-bc", {"bc_privileged"}, ("privileged",)),
    ],
)
def test_each_regime_trains_and_acts(
    regime: str, terms: set[str], modes: tuple[str, ...], dataset_dir: Path, make_config: MakeConfig
) -> None:
    """Each regime logs its own loss terms, and its policy acts in the modes it trained."""
    cfg = make_config(regime=regime, steps=4)
    policy = Trainer(cfg).fit(dataset_dir)
    last = train_records(cfg.out)[-1]
    assert terms <= set(last) and all(np.isfinite(last[t]) for t in terms)
    obs = random_observation(batch=2)
    for mode in ("onboard", "privileged"):
        if mode in modes:
            assert policy.act(obs, mode=mode).shape == (2, 8)  # type: ignore[arg-type]
        else:
            with pytest.raises(ConfigError, match=f"regime {regime!r} does not train"):
                policy.act(obs, mode=mode)  # type: ignore[arg-type]


def test_two_stage_trains_teacher_then_frozen_student(
    dataset_dir: Path, make_config: MakeConfig
) -> None:
    """Stage I moves only P, M, π; stage II moves only R."""
    snapshots: dict[int, dict[str, torch.Tensor]] = {}

    def snapshot(policy: Policy, step: int) -> dict[str, float]:
        snapshots[step] = {k: v.clone() for k, v in policy.model.state_dict().items()}
        return {}

    cfg = make_config(regime="two-stage", steps=6, teacher_steps=3)
    Trainer(cfg).fit(dataset_dir, eval_fn=snapshot, eval_every=1)
    stages = [r["stage"] for r in train_records(cfg.out)]
    assert stages == ["teacher"] * 3 + ["student"] * 3

    def moved(a: int, b: int, prefix: str) -> bool:
        keys = [k for k in snapshots[a] if k.startswith(prefix)]
        return any(not torch.equal(snapshots[a][k], snapshots[b][k]) for k in keys)

    teacher = ("privileged_encoder", "morph_encoder", "head")
    assert all(moved(1, 3, p) for p in teacher) and not moved(1, 3, "onboard_encoder")
    assert not any(moved(3, 6, p) for p in teacher) and moved(3, 6, "onboard_encoder")


def test_eval_callback_is_called_and_logged(dataset_dir: Path, make_config: MakeConfig) -> None:
    """eval_fn runs every eval_every steps; its metrics land in metrics.jsonl."""
    calls = []

    def evaluate(policy: Policy, step: int) -> dict[str, float]:
        calls.append(step)
        return {"success_rate": step / 10}

    cfg = make_config(steps=6)
    Trainer(cfg).fit(dataset_dir, eval_fn=evaluate, eval_every=2)
    assert calls == [2, 4, 6]
    logged = [
        (r["step"], r["eval/success_rate"]) for r in metrics(cfg.out) if "eval/success_rate" in r
    ]
    assert logged == [(2, 0.2), (4, 0.4), (6, 0.6)]


def test_workers_feed_the_same_batches(dataset_dir: Path, make_config: MakeConfig) -> None:
    """Two loader workers give the same losses as loading in-process."""
    losses = []
    for workers in (0, 2):
        cfg = make_config(steps=3, num_workers=workers, out=make_config().out / str(workers))
        Trainer(cfg).fit(dataset_dir)
        losses.append([r["loss"] for r in train_records(cfg.out)])
    assert losses[0] == losses[1]


def test_targeted_policy_on_a_fixed_design(tmp_path: Path, make_config: MakeConfig) -> None:
    """A fixed-design dataset (π^T) trains: the constant morphology is only centred."""
    path = write_shard(tmp_path / "fixed.hdf5", num_episodes=2, steps=10, morph=[0.05] * 7)
    cfg = make_config(steps=3)
    policy = Trainer(cfg).fit(path)
    assert policy.stats.morph_std == (1.0,) * 7
    assert all(np.isfinite(r["loss"]) for r in train_records(cfg.out))


def test_snapshots_keep_each_step_and_change_nothing(
    dataset_dir: Path, make_config: MakeConfig
) -> None:
    """snapshot_every keeps a loadable copy of every N-th step; the training is the same."""
    plain = make_config(steps=6, out=make_config().out / "plain")
    policy_plain = Trainer(plain).fit(dataset_dir)
    kept = make_config(steps=4, snapshot_every=2, out=make_config().out / "kept")
    Trainer(kept).fit(dataset_dir)
    # resumed with snapshots further on: steps 5 and 6 are trained, step 6 kept
    resumed = dataclasses.replace(kept, steps=6, snapshot_every=3, resume=True)
    policy_kept = Trainer(resumed).fit(dataset_dir)

    assert [p.name for p in snapshots(kept.out)] == ["step-000002", "step-000004", "step-000006"]
    assert snapshot_folder(kept.out, 4) == kept.out / "snapshots" / "step-000004"
    for key, value in policy_plain.model.state_dict().items():
        assert torch.equal(value, policy_kept.model.state_dict()[key]), key
    obs = random_observation(batch=3)
    last = load_policy(snapshot_folder(kept.out, 6))
    assert last.step == 6
    np.testing.assert_array_equal(last.act(obs), policy_plain.act(obs))
    early = load_policy(snapshots(kept.out)[0])
    assert early.step == 2 and not np.array_equal(early.act(obs), last.act(obs))
    assert snapshots(plain.out) == []
    with pytest.raises(ConfigError, match="snapshot_every=-1"):
        make_config(snapshot_every=-1)


def test_resume_keeps_the_saved_statistics(
    dataset_dir: Path, tiny_dir: Path, make_config: MakeConfig
) -> None:
    """Statistics are computed once: a resumed run keeps them, whatever the data."""
    cfg = make_config(steps=2)
    Trainer(cfg).fit(dataset_dir)
    before = (cfg.out / "stats.json").read_text()
    policy = Trainer(make_config(steps=3, resume=True)).fit(tiny_dir)
    assert (cfg.out / "stats.json").read_text() == before and policy.stats.num_samples == 60


# --- bad runs and checkpoints ------------------------------------------------------------------


def test_existing_run_needs_resume(dataset_dir: Path, make_config: MakeConfig) -> None:
    """Training into a folder that holds a run, without resume, is refused."""
    Trainer(make_config(steps=1)).fit(dataset_dir)
    with pytest.raises(ConfigError, match=r"already holds a run.*--resume"):
        Trainer(make_config(steps=2)).fit(dataset_dir)


def test_resume_with_another_config_names_the_field(
    dataset_dir: Path, make_config: MakeConfig
) -> None:
    """Resuming with another learning rate names lr and both values."""
    Trainer(make_config(steps=1)).fit(dataset_dir)
    with pytest.raises(ConfigError, match=r"lr: saved 0\.0003, given 0\.001"):
        Trainer(make_config(steps=2, lr=1e-3, resume=True)).fit(dataset_dir)


def test_truncated_checkpoint(dataset_dir: Path, make_config: MakeConfig) -> None:
    """A checkpoint cut short gives a CheckpointError, on load and on resume."""
    cfg = make_config(steps=1)
    Trainer(cfg).fit(dataset_dir)
    path = cfg.out / "checkpoint.pt"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_policy(cfg.out)
    with pytest.raises(CheckpointError, match="truncated"):
        Trainer(make_config(steps=2, resume=True)).fit(dataset_dir)


def test_foreign_checkpoints(tmp_path: Path) -> None:
    """Another torch file, a pickled object and a text file are refused."""
    torch.save({"state_dict": {"w": torch.zeros(2)}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a prism checkpoint"):
        load_policy(tmp_path / "other.pt")
    torch.save({"format": "prism-checkpoint", "obj": Path("x")}, tmp_path / "code.pt")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_policy(tmp_path / "code.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_policy(tmp_path / "text.pt")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_policy(tmp_path / "missing")


def test_newer_checkpoint_version(dataset_dir: Path, make_config: MakeConfig) -> None:
    """A checkpoint of another format_version names the supported one."""
    cfg = make_config(steps=1)
    Trainer(cfg).fit(dataset_dir)
    payload = torch.load(cfg.out / "checkpoint.pt", weights_only=True)
    torch.save({**payload, "format_version": 2}, cfg.out / "v2.pt")
    with pytest.raises(CheckpointError, match="format_version 2 is not supported"):
        load_policy(cfg.out / "v2.pt")


def test_checkpoint_of_dataset_format_1_is_named(
    dataset_dir: Path, make_config: MakeConfig
) -> None:
    """A policy trained on 35 privileged numbers (dataset format 1, before ee_cmd) is refused with
    what to do, not with a shape mismatch."""
    cfg = make_config(steps=1)
    Trainer(cfg).fit(dataset_dir)
    payload = torch.load(cfg.out / "checkpoint.pt", weights_only=True)
    stats = json.loads(payload["stats"])
    stats["privileged_mean"], stats["privileged_std"] = [0.0] * 35, [1.0] * 35
    torch.save({**payload, "stats": json.dumps(stats)}, cfg.out / "old.pt")
    with pytest.raises(CheckpointError, match=r"trained on 35 privileged numbers.*reads 42"):
        load_policy(cfg.out / "old.pt")


def test_image_size_must_match_the_resumed_run(
    dataset_dir: Path, tmp_path: Path, make_config: MakeConfig
) -> None:
    """Resuming on images of another size is refused."""
    Trainer(make_config(steps=1)).fit(dataset_dir)
    other = write_shard(tmp_path / "big.hdf5", num_episodes=1, steps=4, image_size=48)
    with pytest.raises(DatasetError, match=r"48 px.*32 px"):
        Trainer(make_config(steps=2, resume=True)).fit(other)


def test_default_threads_leave_a_core_per_loader_worker():
    """0 threads means the cores the DataLoader workers leave free, never fewer than one."""
    import os

    from prism.trainer import default_threads

    cores = len(os.sched_getaffinity(0))
    assert default_threads(0) == cores
    assert default_threads(1) == max(1, cores - 1)
    assert default_threads(cores + 5) == 1


def test_state_head_learns_the_hand_position(tiny_dir: Path, make_config: MakeConfig) -> None:
    """With weight_state the head's error on the `ee` entries of 16 samples falls below a fifth."""
    cfg = make_config(
        steps=150,
        batch_size=16,
        lr=2e-3,
        log_every=10,
        weight_state=1.0,
        model=ModelConfig(embed_dim=32, morph_dim=8, hidden_dim=128, state_head=("ee",)),
        augment=AugmentConfig(prob=0.0),
    )
    policy = Trainer(cfg).fit(tiny_dir)
    records = train_records(cfg.out)
    assert records[-1]["state"] < 0.2 * records[0]["state"]
    assert policy.model.state_columns.tolist() == list(range(8, 17))  # after joints (8)
    assert load_policy(cfg.out).model.state_head is not None


def test_options_beyond_the_paper_train_and_load_back(
    tiny_dir: Path, make_config: MakeConfig
) -> None:
    """FiLM, proprioception for R and the random shift train together, and the saved run acts as
    the trained network did (the new fields travel in config.json)."""
    cfg = make_config(
        steps=20,
        batch_size=8,
        model=ModelConfig(hidden_dim=32, task_film=True, onboard_state=("joints", "ee_cmd")),
        augment=AugmentConfig(shift=3),
    )
    policy = Trainer(cfg).fit(tiny_dir)
    loaded = load_policy(cfg.out)
    assert loaded.config.augment.shift == 3 and loaded.model.cfg.onboard_state == (
        "joints",
        "ee_cmd",
    )
    film = loaded.model.onboard_encoder.film
    assert film is not None and any(bool(p.abs().sum() > 0) for p in film.parameters())  # trained
    obs = random_observation(batch=2, seed=9)
    np.testing.assert_allclose(loaded.act(obs), policy.act(obs), atol=1e-6, rtol=0)


def test_state_weight_without_a_head_is_refused(make_config: MakeConfig) -> None:
    """weight_state > 0 with no state head is a ConfigError that says what to set."""
    with pytest.raises(ConfigError, match="state-head"):
        make_config(weight_state=1.0)
    with pytest.raises(ConfigError, match="'hand'"):
        ModelConfig(state_head=("hand",))


def test_target_rotation_learns_the_goal_orientation(
    tiny_dir: Path, make_config: MakeConfig
) -> None:
    """rotation_action="target": both policies' quaternions approach the privileged ee_goal
    orientation of each sample (not the action's turn), and the loaded policy says so."""
    from prism.data import EE_GOAL_QUAT, PrismDataset

    dataset = PrismDataset(tiny_dir)
    batch = dataset[list(range(len(dataset)))]
    goal = batch["privileged"][:, EE_GOAL_QUAT]
    goal = goal / np.linalg.norm(goal, axis=1, keepdims=True)

    def angle(a: np.ndarray, b: np.ndarray) -> float:
        dots = np.clip(np.abs(np.sum(a * b, axis=1)), 0.0, 1.0)
        return float(np.mean(2 * np.arccos(dots)))

    errors = {}
    for mode in ("delta", "target"):
        cfg = make_config(
            steps=150,
            batch_size=16,
            lr=2e-3,
            rotation_action=mode,
            out=make_config().out / mode,
            model=ModelConfig(embed_dim=32, morph_dim=8, hidden_dim=128),
            augment=AugmentConfig(prob=0.0),
        )
        Trainer(cfg).fit(dataset)
        policy = load_policy(cfg.out)
        assert policy.rotation_action == mode
        obs = {k: batch[k] for k in ("image", "goal", "task", "morph")}
        splits = np.cumsum(list(PRIVILEGED_SIZES.values()))[:-1]
        obs["privileged"] = dict(zip(PRIVILEGED_KEYS, np.split(batch["privileged"], splits, 1)))
        errors[mode] = angle(policy.act(obs, mode="privileged")[:, 3:7], goal)
    assert errors["target"] < 0.3 * errors["delta"], errors


def test_target_rotation_labels_come_from_ee_goal() -> None:
    """with_target_rotation swaps only the quaternion, from the ee_goal columns of the raw state."""
    from prism.data import EE_GOAL_QUAT, with_target_rotation

    rng = np.random.default_rng(0)
    batch = {
        "action": torch.tensor(rng.normal(size=(4, 8)), dtype=torch.float32),
        "privileged": torch.tensor(rng.normal(size=(4, 42)), dtype=torch.float32),
    }
    out = with_target_rotation(batch)
    assert EE_GOAL_QUAT == [20, 21, 22, 23]  # joints 8, ee 9, then ee_goal xyz (17–19)
    torch.testing.assert_close(out["action"][:, 3:7], batch["privileged"][:, 20:24])
    torch.testing.assert_close(out["action"][:, [0, 1, 2, 7]], batch["action"][:, [0, 1, 2, 7]])
    with pytest.raises(ConfigError, match="rotation_action"):
        PRISMConfig(rotation_action="absolute")  # type: ignore[arg-type]
