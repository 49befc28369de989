"""The MAGIC network and `Policy.act` on env observations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from prism_synthetic import random_observation
from torch import nn

from prism import (
    ConfigError,
    MagicModel,
    ModelConfig,
    ObservationError,
    Policy,
    PRISMConfig,
    PrismDataset,
)
from prism.model import AddCoords
from prism.schema import flatten_privileged


@pytest.fixture(scope="module")
def policy(dataset_dir: Path) -> Policy:
    torch.manual_seed(0)
    stats = PrismDataset(dataset_dir).statistics()
    return Policy(MagicModel(ModelConfig(hidden_dim=32), stats).eval(), PRISMConfig())


@pytest.mark.parametrize("size", [24, 48, 150])
def test_embeddings_are_unit_vectors_for_any_image_size(policy: Policy, size: int) -> None:
    """z_R, z_P, z_M have norm 1 whatever H = W (adaptive pooling)."""
    model = policy.model
    batch = {"image": torch.zeros(2, size, size, 3, dtype=torch.uint8)}
    batch.update(
        {
            k: torch.zeros(2, w)
            for k, w in [("goal", 7), ("task", 4), ("morph", 7), ("privileged", 42)]
        }
    )
    inputs = model.prepare(batch)
    assert inputs["image"].is_contiguous(memory_format=torch.channels_last)
    for z in (
        model.encode_onboard(inputs),
        model.encode_privileged(inputs),
        model.encode_morph(inputs),
    ):
        torch.testing.assert_close(z.norm(dim=-1), torch.ones(2))


@pytest.mark.parametrize("mode", ["onboard", "privileged"])
def test_act_returns_env_actions(policy: Policy, mode: str) -> None:
    """An (8,) float32 action: unit quaternion, finger in [0, 1]."""
    action = policy.act(random_observation(), mode=mode)  # type: ignore[arg-type]
    assert action.shape == (8,) and action.dtype == np.float32
    assert np.linalg.norm(action[3:7]) == pytest.approx(1.0, abs=1e-5)
    assert 0.0 <= action[7] <= 1.0


@pytest.mark.parametrize("mode", ["onboard", "privileged"])
def test_batched_act_equals_single_act(policy: Policy, mode: str) -> None:
    """A batch of B observations gives the B single actions."""
    batch = random_observation(batch=3)
    actions = policy.act(batch, mode=mode)  # type: ignore[arg-type]
    assert actions.shape == (3, 8)
    for i in range(3):
        single = {
            k: ({kk: vv[i] for kk, vv in v.items()} if k == "privileged" else v[i])
            for k, v in batch.items()
        }
        np.testing.assert_allclose(actions[i], policy.act(single, mode=mode), atol=1e-5)  # type: ignore[arg-type]


def test_privileged_mode_ignores_the_image(policy: Policy) -> None:
    """π_P does not read the image: it may be absent."""
    obs = random_observation()
    del obs["image"]
    assert policy.act(obs, mode="privileged").shape == (8,)


def _training_path(model: MagicModel, obs: dict) -> np.ndarray:
    """π_R's actions the way training computes them: `prepare` (pixels / 255), then forward."""
    batch = {k: torch.tensor(np.array(v)) for k, v in obs.items() if k != "privileged"}
    if "privileged" in obs:  # as a dataset batch carries it (`model.onboard_state` reads it)
        batch["privileged"] = torch.from_numpy(flatten_privileged(obs["privileged"]))
    with torch.no_grad():
        inputs = model.prepare(batch)
        z = model.encode_onboard(inputs)
        return model.to_env_action(model.policy(z, model.encode_morph(inputs))).numpy()


@pytest.mark.parametrize(
    ("encoder", "coords"),
    [("small", False), ("wide", False), ("keypoint", False), ("small", True), ("keypoint", True)],
)
@pytest.mark.parametrize("size", [32, 150])
def test_act_computes_what_training_computes(
    dataset_dir: Path, encoder: str, coords: bool, size: int
) -> None:
    """`act` feeds raw pixels to `ImageEncoder.pixel_cnn` (first conv scaled by 1/255, centred
    input, CoordConv channels scaled by 255): the same actions as the training path, borders
    (zero padding) included."""
    torch.manual_seed(1)
    stats = PrismDataset(dataset_dir).statistics()
    stats = type(stats)(**{**stats.__dict__, "image_size": size})
    cfg = ModelConfig(image_encoder=encoder, hidden_dim=32, coord_channels=coords)
    model = MagicModel(cfg, stats).eval()
    obs = random_observation(batch=4, image_size=size, seed=3)
    actions = Policy(model, PRISMConfig()).act(obs)
    np.testing.assert_allclose(actions, _training_path(model, obs), atol=2e-5, rtol=0)


def test_encode_onboard_reads_raw_pixels_through_a_pixel_cnn(policy: Policy) -> None:
    """`prepare(pixels=True)` keeps the uint8 pixels as (B, 3, H, W); `encode_onboard` with a
    `pixel_cnn` copy reads them (the forward pass `act` runs) and gives the training path's z_R."""
    model = policy.model
    obs = random_observation(batch=3, seed=4)
    batch = {k: torch.tensor(np.array(v)) for k, v in obs.items() if k != "privileged"}
    with torch.no_grad():
        pixels = model.prepare(batch, pixels=True)
        assert pixels["image"].dtype == torch.uint8 and pixels["image"].shape == (3, 3, 32, 32)
        cnn = model.onboard_encoder.pixel_cnn()
        z = model.encode_onboard(pixels, cnn)
        torch.testing.assert_close(z, model.encode_onboard(model.prepare(batch)), atol=2e-5, rtol=0)


def test_bfloat16_act_is_close_to_float32(policy: Policy) -> None:
    """bfloat16 convolutions change the actions by rounding only; an unknown precision is named."""
    fast = Policy(policy.model, policy.config, precision="bfloat16")
    obs = random_observation(batch=4, seed=5)
    a16, a32 = fast.act(obs), policy.act(obs)
    assert not np.array_equal(a16, a32)  # the bfloat16 copy is in use
    np.testing.assert_allclose(a16, a32, atol=0.02, rtol=0)
    assert next(policy.model.onboard_encoder.cnn.parameters()).dtype == torch.float32
    with pytest.raises(ConfigError, match=r"'float16'.*\['float32', 'bfloat16'\]"):
        Policy(policy.model, policy.config, precision="float16")  # type: ignore[arg-type]


def test_act_follows_changes_to_the_weights(dataset_dir: Path) -> None:
    """The pixel CNN is a copy: after an in-place update of the weights (an optimiser step,
    `load_state_dict`), `act` uses the new ones, as the trainer's `eval_fn` expects."""
    torch.manual_seed(2)
    model = MagicModel(ModelConfig(hidden_dim=32), PrismDataset(dataset_dir).statistics()).eval()
    policy, obs = Policy(model, PRISMConfig()), random_observation(batch=2, seed=7)
    before = policy.act(obs)
    with torch.no_grad():
        for weight in model.onboard_encoder.cnn.parameters():
            weight.copy_(torch.randn_like(weight))
    after = policy.act(obs)
    assert np.abs(after - before).max() > 1e-2
    np.testing.assert_allclose(after, _training_path(model, obs), atol=2e-5, rtol=0)


def test_missing_key_is_named(policy: Policy) -> None:
    """An observation without goal names the required keys."""
    obs = random_observation()
    del obs["goal"]
    with pytest.raises(ObservationError, match=r"missing \['goal'\]"):
        policy.act(obs)


def test_wrong_image_size_is_named(policy: Policy) -> None:
    """An image of another size than the training images is refused."""
    with pytest.raises(
        ObservationError, match=r"image has shape \(48, 48, 3\); expected \(32, 32, 3\)"
    ):
        policy.act(random_observation(image_size=48))


def test_wrong_privileged_width_is_named(policy: Policy) -> None:
    """A privileged key of the wrong width names the key."""
    obs = random_observation()
    obs["privileged"]["ee"] = np.zeros(7, np.float32)
    with pytest.raises(ObservationError, match=r"privileged\['ee'\].*9"):
        policy.act(obs, mode="privileged")


def test_float_image_is_refused(policy: Policy) -> None:
    """Images must be uint8, as the env returns them."""
    obs = random_observation()
    obs["image"] = obs["image"].astype(np.float32)
    with pytest.raises(ObservationError, match="uint8"):
        policy.act(obs)


def test_unknown_mode(policy: Policy) -> None:
    """An unknown mode names the valid ones."""
    with pytest.raises(ConfigError, match=r"\['onboard', 'privileged'\]"):
        policy.act(random_observation(), mode="teacher")  # type: ignore[arg-type]


def test_wide_encoder_gives_unit_embeddings(dataset_dir: Path) -> None:
    """The GPU-sized CNN (GroupNorm, up to 256 channels) also works on small images."""
    dataset = PrismDataset(dataset_dir)
    model = MagicModel(ModelConfig(image_encoder="wide"), dataset.statistics())
    inputs = model.prepare({k: torch.as_tensor(v) for k, v in dataset[[0, 1]].items()})
    torch.testing.assert_close(model.encode_onboard(inputs).norm(dim=-1), torch.ones(2))
    widths = [m.out_channels for m in model.onboard_encoder.modules() if isinstance(m, nn.Conv2d)]
    assert widths == [32, 64, 128, 256, 256]


def test_coord_channels_tell_the_first_layer_where_it_is() -> None:
    """AddCoords appends x (left −1 … right +1) and y (top −1 … bottom +1) to a (B, 3, H, W) image."""
    out = AddCoords()(torch.zeros(2, 3, 4, 5))
    assert out.shape == (2, 5, 4, 5)
    np.testing.assert_allclose(out[0, 3, 0].numpy(), np.linspace(-1, 1, 5), atol=1e-6)
    np.testing.assert_allclose(out[1, 4, :, 0].numpy(), np.linspace(-1, 1, 4), atol=1e-6)
    np.testing.assert_array_equal(out[:, :3].numpy(), 0.0)


def test_keypoint_encoder_finds_where_a_feature_is(dataset_dir: Path) -> None:
    """The spatial soft-argmax returns a sharp feature's image coordinates in [-1, 1], and the
    `keypoint` encoder R built on it gives unit embeddings."""
    from prism.model import SpatialSoftArgmax

    features = torch.zeros(1, 2, 5, 9)
    features[0, 0, 4, 0] = 50.0  # bottom-left
    features[0, 1, 2, 6] = 50.0  # middle row, column 6 of 0..8
    xy = SpatialSoftArgmax()(features)
    torch.testing.assert_close(xy, torch.tensor([[-1.0, 0.5, 1.0, 0.0]]), atol=1e-4, rtol=0)
    dataset = PrismDataset(dataset_dir)
    model = MagicModel(ModelConfig(image_encoder="keypoint"), dataset.statistics())
    inputs = model.prepare({k: torch.as_tensor(v) for k, v in dataset[[0, 1]].items()})
    torch.testing.assert_close(model.encode_onboard(inputs).norm(dim=-1), torch.ones(2))


@pytest.mark.parametrize("encoder", ["small", "keypoint"])
def test_task_film_starts_as_the_plain_cnn_and_learns_per_task(
    dataset_dir: Path, encoder: str
) -> None:
    """`model.task_film`: at initialisation (γ = β = 0) encoder R computes what the same weights
    without FiLM compute; once its maps are non-zero the CNN's features differ between tasks for
    the same image, and `act` (pixel CNN, bfloat16 too) still computes what training computes."""
    stats = PrismDataset(dataset_dir).statistics()
    torch.manual_seed(4)
    plain = MagicModel(ModelConfig(image_encoder=encoder, hidden_dim=32), stats).eval()
    cfg = ModelConfig(image_encoder=encoder, hidden_dim=32, task_film=True)
    film = MagicModel(cfg, stats).eval()
    missing, unexpected = film.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and missing and all(".film." in key for key in missing)
    obs = random_observation(batch=4, seed=6)
    obs["task"] = np.eye(4, dtype=np.float32)  # one episode of each task
    np.testing.assert_array_equal(_training_path(film, obs), _training_path(plain, obs))

    with torch.no_grad():
        for weight in film.onboard_encoder.film.parameters():  # type: ignore[union-attr]
            weight.copy_(0.5 * torch.randn_like(weight))
    encoder_r = film.onboard_encoder
    image = torch.rand(1, 3, 32, 32).expand(4, 3, 32, 32)
    features = encoder_r.features(image - 0.5, torch.eye(4))
    assert all((features[i] - features[0]).abs().max() > 1e-3 for i in (1, 2, 3))
    assert not np.array_equal(_training_path(film, obs), _training_path(plain, obs))
    np.testing.assert_allclose(
        Policy(film, PRISMConfig()).act(obs), _training_path(film, obs), atol=2e-5, rtol=0
    )
    fast = Policy(film, PRISMConfig(), precision="bfloat16").act(obs)
    np.testing.assert_allclose(fast, _training_path(film, obs), atol=0.05, rtol=0)


def test_onboard_state_feeds_proprioception_to_encoder_r(dataset_dir: Path) -> None:
    """`model.onboard_state = ("joints",)`: z_R depends on the joints and on no other privileged
    entry; `act` in onboard mode then needs `privileged` (named when missing) and computes what
    training computes; a key that is not privileged is named."""
    torch.manual_seed(5)
    stats = PrismDataset(dataset_dir).statistics()
    model = MagicModel(ModelConfig(hidden_dim=32, onboard_state=("joints",)), stats).eval()
    policy, obs = Policy(model, PRISMConfig()), random_observation(batch=3, seed=8)
    before = policy.act(obs)
    np.testing.assert_allclose(before, _training_path(model, obs), atol=2e-5, rtol=0)
    other = {**obs, "privileged": {**obs["privileged"], "object": obs["privileged"]["object"] + 1}}
    np.testing.assert_array_equal(policy.act(other), before)  # only the joints are read
    moved = {**obs, "privileged": {**obs["privileged"], "joints": obs["privileged"]["joints"] + 1}}
    assert np.abs(policy.act(moved) - before).max() > 1e-4
    del obs["privileged"]
    with pytest.raises(ObservationError, match=r"needs observation keys .*'privileged'"):
        policy.act(obs)
    plain = Policy(MagicModel(ModelConfig(hidden_dim=32), stats), PRISMConfig())
    assert plain.act(obs).shape == (3, 8)  # without onboard_state π_R needs no privileged state
    with pytest.raises(ConfigError, match=r"model.onboard_state=\['camera'\] must name"):
        ModelConfig(onboard_state=("camera",))
