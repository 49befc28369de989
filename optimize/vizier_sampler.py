"""An Optuna sampler that delegates suggestions to OSS Vizier (the paper's optimiser).

Vizier's designers (the algorithms behind its service) run in this process, seeded: the study's
float parameters become Vizier DOUBLE parameters, each finished Optuna trial is told to the designer
once (COMPLETE with its value, FAIL as infeasible), running trials are passed as active, and each
``sample_relative`` asks for one suggestion. Resuming a study from its storage re-tells its finished
trials. Needs the extra: ``pip install 'morphgym[vizier]'``. Imports nothing of this project.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.trial import FrozenTrial, TrialState

__all__ = ["ALGORITHMS", "VizierSampler"]

# Vizier's service algorithm names that take a seed -> designer module (in vizier._src, as the
# service's DefaultPolicyFactory imports them; the public package pulls every designer's extras).
_DESIGNERS = {
    "DEFAULT": ("gp_ucb_pe", "VizierGPUCBPEBandit"),
    "GP_UCB_PE": ("gp_ucb_pe", "VizierGPUCBPEBandit"),
    "GAUSSIAN_PROCESS_BANDIT": ("gp_bandit", "VizierGPBandit"),
    "RANDOM_SEARCH": ("random", "RandomDesigner"),
    "QUASI_RANDOM_SEARCH": ("quasi_random", "QuasiRandomDesigner"),
    "EAGLE_STRATEGY": ("eagle_strategy.eagle_strategy", "EagleStrategyDesigner"),
}
ALGORITHMS = tuple(_DESIGNERS)
METRIC = "value"
_PACKAGE = "vizier._src.algorithms.designers"
_FINISHED = (TrialState.COMPLETE, TrialState.FAIL)


def _import_vizier() -> tuple[Any, Any, Any]:
    """``(pyvizier, algorithms, jax)``, or an ImportError naming the extra."""
    try:
        import jax
        from vizier import algorithms, pyvizier
    except ImportError as e:
        raise ImportError(
            f"VizierSampler needs OSS Vizier ({e}); install it with: pip install 'morphgym[vizier]'"
        ) from e
    return pyvizier, algorithms, jax


class VizierSampler(optuna.samplers.BaseSampler):
    """Optuna sampler backed by a Vizier designer over the study's float parameters.

    Args:
        algorithm: a name from :data:`ALGORITHMS`; ``DEFAULT`` is Vizier's GP-UCB-PE bandit.
        seed: seeds the designer and the fallback sampler (None: random).

    The first trial of an empty study, before any finished trial fixes the search space, and any
    non-float parameter are drawn by a seeded :class:`optuna.samplers.RandomSampler`.
    """

    def __init__(self, algorithm: str = "DEFAULT", seed: int | None = None) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(f"unknown Vizier algorithm {algorithm!r}; valid: {ALGORITHMS}")
        self._vz, self._vza, self._jax = _import_vizier()
        self._algorithm = algorithm
        self._seed = int(np.random.default_rng().integers(2**31)) if seed is None else seed
        # Not ``seed`` itself: RandomDesigner would then repeat the fallback's draws.
        self._fallback = optuna.samplers.RandomSampler(seed=self._seed + 1)
        self._intersection = optuna.search_space.IntersectionSearchSpace()
        self._space: dict[str, FloatDistribution] = {}
        self._designer: Any = None
        self._told: set[int] = set()  # numbers of the Optuna trials the designer has seen

    def reseed_rng(self) -> None:
        self._fallback.reseed_rng()

    def infer_relative_search_space(
        self, study: optuna.Study, trial: FrozenTrial
    ) -> dict[str, BaseDistribution]:
        return {
            name: dist
            for name, dist in self._intersection.calculate(study).items()
            if isinstance(dist, FloatDistribution) and dist.step is None
        }

    def sample_relative(
        self, study: optuna.Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        if not search_space:
            return {}
        if search_space != self._space:  # first call, or the space changed: a fresh designer
            self._space = {
                k: v for k, v in search_space.items() if isinstance(v, FloatDistribution)
            }
            self._designer, self._told = self._make_designer(study), set()
        trials = study.get_trials(deepcopy=False)
        new = [t for t in trials if t.state in _FINISHED and t.number not in self._told]
        completed = [vt for vt in map(self._to_vizier, new) if vt is not None]
        running = [self._to_vizier(t) for t in trials if t.state == TrialState.RUNNING]
        active = [vt for vt in running if vt is not None]
        self._designer.update(self._vza.CompletedTrials(completed), self._vza.ActiveTrials(active))
        self._told.update(t.number for t in new)
        (suggestion,) = self._designer.suggest(count=1)
        values = suggestion.parameters.as_dict()
        return {
            name: min(max(float(values[name]), dist.low), dist.high)
            for name, dist in self._space.items()
        }

    def sample_independent(
        self,
        study: optuna.Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: BaseDistribution,
    ) -> Any:
        return self._fallback.sample_independent(study, trial, param_name, param_distribution)

    def _make_designer(self, study: optuna.Study) -> Any:
        vz = self._vz
        if len(study.directions) != 1:
            raise ValueError("VizierSampler supports single-objective studies only")
        problem = vz.ProblemStatement()
        for name, dist in self._space.items():
            scale = vz.ScaleType.LOG if dist.log else vz.ScaleType.LINEAR
            problem.search_space.root.add_float_param(name, dist.low, dist.high, scale_type=scale)
        maximize = study.direction == optuna.study.StudyDirection.MAXIMIZE
        goal = vz.ObjectiveMetricGoal.MAXIMIZE if maximize else vz.ObjectiveMetricGoal.MINIMIZE
        problem.metric_information.append(vz.MetricInformation(name=METRIC, goal=goal))
        module, name = _DESIGNERS[self._algorithm]
        designer = getattr(importlib.import_module(f"{_PACKAGE}.{module}"), name)
        if module.startswith("gp_"):
            # As Vizier's service does: in float32 its GP predicts NaN (empty suggestions).
            self._jax.config.update("jax_enable_x64", True)
            return designer(problem, rng=self._jax.random.PRNGKey(self._seed))
        if module.endswith("random"):
            return designer(problem.search_space, seed=self._seed)
        return designer(problem, seed=self._seed)

    def _to_vizier(self, t: FrozenTrial) -> Any:
        """``t`` as a Vizier trial (id = number + 1), or None when its parameters leave the space."""
        space = self._space.items()
        if not all(n in t.params and d.low <= t.params[n] <= d.high for n, d in space):
            return None
        params = {name: t.params[name] for name in self._space}
        vt = self._vz.Trial(id=t.number + 1, parameters=params)
        if t.state == TrialState.COMPLETE:
            vt.complete(self._vz.Measurement(metrics={METRIC: float(t.values[0])}))
        elif t.state == TrialState.FAIL:
            vt.complete(self._vz.Measurement(), infeasibility_reason="failed Optuna trial")
        return vt
