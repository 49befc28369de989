"""VizierSampler: Optuna asks, OSS Vizier suggests. Skipped where the extra morphgym[vizier] is absent.

The sampler module is loaded by path, so these tests need neither morphgym nor MuJoCo (the Vizier
venv of docs/optimize.md holds only Vizier, Optuna and pytest).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("vizier")
pytest.importorskip("jax")
optuna = pytest.importorskip("optuna")

_PATH = Path(__file__).resolve().parents[2] / "optimize" / "vizier_sampler.py"
_spec = importlib.util.spec_from_file_location("_vizier_sampler_under_test", _PATH)
assert _spec is not None and _spec.loader is not None
vs: Any = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(vs)

# A copy of morphgym.DELTA_RANGES (not imported: see above).
RANGES = {
    "torso": (-0.3, 0.3),
    "shoulder": (0.0, 0.3),
    "bicep": (-0.05, 0.4),
    "elbow": (-0.05, 0.3),
    "forearm": (-0.2, 0.3),
    "wrist": (0.0, 0.2),
    "gripper": (-0.05, 0.2),
}
OPTIMUM = {k: lo + 0.3 * (hi - lo) for k, (lo, hi) in RANGES.items()}
optuna.logging.set_verbosity(optuna.logging.WARNING)


def objective(p: dict[str, float]) -> float:
    """Negative squared distance to OPTIMUM, each delta scaled to its range (maximum 0)."""
    return -sum(((p[k] - OPTIMUM[k]) / (hi - lo)) ** 2 for k, (lo, hi) in RANGES.items())


def run(study: Any, n: int, fail: tuple[int, ...] = ()) -> list[dict[str, float]]:
    """Ask/tell ``n`` trials as ``optimize.search`` does; trial numbers in ``fail`` are told FAIL."""
    asked = []
    for _ in range(n):
        trial = study.ask()
        params = {k: trial.suggest_float(k, lo, hi) for k, (lo, hi) in RANGES.items()}
        asked.append(params)
        if trial.number in fail:
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
        else:
            study.tell(trial, objective(params))
    return asked


def record_updates(sampler: Any) -> list[tuple[list, list]]:
    """Wraps the designer that ``sampler`` builds; returns the (completed, active) of each update."""
    calls: list[tuple[list, list]] = []
    make = sampler._make_designer

    def make_recording(study: Any) -> Any:
        designer = make(study)
        update = designer.update

        def recording(completed: Any, active: Any) -> None:
            calls.append((list(completed.trials), list(active.trials)))
            update(completed, active)

        designer.update = recording
        return designer

    sampler._make_designer = make_recording
    return calls


def test_random_search_in_range_seeded_and_feeds_back(tmp_path: Path) -> None:
    sampler = vs.VizierSampler("RANDOM_SEARCH", seed=3)
    updates = record_updates(sampler)
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(tmp_path / "study.journal"))
    )
    study = optuna.create_study(
        study_name="s", storage=storage, direction="maximize", sampler=sampler
    )
    asked = run(study, 12, fail=(4,))
    assert len(study.trials) == 12
    for params in asked:
        assert set(params) == set(RANGES)
        assert all(lo <= params[k] <= hi for k, (lo, hi) in RANGES.items())
    assert len({tuple(p.values()) for p in asked}) == 12
    # Trial 0 fixes the space (fallback sampler); trials 1..11 are Vizier's, each after one update
    # that tells every finished trial exactly once; the failed trial is infeasible.
    assert len(updates) == 11
    told = [t.id - 1 for completed, _ in updates for t in completed]
    assert told == list(range(11))
    infeasible = [t.id - 1 for completed, _ in updates for t in completed if t.infeasible]
    assert infeasible == [4]
    # Same seed, same designs.
    again = optuna.create_study(direction="maximize", sampler=vs.VizierSampler("RANDOM_SEARCH", 3))
    assert run(again, 12, fail=(4,)) == asked

    # Resume: a new sampler on the same journal tells the new designer all 12 finished trials.
    resumed_sampler = vs.VizierSampler("RANDOM_SEARCH", seed=4)
    resumed = record_updates(resumed_sampler)
    study = optuna.load_study(study_name="s", storage=storage, sampler=resumed_sampler)
    run(study, 1)
    assert [t.id - 1 for t in resumed[0][0]] == list(range(12))
    assert study.trials[-1].state == optuna.trial.TrialState.COMPLETE


def test_running_trials_are_active() -> None:
    sampler = vs.VizierSampler("QUASI_RANDOM_SEARCH", seed=0)
    updates = record_updates(sampler)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    run(study, 1)
    pending = study.ask()
    for k, (lo, hi) in RANGES.items():
        pending.suggest_float(k, lo, hi)
    run(study, 1)
    assert [t.id - 1 for t in updates[-1][1]] == [pending.number]


def test_bad_arguments_and_missing_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="RANDOM_SEARCH"):
        vs.VizierSampler("NOT_AN_ALGORITHM")
    monkeypatch.setitem(sys.modules, "vizier", None)  # makes `import vizier` fail
    with pytest.raises(ImportError, match=r"pip install 'morphgym\[vizier\]'"):
        vs.VizierSampler("RANDOM_SEARCH")


@pytest.mark.slow
def test_default_gp_bandit_improves_on_the_first_trial() -> None:
    """Vizier's DEFAULT (GP-UCB-PE) after a poor first design: ~15 s per suggestion on a CPU."""
    study = optuna.create_study(direction="maximize", sampler=vs.VizierSampler("DEFAULT", seed=0))
    study.enqueue_trial({k: hi for k, (lo, hi) in RANGES.items()})  # the far corner
    asked = run(study, 4)
    first = study.trials[0].value
    assert asked[0] == {k: hi for k, (lo, hi) in RANGES.items()}
    for params in asked:
        assert all(lo <= params[k] <= hi for k, (lo, hi) in RANGES.items())
    assert max(t.value for t in study.trials[1:]) > first
