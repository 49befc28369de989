"""The PRISM losses against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from prism import ConfigError, ShapeError, align_loss, alignment_distance, bc_loss, quaternion_angle


def action(xyz=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), finger=0.0) -> torch.Tensor:
    return torch.tensor([[*xyz, *quat, finger]], dtype=torch.float32)


def rotation_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def test_identical_actions_give_zero_loss() -> None:
    """BC of an action against itself is exactly 0."""
    a = action((0.1, -0.2, 0.3), rotation_z(0.7), 1.0)
    assert bc_loss(a, a).item() == 0.0


def test_sign_flipped_quaternion_gives_zero_rotation_loss() -> None:
    """q and −q are the same rotation: zero loss."""
    q = rotation_z(1.1)
    loss = bc_loss(action(quat=q), action(quat=tuple(-x for x in q)))
    assert loss.item() == pytest.approx(0.0, abs=1e-6)


def test_ninety_degree_rotation_gives_half_pi() -> None:
    """A 90° relative rotation costs 2·arccos(cos 45°) = π/2."""
    loss = bc_loss(action(quat=rotation_z(math.pi / 2)), action())
    assert loss.item() == pytest.approx(math.pi / 2, abs=1e-6)


def test_rotation_weight_scales_only_the_angle() -> None:
    """rotation_weight multiplies the angle term and leaves the MSE as it is."""
    pred, target = action((1.0, 0.0, 0.0), rotation_z(math.pi / 2)), action()
    assert bc_loss(pred, target, rotation_weight=10.0).item() == pytest.approx(
        0.25 + 10 * math.pi / 2, abs=1e-5
    )


def test_rotation_loss_matches_arccos_formula() -> None:
    """On random quaternions the loss equals 2·arccos(|q̂ᵀq|)."""
    generator = torch.Generator().manual_seed(0)
    q1 = torch.nn.functional.normalize(torch.randn(256, 4, generator=generator), dim=-1)
    q2 = torch.nn.functional.normalize(torch.randn(256, 4, generator=generator), dim=-1)
    expected = 2 * torch.arccos((q1 * q2).sum(-1).abs())
    torch.testing.assert_close(quaternion_angle(q1, q2), expected, atol=1e-5, rtol=0)


def test_mse_over_xyz_and_finger() -> None:
    """MSE is the mean over the four numbers xyz, finger; then the mean over the batch."""
    pred = torch.cat([action((1.0, 0.0, 0.0)), action(finger=2.0)])
    target = torch.cat([action(), action()])
    # sample 1: (1 + 0 + 0 + 0) / 4; sample 2: (0 + 0 + 0 + 4) / 4; mean = (0.25 + 1) / 2
    assert bc_loss(pred, target).item() == pytest.approx(0.625)


def test_unnormalised_predicted_quaternion_is_normalised() -> None:
    """A scaled quaternion is the same rotation."""
    assert bc_loss(action(quat=(3.0, 0.0, 0.0, 0.0)), action()).item() == pytest.approx(0.0)


def test_gradients_finite_at_identity() -> None:
    """At q̂ = q (where arccos' derivative is infinite) the gradient is finite."""
    pred = action((0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 0.0), 0.5).requires_grad_(True)
    bc_loss(pred, action((0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 0.0), 0.5)).backward()
    assert pred.grad is not None and torch.isfinite(pred.grad).all()


def test_gradients_finite_near_identity_and_antipode() -> None:
    """Tiny angles and q̂ ≈ −q also give finite, non-zero rotation gradients."""
    for sign in (1.0, -1.0):
        pred = action(quat=tuple(sign * x for x in rotation_z(1e-4))).requires_grad_(True)
        bc_loss(pred, action()).backward()
        assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0


def test_bc_loss_rejects_wrong_shapes() -> None:
    """A (B, 7) action is a ShapeError that names the expected shape."""
    with pytest.raises(ShapeError, match=r"\(B, 8\)"):
        bc_loss(torch.zeros(2, 7), torch.zeros(2, 7))


def test_align_loss_huber_and_mse() -> None:
    """Huber is ½d² below delta and linear above; MSE is d²; both average over entries."""
    z_r = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    z_p = torch.tensor([[0.5, 0.0], [2.0, 0.0]])
    # Huber(δ=1): 0.125, 0, 1.5, 0 → mean 0.40625; MSE: 0.25, 0, 4, 0 → mean 1.0625
    assert align_loss(z_r, z_p).item() == pytest.approx(0.40625)
    assert align_loss(z_r, z_p, kind="mse").item() == pytest.approx(1.0625)
    assert align_loss(z_r, z_r).item() == 0.0


@pytest.mark.parametrize(
    ("stop", "r_moves", "p_moves"),
    [("none", True, True), ("onboard", False, True), ("privileged", True, False)],
)
def test_align_stop_gradient(stop: str, r_moves: bool, p_moves: bool) -> None:
    """sg(z_R) / sg(z_P) block the gradient into that side only."""
    z_r = torch.tensor([[1.0, 0.0]], requires_grad=True)
    z_p = torch.tensor([[0.0, 1.0]], requires_grad=True)
    align_loss(z_r, z_p, stop_gradient=stop).backward()  # type: ignore[arg-type]
    assert (z_r.grad is not None and z_r.grad.abs().sum() > 0) == r_moves
    assert (z_p.grad is not None and z_p.grad.abs().sum() > 0) == p_moves


def test_align_loss_rejects_unknown_kind() -> None:
    """An unknown kind names the valid ones."""
    with pytest.raises(ConfigError, match="huber"):
        align_loss(torch.zeros(1, 2), torch.zeros(1, 2), kind="l1")  # type: ignore[arg-type]


def test_alignment_distance() -> None:
    """Orthogonal unit vectors are √2 apart, equal ones 0."""
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    assert alignment_distance(z, z.flip(0)).item() == pytest.approx(math.sqrt(2))
    assert alignment_distance(z, z).item() == 0.0


def test_align_sum_is_the_mean_times_the_width() -> None:
    """Summed over the D entries, the alignment loss is D times the mean (Huber and MSE)."""
    generator = torch.Generator().manual_seed(1)
    z_r = torch.nn.functional.normalize(torch.randn(5, 16, generator=generator), dim=-1)
    z_p = torch.nn.functional.normalize(torch.randn(5, 16, generator=generator), dim=-1)
    for kind in ("huber", "mse"):
        mean = align_loss(z_r, z_p, kind, reduction="mean")
        total = align_loss(z_r, z_p, kind, reduction="sum")
        assert total.item() == pytest.approx(16 * mean.item(), rel=1e-6)
    # Entries closer than delta = 1: Huber is half the squared distance, ‖z_R − z_P‖² / 2.
    near = torch.nn.functional.normalize(z_r + 0.1 * z_p, dim=-1)
    expected = 0.5 * (z_r - near).square().sum(-1).mean()
    assert align_loss(z_r, near, "huber", reduction="sum").item() == pytest.approx(
        expected.item(), rel=1e-5
    )


def test_unknown_align_reduction_is_named() -> None:
    """A reduction other than mean / sum is a ConfigError naming it."""
    z = torch.ones(2, 4) / 2
    with pytest.raises(ConfigError, match="'max'"):
        align_loss(z, z, reduction="max")  # type: ignore[arg-type]
