"""The pruned (multi-fidelity) search: rungs of paired episodes, resume, failures, parallel designs."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest

from morphgym import LINKS, Morphology
from optimize.evaluate import HELD_OUT_SEED, EvalConfig, EvalResult, EvaluationError, evaluate
from optimize.pruning import merge, rung_schedule
from optimize.search import (
    SearchConfig,
    SearchError,
    make_sampler,
    open_study,
    run_study,
    search,
    surrogate_episodes,
)

TARGET = np.array([0.1, 0.2, 0.3, 0.0, -0.1, 0.1, 0.05])
States = optuna.trial.TrialState


def paired(morph: Morphology, task: str, first: int, n: int) -> EvalResult:
    """A cheap surrogate: episode k succeeds when its draw u_k (seed k) falls below the design's p."""
    p = float(np.exp(-4 * np.sum((morph.to_array() - TARGET) ** 2)))
    seeds = tuple(range(first, first + n))
    draws = [float(np.random.default_rng(s).random()) for s in seeds]
    successes = tuple(u < p for u in draws)
    terms = tuple({"goal_distance": u} for u in draws)
    steps = tuple(30 if s else 200 for s in successes)
    return EvalResult(
        task, tuple(morph.to_array()), "expert", seeds, successes, steps, terms, terms
    )


class Logged:
    """``paired``, writing each call (design, first episode, episodes) to a JSON-lines file.

    With ``die_at`` it ends its process by the given signal when a rung starting at episode
    ``die_at[0]`` is asked for the ``die_at[1]``-th time: a kill in the middle of a trial.
    """

    def __init__(self, log: Path, die_at: tuple[int, int] | None = None, how: str = "kill"):
        self.log, self.die_at, self.how, self.seen = log, die_at, how, 0

    def __call__(self, morph: Morphology, task: str, first: int, n: int) -> EvalResult:
        if self.die_at is not None and first == self.die_at[0]:
            self.seen += 1
            if self.seen == self.die_at[1]:
                if self.how == "kill":
                    os.kill(os.getpid(), signal.SIGKILL)
                raise KeyboardInterrupt
        with self.log.open("a") as f:
            f.write(json.dumps([morph.to_dict(), first, n]) + "\n")
        return paired(morph, task, first, n)


def calls(log: Path) -> list[tuple[tuple[float, ...], int, int]]:
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    return [(tuple(m[k] for k in LINKS), first, n) for m, first, n in rows]


def pruned_config(out: Path, **kw) -> SearchConfig:
    fields = dict(
        objective="expert",
        budget=16,
        episodes=16,
        pruner="halving",
        min_resource=2,
        reduction_factor=2,
        top_k=1,
        top_k_episodes=4,
        out=out,
    )
    return SearchConfig(**fields | kw)


def test_rungs_follow_the_pruner():
    """Rungs are min_resource · η^k below the episodes, then the episodes; one rung without pruner."""
    assert rung_schedule("halving", 500, 16, 4) == (16, 64, 256, 500)
    assert rung_schedule("hyperband", 16, 2, 2) == (2, 4, 8, 16)
    assert rung_schedule("none", 500, 16, 4) == (500,)
    with pytest.raises(ValueError, match="reduction_factor must be >= 2, got 1"):
        SearchConfig(objective="expert", reduction_factor=1)


def test_no_pruner_scores_as_before(tmp_path):
    """--pruner none: one evaluation of all episodes from the held-out seed, no intermediate values."""
    cfg = SearchConfig(
        objective="expert",
        budget=2,
        episodes=3,
        eval=EvalConfig(image_size=24),
        top_k=1,
        top_k_episodes=1,
        out=tmp_path,
    )
    search(cfg)
    for trial in open_study(cfg).trials:
        flat = evaluate(
            None,
            trial.params,
            "reach",
            episodes=3,
            seed=HELD_OUT_SEED,
            mode="expert",
            image_size=24,
        )
        assert trial.value == flat.success_rate and trial.intermediate_values == {}
        assert (trial.user_attrs["episodes"], trial.user_attrs["env_steps"]) == (3, sum(flat.steps))
    # Cumulative rungs on the real evaluator are the flat evaluation, episode by episode.
    human = Morphology.human()
    parts = [surrogate_episodes(cfg, human, "reach", a, b - a) for a, b in ((0, 1), (1, 3))]
    assert merge(*parts) == surrogate_episodes(cfg, human, "reach", 0, 3)


@pytest.mark.parametrize("pruner", ["halving", "hyperband"])
def test_pruned_study_records_its_episodes(tmp_path, pruner):
    """Some designs stop early; every trial records the episodes it spent, each evaluated once."""
    log = tmp_path / "calls.jsonl"
    cfg = pruned_config(tmp_path, pruner=pruner, sampler="random")
    summary = search(cfg, evaluator=Logged(log))
    trials = open_study(cfg).trials
    states = [t.state for t in trials]
    assert states.count(States.PRUNED) > 0 and states.count(States.COMPLETE) > 0
    assert summary["pruned"] == states.count(States.PRUNED)
    for t in trials:
        mine = [(a, n) for m, a, n in calls(log) if m == tuple(t.params[k] for k in LINKS)]
        mine = mine[: len(cfg.rungs)]  # the top-k re-evaluation comes after the search
        assert [a for a, _ in mine] == [0, *list(cfg.rungs)[: len(mine) - 1]]  # never repeated
        assert t.user_attrs["episodes"] == sum(n for _, n in mine)
        assert set(t.intermediate_values) <= set(cfg.rungs[:-1])
        if t.state == States.PRUNED:
            assert t.user_attrs["episodes"] == t.last_step < 16
            assert t.value == t.intermediate_values[t.last_step]
        else:
            assert t.user_attrs["episodes"] == 16
            assert t.value == paired(Morphology.from_any(t.params), "reach", 0, 16).success_rate
    spent = sum(t.user_attrs["env_steps"] for t in trials)
    assert summary["env_steps"] == spent < 16 * 16 * 200


def always_succeeds(morph: Morphology, task: str, first: int, n: int) -> EvalResult:
    """Every episode succeeds; designs nearer TARGET succeed in fewer steps (30 … 200)."""
    distance = float(np.sum((morph.to_array() - TARGET) ** 2))
    seeds = tuple(range(first, first + n))
    steps = tuple(int(30 + min(170, 400 * distance)) for _ in seeds)
    terms = tuple({"goal_distance": distance} for _ in seeds)
    return EvalResult(
        task, tuple(morph.to_array()), "expert", seeds, (True,) * n, steps, terms, terms
    )


def test_rung_ties_are_broken_by_speed(tmp_path):
    """Designs that all succeed tie on success rate: the pruner still stops most, by their speed.

    Without the tie-break successive halving promotes every design that ties the top (all 16
    here). The fastest design always reaches the last rung; reported values stay the rate.
    """
    cfg = pruned_config(tmp_path, sampler="random")
    search(cfg, evaluator=always_succeeds)
    trials = open_study(cfg).trials
    complete = [t for t in trials if t.state == States.COMPLETE]
    assert 0 < len(complete) <= len(trials) // 2
    fastest = min(
        trials, key=lambda t: always_succeeds(Morphology.from_any(t.params), "reach", 0, 1).steps
    )
    assert fastest.state == States.COMPLETE and all(t.value == 1.0 for t in complete)
    for t in trials:
        assert all(1.0 <= v < 1.0 + 1e-6 for v in t.intermediate_values.values())


def test_timed_score_is_success_averaged_over_every_step_budget():
    """A success at step t counts (201 − t) / 200 (it succeeded within 201 − t of the 200
    budgets), a failure 0: at most the success rate, equal to it only for successes at step 1."""
    result = EvalResult(
        "reach",
        (0.0,) * 7,
        "expert",
        (0, 1, 2, 3),
        (True, True, False, True),
        (1, 101, 200, 200),
        (),
        (),
    )
    assert result.rate("success") == result.success_rate == 0.75
    assert result.rate("timed") == result.timed_rate == pytest.approx((1 + 0.5 + 0 + 1 / 200) / 4)
    brute = np.mean(
        [[s and t <= h for h in range(1, 201)] for s, t in zip(result.successes, result.steps)]
    )
    assert result.timed_rate == pytest.approx(brute)
    with pytest.raises(EvaluationError, match="score 'fast' is not one of"):
        result.rate("fast")
    with pytest.raises(SearchError, match="score 'fast' is not one of"):
        SearchConfig(objective="expert", score="fast")


def test_timed_search_ranks_equal_successes_by_speed(tmp_path):
    """--score timed: designs that all succeed score by how soon, the fastest is named best; the
    per-task rates stay success rates; a study resumed with the other score is refused."""
    cfg = pruned_config(
        tmp_path, score="timed", sampler="random", pruner="none", budget=6, episodes=4, top_k=2
    )
    summary = search(cfg, evaluator=always_succeeds)
    trials = open_study(cfg).trials
    for t in trials:
        result = always_succeeds(Morphology.from_any(t.params), "reach", 0, 4)
        assert t.value == pytest.approx(result.timed_rate) and t.value < 1.0
        assert t.user_attrs["per_task"] == {"reach": 1.0}
    fastest = max(trials, key=lambda t: t.value)
    assert summary["score"] == "timed" and summary["best"]["trial"] == fastest.number
    assert summary["best"]["per_task"] == {"reach": 1.0}
    assert len({t.value for t in trials}) == 6  # success alone would tie all six at 1.0
    with pytest.raises(SearchError, match="searched with --score timed, not success"):
        run_study(dataclasses.replace(cfg, score="success", budget=8), evaluator=always_succeeds)


def test_killed_study_resumes_mid_rung(tmp_path):
    """SIGKILL inside a trial's third rung: the resume keeps every trial, repeats no finished rung."""
    log = tmp_path / "calls.jsonl"
    script = (
        "import sys; from pathlib import Path; sys.path.insert(0, sys.argv[1]);"
        "import test_search_pruning as t; from optimize.search import run_study;"
        "run_study(t.pruned_config(Path(sys.argv[2])), evaluator=t.Logged(Path(sys.argv[3]), (4, 2)))"
    )
    args = [sys.executable, "-c", script, str(Path(__file__).parent), str(tmp_path), str(log)]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == -signal.SIGKILL, done.stderr
    cfg = pruned_config(tmp_path)
    before = open_study(cfg).trials
    (killed,) = [t for t in before if t.state == States.RUNNING]
    assert killed.user_attrs["episodes"] == 4 and killed.last_step == 4
    first_run = calls(log)
    log.unlink()
    run_study(cfg, evaluator=Logged(log))
    after = open_study(cfg).trials
    assert len(after) == 16 and all(t.state.is_finished() for t in after)
    for old in before:
        new = after[old.number]
        assert new.params == old.params
        if old.state.is_finished():
            assert (new.state, new.value) == (old.state, old.value)
    design = tuple(killed.params[k] for k in LINKS)
    assert [(a, n) for m, a, n in first_run if m == design] == [(0, 2), (2, 2)]
    resumed = [(a, n) for m, a, n in calls(log) if m == design]
    assert resumed == [(4, 4), (8, 8)][: len(resumed)] and resumed  # from episode 4 on
    assert after[killed.number].user_attrs["episodes"] == 4 + sum(n for _, n in resumed)


def test_interrupted_search_lets_go_of_its_trials(tmp_path):
    """An exception out of the loop (Ctrl-C) releases the trial in flight; the next search adopts it."""
    log = tmp_path / "calls.jsonl"
    cfg = pruned_config(tmp_path, budget=6)
    with pytest.raises(KeyboardInterrupt):
        run_study(cfg, evaluator=Logged(log, (2, 2), how="interrupt"))
    (running,) = [t for t in open_study(cfg).trials if t.state == States.RUNNING]
    assert running.user_attrs["owner"] is None and running.user_attrs["episodes"] == 2
    run_study(cfg, evaluator=Logged(log))
    trials = open_study(cfg).trials
    assert len(trials) == 6 and trials[running.number].state.is_finished()
    design = tuple(running.params[k] for k in LINKS)
    assert [a for m, a, _ in calls(log) if m == design][:2] == [0, 2]  # episodes 0-1 once


def broken(morph: Morphology, task: str, first: int, n: int) -> EvalResult:
    """Fails all rungs of short shoulders, and every rung after the first but the human design's."""
    if morph != Morphology.human() and (first > 0 or morph.shoulder < 0.05):
        raise RuntimeError(f"simulated crash at episode {first}")
    return paired(morph, task, first, n)


def test_failing_rung_is_recorded_failed(tmp_path):
    """A rung that raises fails its trial with the error and the episodes spent; the study goes on."""
    cfg = pruned_config(tmp_path, sampler="random", reduction_factor=4, min_resource=4)
    summary = search(cfg, evaluator=broken)
    failed = [t for t in open_study(cfg).trials if t.state == States.FAIL]
    assert failed and summary["failed"] == len(failed) and summary["complete"] > 0
    late = [t for t in failed if "simulated crash at episode 4" in t.user_attrs["error"]]
    early = [t for t in failed if "simulated crash at episode 0" in t.user_attrs["error"]]
    assert late and all(t.user_attrs["episodes"] == 4 for t in late)
    assert early and all("episodes" not in t.user_attrs for t in early)


def always_broken(morph: Morphology, task: str, first: int, n: int) -> EvalResult:
    raise RuntimeError(f"simulated crash at episode {first}")


def test_study_of_failures_names_the_first_error(tmp_path):
    """Every trial failing: SearchError with the first trial's error, pruner or not."""
    cfg = pruned_config(tmp_path, budget=3)
    with pytest.raises(SearchError, match=r"all 3 trial\(s\) .* RuntimeError: simulated crash at"):
        search(cfg, evaluator=always_broken)


def test_parallel_designs_with_the_constant_liar(tmp_path):
    """--parallel 2: TPE lies about running trials; the pruned study reaches its budget, all distinct."""
    assert make_sampler("tpe", 0)._constant_liar
    cfg = pruned_config(tmp_path, budget=8, parallel=2)
    run_study(cfg, evaluator=paired)
    trials = open_study(cfg).trials
    assert len(trials) == 8 and all(t.state.is_finished() for t in trials)
    assert len({tuple(t.params.values()) for t in trials}) == 8
    assert all(t.user_attrs["episodes"] in cfg.rungs for t in trials)
    overlap = [
        (a.number, b.number)
        for a in trials
        for b in trials
        if a.number < b.number and b.datetime_start < a.datetime_complete
    ]
    assert overlap  # two designs were in flight at once


def test_resumed_study_draws_new_designs(tmp_path):
    """A resumed random search does not replay the first run's draws (its sampler is reseeded)."""
    cfg = SearchConfig(objective="expert", sampler="random", budget=4, episodes=2, out=tmp_path)
    run_study(cfg, evaluator=paired)
    run_study(dataclasses.replace(cfg, budget=8), evaluator=paired)
    assert len({tuple(t.params.values()) for t in open_study(cfg).trials}) == 8


def test_report_shows_what_each_trial_spent(tmp_path):
    """magic report: pruned against complete, episodes per trial and the study's env steps."""
    from optimize.report import ReportConfig, write_report

    cfg = pruned_config(
        tmp_path / "s", sampler="random", eval=EvalConfig(image_size=24), top_k_episodes=16
    )
    search(cfg, evaluator=paired)
    trials = open_study(cfg).trials
    page = write_report(ReportConfig(search_dir=cfg.out, out=tmp_path / "r", videos=False))
    text = page.read_text()
    steps = sum(t.user_attrs["env_steps"] for t in trials)
    pruned = sum(t.state == States.PRUNED for t in trials)
    assert f"complete, {pruned} pruned, 0 failed)" in text and f"{steps:,} env steps" in text
    assert "## What the search spent" in text
    for t in trials:
        state, episodes = t.state.name.lower(), t.user_attrs["episodes"]
        assert f"| {t.number} | {state} | {t.value:.3f} | {episodes} |" in text
    numbers = json.loads((tmp_path / "r" / "report.json").read_text())
    assert numbers["env_steps"] == steps and len(numbers["trials"]) == 16


def test_bench_verdict_counts_a_better_pruned_design_as_no_loss():
    """bench_search's judge: the pruned best may lie within the flat best's interval or above it,
    not below; and the steps ratio must be at most 1/4."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "bench" / "bench_search.py"
    spec = importlib.util.spec_from_file_location("bench_search", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    def best(rate: float, interval: tuple[float, float], morph: dict | None = None) -> dict:
        return {"held_out": {"rate": rate, "interval": interval}, "morph": morph or {"a": rate}}

    flat = best(0.822, (0.786, 0.853))
    above = bench.judge(flat, best(0.866, (0.833, 0.893)), 0.182)
    assert above["pruned_best_within_flat_interval"] is False and above["target_met"]
    assert bench.judge(flat, best(0.80, (0.76, 0.83)), 0.2)["target_met"]
    assert not bench.judge(flat, best(0.812, (0.775, 0.844)), 0.294)["target_met"]  # steps
    below = bench.judge(flat, best(0.75, (0.71, 0.79)), 0.1)
    assert not below["target_met"] and not below["pruned_best_not_below_flat_interval"]
    assert bench.judge(flat, dict(flat), 0.2)["same_best_design"]
