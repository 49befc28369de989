"""``magic run``'s presets: every scale in one place, as values of :class:`RunConfig`.

``magic run --config NAME`` and the experiments' scales (``optimize.experiments.SCALES``) start from
them; :data:`PAPER_PRISM` and :data:`PROJECT_PRISM` are the two PRISMs any preset can train, as
:meth:`RunConfig.updated` takes them.
"""

from __future__ import annotations

from typing import Any

from morphgym import TASKS
from optimize.app.config import RunConfig

#: The paper's PRISM (row 0 of the results' tables): the per-step turn, no perturbed frames.
PAPER_PRISM: dict[str, Any] = {"train": {"rotation_action": "delta"}, "perturb": {"frames": 0}}
#: The project's PRISM, beyond the paper (docs/results.md, "The onboard policy in short"): the
#: target rotation and 32 perturbed frames per demonstration of every task; every preset but
#: paper-faithful trains it.
PROJECT_PRISM: dict[str, Any] = {
    "train": {"rotation_action": "target"},
    "perturb": {"frames": 32},
    "perturb_tasks": TASKS,
}

_QUICK = RunConfig()
#: The paper's scale: 500k trajectories over the four sub-tasks, 150² images, 1000 designs, 50 at
#: once, 500 reach / 200 manipulation episodes per design (here one number per design and task).
_PAPER_SCALE = _QUICK.updated(
    out="runs/paper",
    tasks=TASKS,
    collect={"episodes": 125_000, "image_size": 150, "workers": 50, "backend": "ray"},
    train={"steps": 500_000, "batch_size": 256, "model": {"image_encoder": "wide"}},
    search={
        "task": "all",
        "budget": 1000,
        "parallel": 50,
        "episodes": 200,
        "top_k": 10,
        "top_k_episodes": 500,
    },
)

#: tiny (seconds: the experiments' tests), quick (the default), small, medium and paper train PRISM
#: as this project does (:data:`PROJECT_PRISM`); paper-faithful is the paper's scale with the
#: paper's PRISM.
PRESETS: dict[str, RunConfig] = {
    # the numbers mean nothing; experiments A–D at --scale tiny start from it
    "tiny": _QUICK.updated(
        out="runs/tiny",
        collect={"episodes": 16, "image_size": 32},
        train={"steps": 30, "batch_size": 16},
        search={"budget": 3, "episodes": 2, "top_k": 1, "top_k_episodes": 4},
    ),
    "quick": _QUICK,
    # the scale at which π_R met its reach targets (docs/results.md); ~40 min estimated from its
    # stages at that scale (collect 6, perturb 3, train 17, search ~10)
    "small": _QUICK.updated(
        out="runs/small",
        collect={"episodes": 5000},
        train={"steps": 30_000},
        search={"budget": 20, "episodes": 24, "top_k": 3, "top_k_episodes": 64},
    ),
    # twice small's data, training and search, for experiments of ~2 h each here; ~80 min
    # estimated from small's stage times (collect 12, perturb 6, train 35, search ~25)
    "medium": _QUICK.updated(
        out="runs/medium",
        collect={"episodes": 10_000},
        train={"steps": 60_000},
        search={"budget": 40, "episodes": 32, "top_k": 3, "top_k_episodes": 128},
    ),
    "paper": _PAPER_SCALE,
    "paper-faithful": _PAPER_SCALE.updated(out="runs/paper-faithful", **PAPER_PRISM),
}
