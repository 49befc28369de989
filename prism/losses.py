"""The PRISM losses (paper, "Privileged Single-stage Learning via Latent Alignment").

    L_BC(a, â)   = MSE(a_xyz/f, â_xyz/f) + 2·arccos(|â_qᵀ a_q|)
    L_align      = Huber(z_R, z_P)   (or MSE)
    L_total      = L_BC(π_R, â) + L_align(z_R, z_P) + L_BC(π_P, â)

Actions are `(B, 8)` in the env's layout: xyz, quaternion wxyz, finger; or `(B, k, 8)` action
chunks (`model.action_chunk`), whose BC loss averages over the valid slots.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from prism.config import AlignLossName, AlignReduction, StopGradient
from prism.errors import ConfigError, ShapeError
from prism.schema import ACTION_DIM, ACTION_FINGER, ACTION_QUAT, ACTION_XYZ


def quaternion_angle(q_pred: torch.Tensor, q_true: torch.Tensor) -> torch.Tensor:
    """Unsigned angle of the relative rotation between two quaternions, 2·arccos(|q̂ᵀq|).

    Both inputs are normalised first. The angle is computed as 2·atan2(‖v‖, |w|) of the relative
    quaternion q̂* ⊗ q = (w, v), which equals 2·arccos(|q̂ᵀq|) (w = q̂ᵀq, ‖v‖ = sin(θ/2)) but stays
    exact for small angles and has finite gradients at the identity, where arccos' derivative is
    infinite. q and −q give the same angle.

    Args:
        q_pred: `(..., 4)` quaternion wxyz (need not be unit).
        q_true: `(..., 4)` quaternion wxyz.

    Returns:
        `(...)` angle in [0, π] [rad].
    """
    q_pred = F.normalize(q_pred, dim=-1, eps=1e-8)
    q_true = F.normalize(q_true, dim=-1, eps=1e-8)
    w1, v1 = q_pred[..., :1], q_pred[..., 1:]
    w2, v2 = q_true[..., :1], q_true[..., 1:]
    w = (w1 * w2 + (v1 * v2).sum(-1, keepdim=True)).squeeze(-1)  # q̂ᵀq
    v = w1 * v2 - w2 * v1 - torch.linalg.cross(v1, v2)  # vector part of q̂* ⊗ q
    return 2.0 * torch.atan2(torch.linalg.vector_norm(v, dim=-1), w.abs())


def bc_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    rotation_weight: float = 1.0,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Behavioural cloning loss L_BC, averaged over the batch.

    MSE over the four numbers xyz and finger, plus the relative rotation angle [rad]. For action
    chunks (`model.action_chunk`, beyond the paper) each sample's loss is the mean of L_BC over its
    valid slots, so a sample weighs the same however many of its slots the data hold.

    Args:
        pred: `(B, 8)` predicted actions, or `(B, k, 8)` chunks (the quaternion need not be unit).
        target: the demonstrated actions, shaped as `pred`.
        rotation_weight: factor of the angle term (1 in the paper's formula).
        mask: for chunks, `(B, k)`: 1 where slot j of sample b has a label, 0 where not (a
            sample without any contributes 0); None: every slot has one.

    Returns:
        Scalar tensor.
    """
    if pred.shape != target.shape or pred.shape[-1] != ACTION_DIM:
        raise ShapeError(
            f"bc_loss needs pred and target of shape (B, {ACTION_DIM}) or (B, k, {ACTION_DIM}); "
            f"got {tuple(pred.shape)} and {tuple(target.shape)}"
        )
    if mask is not None and (pred.ndim != 3 or mask.shape != pred.shape[:-1]):
        raise ShapeError(
            f"bc_loss's mask must be (B, k) for chunks (B, k, {ACTION_DIM}); got mask "
            f"{tuple(mask.shape)} for pred {tuple(pred.shape)}"
        )
    linear = torch.cat([pred[..., ACTION_XYZ], pred[..., ACTION_FINGER]], dim=-1)
    linear_target = torch.cat([target[..., ACTION_XYZ], target[..., ACTION_FINGER]], dim=-1)
    mse = (linear - linear_target).square().mean(dim=-1)  # (B,) or (B, k)
    rotation = quaternion_angle(pred[..., ACTION_QUAT], target[..., ACTION_QUAT])  # (B,), (B, k)
    per_action = mse + rotation_weight * rotation
    if mask is None:
        return per_action.mean()
    mask = mask.to(per_action.dtype)
    per_sample = (per_action * mask).sum(dim=-1) / mask.sum(dim=-1).clamp_min(1.0)  # (B,)
    return per_sample.mean()


def align_loss(
    z_r: torch.Tensor,
    z_p: torch.Tensor,
    kind: AlignLossName = "huber",
    stop_gradient: StopGradient = "none",
    delta: float = 1.0,
    reduction: AlignReduction = "mean",
) -> torch.Tensor:
    """Latent alignment loss L_align(z_R, z_P), the mean over the batch.

    Args:
        z_r: `(B, D)` onboard embedding (unit vectors).
        z_p: `(B, D)` privileged embedding (unit vectors).
        kind: `huber` (paper) or `mse`.
        stop_gradient: `onboard` detaches z_R (sg(z_R): only P is pulled), `privileged` detaches z_P
            (sg(z_P): only R is pulled), `none` lets both move.
        delta: threshold of the Huber loss.
        reduction: over the embedding entries, `mean` (the library losses' default) or `sum`
            (D times larger: the loss of the embedding taken as one vector).

    Returns:
        Scalar tensor.
    """
    if stop_gradient == "onboard":
        z_r = z_r.detach()
    elif stop_gradient == "privileged":
        z_p = z_p.detach()
    elif stop_gradient != "none":
        raise ConfigError(
            f"stop_gradient={stop_gradient!r} is not one of ['none', 'onboard', 'privileged']"
        )
    if kind == "huber":
        per_entry = F.huber_loss(z_r, z_p, delta=delta, reduction="none")
    elif kind == "mse":
        per_entry = F.mse_loss(z_r, z_p, reduction="none")
    else:
        raise ConfigError(f"align loss kind={kind!r} is not one of ['huber', 'mse']")
    if reduction == "mean":
        return per_entry.mean()
    if reduction == "sum":
        return per_entry.sum(dim=-1).mean()
    raise ConfigError(f"align reduction={reduction!r} is not one of ['mean', 'sum']")


def alignment_distance(z_r: torch.Tensor, z_p: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean distance ‖z_R − z_P‖ over the batch (0 aligned … 2 opposite)."""
    return torch.linalg.vector_norm(z_r - z_p, dim=-1).mean()
