"""Action chunks with temporal ensembling (`model.action_chunk`, ACT): labels, loss, acting, eval."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from prism_synthetic import random_observation, write_shard

from prism import (
    ChunkFollower,
    ConfigError,
    DatasetError,
    ModelConfig,
    ObservationError,
    PolicyEnsemble,
    PRISMConfig,
    PrismDataset,
    ShapeError,
    Trainer,
    bc_loss,
    load_policy,
    temporal_ensemble,
)
from prism.augment import augment_images
from prism.checkpoint import CHECKPOINT_NAME
from prism.data import EE_GOAL_QUAT, PERTURBED, RELABELLED, with_target_rotation
from prism.losses import quaternion_angle
from prism.model import build_model
from prism.trainer import step_seed

MakeConfig = Callable[..., PRISMConfig]
SMALL = {"embed_dim": 16, "morph_dim": 8, "hidden_dim": 32}


def _turn(angle: float) -> np.ndarray:
    """The quaternion wxyz of a turn of `angle` [rad] about z."""
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


# ------------------------------------------------------------------ config
@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"action_chunk": 0}, r"model.action_chunk=0 must be an integer >= 1"),
        ({"action_chunk": 2.5}, r"model.action_chunk=2.5 must be an integer >= 1"),
        ({"action_chunk": True}, r"model.action_chunk=True must be an integer >= 1"),
        ({"chunk_weight_m": math.inf}, r"model.chunk_weight_m=inf must be a finite number"),
        ({"chunk_weight_m": math.nan}, r"model.chunk_weight_m=nan must be a finite number"),
        ({"chunk_weight_m": True}, r"model.chunk_weight_m=True must be a finite number"),
    ],
)
def test_bad_chunk_options_are_refused(fields: dict, message: str) -> None:
    """A chunk length below 1 or not an integer, or an infinite or NaN m, names the value."""
    with pytest.raises(ConfigError, match=message):
        ModelConfig(**fields)


def test_config_without_chunk_fields_reads_as_one_action() -> None:
    """A config written before the option (no chunk keys) is the paper's one action."""
    data = PRISMConfig().to_dict()
    for key in ("action_chunk", "chunk_weight_m"):
        del data["model"][key]
    model = PRISMConfig.from_dict(data).model
    assert (model.action_chunk, model.chunk_weight_m) == (1, 0.01)
    chunked = PRISMConfig(model=ModelConfig(action_chunk=8))
    assert PRISMConfig.from_dict(chunked.to_dict()).model.action_chunk == 8


# ------------------------------------------------------------------ dataset
@pytest.fixture(scope="module")
def chunk_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two expert episodes (T = 5, 7; no `source`, as old shards), a perturbed one (T = 6) and a
    failed DAgger rollout (T = 4), in two shards."""
    root = tmp_path_factory.mktemp("chunks")
    write_shard(root / "shard_000.hdf5", num_episodes=2, steps=[5, 7], seed=0)
    write_shard(root / "shard_001.hdf5", num_episodes=2, steps=[6, 4], seed=1, first_episode_seed=2)
    with h5py.File(root / "shard_001.hdf5", "r+") as f:
        f["data/demo_0"].attrs["source"] = PERTURBED
        f["data/demo_1"].attrs["source"] = RELABELLED
        f["data/demo_1"].attrs["success"] = False
    return root


def _recorded(root: Path) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """Per episode, in the reader's order: its actions (T, 8), its ee_goal orientations (T, 4)
    and whether it is a trajectory, read straight from the files."""
    episodes = []
    for path in sorted(root.glob("*.hdf5")):
        with h5py.File(path, "r") as f:
            for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])):
                g = f["data"][name]
                goal = g["obs/privileged/ee_goal"][:, 3:7]
                episodes.append((g["actions"][:], goal, g.attrs.get("source", "expert")))
    return [(a, q, source not in (PERTURBED, RELABELLED)) for a, q, source in episodes]


def test_chunk_labels_are_the_next_recorded_actions(chunk_dir: Path) -> None:
    """Slot j of step t is the episode's recorded action t + j, masked beyond the episode's end
    and, for perturbed frames and DAgger rollouts, beyond slot 0."""
    k = 3
    dataset = PrismDataset(chunk_dir, action_chunk=k, load_images=False)
    batch = dataset[np.arange(len(dataset))]
    assert batch["action_chunk"].shape == (22, k, 8) and batch["action_chunk_mask"].shape == (22, k)
    row = 0
    for actions, goals, trajectory in _recorded(chunk_dir):
        for t in range(len(actions)):
            for j in range(k):
                valid = t + j < len(actions) and (trajectory or j == 0)
                assert batch["action_chunk_mask"][row, j] == float(valid), (row, j)
                if valid:
                    np.testing.assert_array_equal(batch["action_chunk"][row, j], actions[t + j])
                    goal = batch["action_chunk_ee_goal_quat"][row, j]
                    np.testing.assert_array_equal(goal, goals[t + j])
            row += 1
    assert row == len(dataset)
    np.testing.assert_array_equal(batch["action_chunk"][:, 0], batch["action"])
    one = dataset[4]  # the last step of the first episode: only slot 0
    assert one["action_chunk"].shape == (k, 8) and one["action_chunk_mask"].tolist() == [1, 0, 0]


def test_one_action_datasets_carry_no_chunk_and_chunks_share_the_arrays(chunk_dir: Path) -> None:
    """k = 1 batches are as before; `with_action_chunk` copies no array."""
    dataset = PrismDataset(chunk_dir, load_images=False)
    assert set(dataset[[0, 1]]) == {"goal", "task", "morph", "privileged", "action"}
    chunked = dataset.with_action_chunk(4)
    assert chunked.lowdim["action"] is dataset.lowdim["action"] and dataset.action_chunk == 1
    assert chunked.with_action_chunk(4) is chunked
    with pytest.raises(ConfigError, match=r"action_chunk=0 must be an integer >= 1"):
        dataset.with_action_chunk(0)


def test_target_rotation_labels_each_slot_with_its_own_step(chunk_dir: Path) -> None:
    """`with_target_rotation` gives slot j the ee_goal orientation of step t + j; xyz and finger
    stay the recorded ones."""
    batch = PrismDataset(chunk_dir, action_chunk=2, load_images=False)[[0, 1, 2]]
    out = with_target_rotation(batch)
    chunk = out["action_chunk"].numpy()
    privileged = batch["privileged"]
    np.testing.assert_array_equal(chunk[:2, 1, 3:7], privileged[1:3][:, EE_GOAL_QUAT])
    np.testing.assert_array_equal(out["action"].numpy()[:, 3:7], privileged[:, EE_GOAL_QUAT])
    np.testing.assert_array_equal(chunk[..., :3], batch["action_chunk"][..., :3])


# ------------------------------------------------------------------ loss
def _bc_loss_before(pred: torch.Tensor, target: torch.Tensor, w: float) -> torch.Tensor:
    """`bc_loss` as it was before action chunks (verbatim), the reference of k = 1."""
    linear = torch.cat([pred[..., 0:3], pred[..., 7:8]], dim=-1)
    linear_target = torch.cat([target[..., 0:3], target[..., 7:8]], dim=-1)
    mse = (linear - linear_target).square().mean(dim=-1)
    rotation = quaternion_angle(pred[..., 3:7], target[..., 3:7])
    return (mse + w * rotation).mean()


@pytest.mark.parametrize("rotation_action", ["delta", "target"])
def test_one_action_loss_is_the_loss_before_chunks(
    dataset_dir: Path, make_config: MakeConfig, rotation_action: str
) -> None:
    """With k = 1 the trainer's BC terms equal, bit for bit, the pre-chunk computation on a fixed
    batch; the masked chunk path with one slot gives the same number."""
    cfg = make_config(weight_rotation=3.0, rotation_action=rotation_action)
    dataset = PrismDataset(dataset_dir)
    torch.manual_seed(0)
    model = build_model(cfg.model, dataset.statistics(), "cpu")
    batch = {k: torch.from_numpy(v) for k, v in dataset[np.arange(8)].items()}
    generator = torch.Generator().manual_seed(step_seed(cfg.seed, 1))
    terms = Trainer(cfg)._losses(model, batch, "prism", generator)

    labelled = with_target_rotation(dict(batch)) if rotation_action == "target" else batch
    inputs = model.prepare(labelled)
    generator.manual_seed(step_seed(cfg.seed, 1))
    inputs["image"] = augment_images(inputs["image"], cfg.augment, generator)
    with torch.no_grad():
        z_m = model.encode_morph(inputs)
        z_r, z_p = model.encode_onboard(inputs), model.encode_privileged(inputs)
        pred_r = model.head(torch.cat([z_r, z_m], dim=-1))
        pred_p = model.head(torch.cat([z_p, z_m], dim=-1))
    target = inputs["action"]
    assert torch.equal(terms["bc_onboard"].detach(), _bc_loss_before(pred_r, target, 3.0))
    assert torch.equal(terms["bc_privileged"].detach(), _bc_loss_before(pred_p, target, 3.0))
    ones = torch.ones(8, 1)
    one_slot = bc_loss(pred_r[:, None], target[:, None], 3.0, ones)
    assert torch.equal(one_slot, _bc_loss_before(pred_r, target, 3.0))


def test_chunked_head_refuses_batches_without_chunk_labels(
    dataset_dir: Path, make_config: MakeConfig
) -> None:
    """A k = 4 head on one-action batches is an error that says how to make chunked ones."""
    cfg = make_config(model=ModelConfig(**SMALL, action_chunk=4))
    dataset = PrismDataset(dataset_dir)
    model = build_model(cfg.model, dataset.statistics(), "cpu")
    batch = {k: torch.from_numpy(v) for k, v in dataset[np.arange(4)].items()}
    with pytest.raises(DatasetError, match=r"action_chunk=4 needs batches with action_chunk"):
        Trainer(cfg)._losses(model, batch, "prism", torch.Generator())


def test_chunk_loss_averages_each_sample_over_its_valid_slots() -> None:
    """Per sample the mean of L_BC over the slots its mask keeps, then the batch mean; a masked
    slot's error counts for nothing."""
    target = torch.zeros(2, 3, 8)
    target[..., 3] = 1.0  # identity turns
    pred = target.clone()
    pred[0, :, 0] = torch.tensor([1.0, 2.0, 30.0])  # x errors; slot 2 is masked
    pred[1, 0, 0] = 2.0
    pred[1, 0, 3:7] = torch.as_tensor(_turn(0.2), dtype=torch.float32)
    pred[1, 1:, 0] = 50.0  # masked
    mask = torch.tensor([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    # sample 0: (1/4 + 4/4) / 2; sample 1: 4/4 + 2 · 0.2 (the mse is over xyz and finger)
    expected = ((0.25 + 1.0) / 2 + (1.0 + 2.0 * 0.2)) / 2
    assert bc_loss(pred, target, 2.0, mask).item() == pytest.approx(expected, rel=1e-5)
    with pytest.raises(ShapeError, match=r"mask must be \(B, k\).*mask \(2, 3\) for pred \(2, 8\)"):
        bc_loss(pred[:, 0], target[:, 0], 1.0, mask)


# ------------------------------------------------------------------ training and acting
@pytest.fixture(scope="module")
def chunk_runs(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """3-step runs on the synthetic data with target rotations: `k4` and `k4s1` (action_chunk 4,
    seeds 0 and 1) and `k1` (the paper's one action)."""
    root = tmp_path_factory.mktemp("chunk_runs")
    runs = {}
    for name, chunk, seed in (("k4", 4, 0), ("k4s1", 4, 1), ("k1", 1, 0)):
        cfg = PRISMConfig(
            out=root / name,
            steps=3,
            batch_size=8,
            seed=seed,
            num_workers=0,
            log_every=1,
            progress=False,
            rotation_action="target",
            model=ModelConfig(**SMALL, action_chunk=chunk),
        )
        Trainer(cfg).fit(dataset_dir)
        runs[name] = cfg.out
    return runs


def test_chunked_run_trains_loads_and_acts_in_chunks(chunk_runs: dict[str, Path]) -> None:
    """A k = 4 run logs finite losses; its checkpoint loads; `act_chunk` gives (B, 4, 8) env
    actions with unit quaternions, whose slot 0 is `act`'s action."""
    records = [json.loads(line) for line in (chunk_runs["k4"] / "metrics.jsonl").open()]
    assert len(records) == 3 and all(math.isfinite(r["bc_onboard"]) for r in records)
    policy = load_policy(chunk_runs["k4"])
    assert policy.action_chunk == 4 and policy.model.head[-1].out_features == 32
    obs = random_observation(batch=3)
    for mode in ("onboard", "privileged"):
        chunk = policy.act_chunk(obs, mode)  # type: ignore[arg-type]
        assert chunk.shape == (3, 4, 8) and chunk.dtype == np.float32
        np.testing.assert_allclose(np.linalg.norm(chunk[..., 3:7], axis=-1), 1.0, atol=1e-5)
        assert np.all((chunk[..., 7] >= 0) & (chunk[..., 7] <= 1))
        np.testing.assert_allclose(policy.act(obs, mode), chunk[:, 0], atol=1e-6)  # type: ignore[arg-type]
        assert not np.allclose(chunk[:, 0], chunk[:, 1])  # the slots are different outputs
    assert policy.act_chunk(random_observation(), "onboard").shape == (4, 8)


def test_checkpoint_written_before_the_option_loads(
    chunk_runs: dict[str, Path], tmp_path: Path
) -> None:
    """A checkpoint whose config has no chunk fields loads as the one-action policy it was."""
    payload = torch.load(chunk_runs["k1"] / CHECKPOINT_NAME, weights_only=True)
    config = json.loads(payload["config"])
    for key in ("action_chunk", "chunk_weight_m"):
        del config["model"][key]
    payload["config"] = json.dumps(config)
    old = tmp_path / CHECKPOINT_NAME
    torch.save(payload, old)
    policy, current = load_policy(old), load_policy(chunk_runs["k1"])
    assert policy.action_chunk == 1
    obs = random_observation(batch=2)
    np.testing.assert_array_equal(policy.act(obs), current.act(obs))
    assert policy.act_chunk(obs).shape == (2, 1, 8)


def test_ensemble_of_chunked_policies(chunk_runs: dict[str, Path]) -> None:
    """An ensemble's chunk is its members' combined slot by slot; members with another chunk
    length are refused, naming both."""
    members = [load_policy(chunk_runs["k4"]), load_policy(chunk_runs["k4s1"])]
    ensemble = PolicyEnsemble(members)
    obs = random_observation(batch=2)
    chunk = ensemble.act_chunk(obs)
    assert chunk.shape == (2, 4, 8) and ensemble.action_chunk == 4
    mean_xyz = (members[0].act_chunk(obs)[..., :3] + members[1].act_chunk(obs)[..., :3]) / 2
    np.testing.assert_allclose(chunk[..., :3], mean_xyz, atol=1e-6)
    with pytest.raises(ConfigError, match=r"model.action_chunk: 4 .* against 1"):
        PolicyEnsemble([members[0], load_policy(chunk_runs["k1"])])


# ------------------------------------------------------------------ temporal ensembling
def test_temporal_ensemble_is_the_weighted_mean_of_this_steps_predictions() -> None:
    """Three chunks made 2, 1 and 0 steps ago: their slots 2, 1, 0 weighed exp(−m·i), oldest
    first; the quaternions (one given as −q) are the weighted mean turned to one hemisphere."""
    m, k = 0.5, 4
    chunks = np.zeros((3, k, 8))
    chunks[..., 3] = 1.0
    picks = [(0, 2, 0.01, 0.2, 1.0), (1, 1, 0.04, 0.4, 0.0), (2, 0, 0.07, 0.6, 1.0)]
    for i, slot, x, angle, finger in picks:
        chunks[i, slot, 0], chunks[i, slot, 7] = x, finger
        chunks[i, slot, 3:7] = _turn(angle) * (-1 if i == 1 else 1)
    w = np.exp(-m * np.arange(3))  # 1, 0.607, 0.368
    out = temporal_ensemble(chunks, m)
    assert out[0] == pytest.approx((w @ [0.01, 0.04, 0.07]) / w.sum(), rel=1e-6)
    assert out[7] == pytest.approx((w @ [1.0, 0.0, 1.0]) / w.sum(), rel=1e-6)
    quat = sum(wi * _turn(a) for wi, a in zip(w, (0.2, 0.4, 0.6), strict=True))
    np.testing.assert_allclose(out[3:7], quat / np.linalg.norm(quat), atol=1e-6)
    np.testing.assert_array_equal(temporal_ensemble(chunks[:1], m), chunks[0, 0].astype(np.float32))


def test_follower_ensembles_per_slot_and_resets(chunk_runs: dict[str, Path]) -> None:
    """Each slot keeps its own last k chunks; a reset slot starts again from its new chunk's
    first action while the other slot goes on."""
    follower = ChunkFollower(load_policy(chunk_runs["k4"]), n_slots=2)
    rng = np.random.default_rng(0)
    made = rng.normal(size=(6, 2, 4, 8)).astype(np.float32)  # (step, slot, k, 8)
    made[..., 3:7] /= np.linalg.norm(made[..., 3:7], axis=-1, keepdims=True)
    for step in range(5):
        out = follower.follow(made[step], [0, 1])
    for slot in (0, 1):  # at step 4 the last 4 chunks: those of steps 1 … 4
        np.testing.assert_allclose(out[slot], temporal_ensemble(made[1:5, slot], 0.01), atol=1e-6)
    follower.reset(0)
    out = follower.follow(made[5, :1], [0])  # slot 0 alone this step
    np.testing.assert_allclose(out[0], made[5, 0, 0], atol=1e-6)
    out = follower.follow(made[5, 1:], [1])
    np.testing.assert_allclose(out[0], temporal_ensemble(made[2:6, 1], 0.01), atol=1e-6)
    with pytest.raises(ObservationError, match=r"one chunk \(4, 8\) per distinct slot"):
        follower.follow(made[0], [1, 1])


def test_follower_acts_through_the_policy(chunk_runs: dict[str, Path]) -> None:
    """k = 4: the first step is the chunk's slot 0, the second the ensemble of two chunks; k = 1:
    `policy.act` exactly."""
    policy = load_policy(chunk_runs["k4"])
    obs = random_observation(batch=2)
    chunk = policy.act_chunk(obs)
    follower = ChunkFollower(policy, 2)
    np.testing.assert_allclose(follower.act(obs, [0, 1]), chunk[:, 0], atol=1e-6)
    second = follower.act(obs, [0, 1])
    for slot in (0, 1):
        expected = temporal_ensemble(np.stack([chunk[slot], chunk[slot]]), policy.chunk_weight_m)
        np.testing.assert_allclose(second[slot], expected, atol=1e-6)
    assert not np.allclose(second, chunk[:, 0])
    one = load_policy(chunk_runs["k1"])
    np.testing.assert_array_equal(ChunkFollower(one, 2).act(obs, [0, 1]), one.act(obs))


# ------------------------------------------------------------------ the evaluator
def test_sources_agree_with_morphgym() -> None:
    """The sources prism reads as non-trajectories are the ones morphgym writes."""
    from morphgym.dataset import SOURCES
    from morphgym.perturb import SOURCE

    assert PERTURBED == SOURCE and RELABELLED in SOURCES


@pytest.mark.parametrize("execute", ["ensemble", "first"])
def test_evaluator_follows_a_chunked_policy(chunk_runs: dict[str, Path], execute: str) -> None:
    """Two reach episodes in one env slot: the evaluator's outcomes are those of a hand-rolled
    loop with a `ChunkFollower` reset at each episode start; with `chunk_execute="first"` those
    of `policy.act`, each step's chunk's first action."""
    import gymnasium as gym  # the simulator joins only here: prism's tests run without it

    import morphgym
    from optimize.evaluate import evaluate

    run = chunk_runs["k4"]
    result = evaluate(
        str(run), None, "reach", 2, image_size=32, envs_per_worker=1, chunk_execute=execute
    )
    policy = load_policy(run)
    env = gym.make(
        morphgym.ENV_IDS["reach"], morph=None, image_size=32, rotation_action=policy.rotation_action
    )
    follower = ChunkFollower(policy, 1)
    finals, steps = [], []
    for seed in result.seeds:
        obs, _ = env.reset(seed=seed)
        follower.reset(0)
        n, done = 0, False
        while not done:
            action = follower.act(obs, 0) if execute == "ensemble" else policy.act(obs)
            obs, _, terminated, truncated, info = env.step(action)
            n, done = n + 1, terminated or truncated
        finals.append({k: float(v) for k, v in info["terms"].items()})
        steps.append(n)
    env.close()
    assert result.seeds == (0, 1) and result.steps == tuple(steps)
    assert result.final == tuple(finals)


def test_first_execution_is_the_chunks_first_action(chunk_runs: dict[str, Path]) -> None:
    """`execute="first"` acts with slot 0 of each step's chunk, without history: `policy.act`;
    the temporal ensemble differs from it once there is a history; a bad value is refused."""
    policy = load_policy(chunk_runs["k4"])
    first, ensembled = ChunkFollower(policy, 1, "first"), ChunkFollower(policy, 1)
    differs = False
    for seed in range(3):
        obs = random_observation(seed=seed)
        np.testing.assert_array_equal(first.act(obs, 0), policy.act(obs))
        differs |= not np.allclose(ensembled.act(obs, 0), policy.act(obs))
    assert differs
    with pytest.raises(ConfigError, match="execute='last'"):
        ChunkFollower(policy, 1, "last")  # type: ignore[arg-type]


def test_follower_m_overrides_the_policys_and_negative_m_favours_the_newest(
    chunk_runs: dict[str, Path],
) -> None:
    """`ChunkFollower(m=...)` ensembles with that m, not the policy's; a very negative m gives
    the newest chunk's prediction, a very positive one the oldest's; a non-finite m is refused."""
    policy = load_policy(chunk_runs["k4"])
    follower = ChunkFollower(policy, 1, m=-0.5)
    chunks = []
    for seed in range(3):
        obs = random_observation(seed=seed)
        chunks.append(policy.act_chunk(obs))
        expected = temporal_ensemble(np.stack(chunks), -0.5)
        np.testing.assert_allclose(follower.act(obs, 0), expected, atol=1e-6)
    stack = np.stack(chunks)  # (3, 4, 8): chunk i predicted this step in its slot 2 - i
    for m, prediction in ((-50.0, stack[2, 0]), (50.0, stack[0, 2])):
        action = temporal_ensemble(stack, m)
        linear = [0, 1, 2, 7]  # xyz, finger; the quaternion up to its sign (q and -q are one)
        np.testing.assert_allclose(action[linear], prediction[linear], atol=1e-5)
        assert abs(float(np.dot(action[3:7], prediction[3:7]))) == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(ConfigError, match="m=nan must be a finite number"):
        ChunkFollower(policy, 1, m=math.nan)
