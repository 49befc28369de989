"""Config validation: bad values give errors that name the value and the valid choices."""

from __future__ import annotations

import pytest

from prism import AugmentConfig, ConfigError, ModelConfig, PRISMConfig, PrismError


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"regime": "three-stage"}, r"regime='three-stage' is not one of \['prism', 'two-stage'"),
        ({"steps": 0}, r"steps=0 must be an integer >= 1"),
        ({"batch_size": -4}, r"batch_size=-4 must be an integer >= 1"),
        ({"lr": 0.0}, r"lr=0\.0 must be > 0"),
        ({"device": "gpu"}, r"device='gpu' is not one of 'auto', 'cpu', 'cuda'"),
        ({"align_loss": "l1"}, r"align_loss='l1' is not one of \['huber', 'mse'\]"),
        ({"stop_gradient": "both"}, r"stop_gradient='both' is not one of"),
        ({"weight_align": -1.0}, r"weight_align=-1\.0 must be >= 0"),
        (
            {"weight_bc_onboard": 0.0, "weight_align": 0.0, "weight_bc_privileged": 0.0},
            "at least one loss weight",
        ),
        (
            {"regime": "two-stage", "steps": 10, "teacher_steps": 10},
            r"teacher_steps=10 must be < steps=10",
        ),
        ({"regime": "two-stage", "steps": 1}, r"needs steps >= 2"),
        ({"num_workers": -1}, r"num_workers=-1 must be an integer >= 0"),
        (
            {"regime": "two-stage", "weight_bc_onboard": 0.0, "weight_align": 0.0},
            "student with weight_bc_onboard and weight_align; both are 0",
        ),
    ],
)
def test_bad_config_fields(fields: dict, message: str) -> None:
    """Each bad field is a ConfigError (a ValueError) with a clear message."""
    with pytest.raises(ConfigError, match=message):
        PRISMConfig(**fields)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (
            lambda: ModelConfig(image_encoder="huge"),
            r"model\.image_encoder='huge' is not one of \['small', 'wide', 'keypoint'\]",
        ),
        (lambda: ModelConfig(embed_dim=0), r"model\.embed_dim=0 must be an integer >= 1"),
        (lambda: AugmentConfig(prob=1.5), r"augment\.prob=1\.5 must lie in \[0, 1\]"),
        (lambda: AugmentConfig(cutout_size=0.0), r"augment\.cutout_size=0\.0 must lie in \(0, 1\]"),
    ],
)
def test_bad_nested_fields(build, message: str) -> None:  # type: ignore[no-untyped-def]
    """Nested configs validate their fields with the full name."""
    with pytest.raises(ConfigError, match=message):
        build()


def test_errors_share_the_base() -> None:
    """ConfigError is both a PrismError and a ValueError."""
    assert issubclass(ConfigError, PrismError) and issubclass(ConfigError, ValueError)


def test_dict_round_trip() -> None:
    """to_dict / from_dict restore an equal config, nested parts included."""
    cfg = PRISMConfig(regime="two-stage", steps=10, model=ModelConfig(image_encoder="wide"))
    assert PRISMConfig.from_dict(cfg.to_dict()) == cfg


def test_unknown_key_in_a_saved_config() -> None:
    """A saved config with an unknown key (foreign or newer) names it."""
    data = PRISMConfig().to_dict()
    data["model"]["depth"] = 3
    with pytest.raises(ConfigError, match=r"unknown config keys \['model\.depth'\]"):
        PRISMConfig.from_dict(data)


def test_configs_are_frozen() -> None:
    """A config cannot be changed after validation."""
    with pytest.raises(AttributeError):
        PRISMConfig().steps = 5  # type: ignore[misc]
