"""Training on two processes (torchrun or Ray Train, gloo, CPU) equals one process on the same
global batch.

Real processes: `python -m torch.distributed.run --nproc_per_node 2 <this file> <mode> ...` runs
this module as the worker script (`worker`). Rank 1 records every write it makes under the run
folders (an audit hook) and saves its own final weights beside them, so the tests can check that
rank 0 alone writes and that both ranks hold the same weights. The evaluator's test and Ray
Train's join the simulator and Ray only inside themselves.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
import torch
import tyro
from prism_synthetic import write_shard

from prism import AugmentConfig, ConfigError, ModelConfig, PRISMConfig, PrismDataset, Trainer
from prism.checkpoint import CHECKPOINT_NAME, load_checkpoint
from prism.cli import TrainCommand, train_main
from prism.distributed import Distributed, train_with_ray
from prism.model import build_model

if TYPE_CHECKING:  # the simulator joins only in the test that runs it
    from optimize.evaluate import EvalResult

RUN_FILES = {"config.json", "stats.json", "checkpoint.pt", "metrics.jsonl"}
KILL_AT = 4  # the killed run dies in step 4, after its checkpoint of step 3


def cases(runs: Path) -> dict[str, PRISMConfig]:
    """Tiny runs covering every regime, action chunks, the state head, an uneven split of the
    batch (7 = 4 + 3), weighted sampling, augmentation with shifts, AdamW, cosine rate and EMA, at
    the paper's rate 3e-4 (the weights' differences grow with it, see docs/prism.md)."""
    base = PRISMConfig(
        steps=4,
        batch_size=7,
        num_workers=0,
        num_threads=1,
        log_every=2,
        checkpoint_every=0,
        progress=False,
        ema_decay=0.9,
        model=ModelConfig(embed_dim=16, morph_dim=8, hidden_dim=32),
        augment=AugmentConfig(prob=0.8, shift=1),
    )
    found = {
        "prism": dataclasses.replace(
            base, batch_size=8, hold_weight=0.5, weight_decay=0.01, lr_schedule="cosine"
        ),
        "two-stage": dataclasses.replace(base, regime="two-stage"),
        "onboard-bc": dataclasses.replace(
            base,
            regime="onboard-bc",
            weight_state=0.5,
            model=dataclasses.replace(base.model, state_head=("ee",)),
        ),
        "privileged-bc": dataclasses.replace(base, regime="privileged-bc"),
        "chunk": dataclasses.replace(
            base, rotation_action="target", model=dataclasses.replace(base.model, action_chunk=3)
        ),
    }
    found["resume"] = resume_config(runs)  # the uninterrupted twin of the killed run
    return {name: dataclasses.replace(cfg, out=runs / name) for name, cfg in found.items()}


def resume_argv(data: Path, out: Path) -> list[str]:
    """`magic train` arguments of the run that is killed and resumed."""
    return [
        *["--data", str(data), "--out", str(out), "--steps", "6", "--batch-size", "7"],
        *["--ema-decay", "0.9", "--checkpoint-every", "3", "--log-every", "1"],
        *["--num-workers", "0", "--num-threads", "1", "--no-progress"],
        *["--augment.prob", "0.8", "--augment.shift", "1"],
        *["--model.embed-dim", "16", "--model.morph-dim", "8", "--model.hidden-dim", "32"],
    ]


def resume_config(out: Path, data: Path = Path("unused")) -> PRISMConfig:
    return tyro.cli(TrainCommand, args=resume_argv(data, out)).config


def gradients(cfg: PRISMConfig, dataset: PrismDataset) -> dict[str, torch.Tensor]:
    """The averaged gradients of one batch of `cfg` from fresh weights, per stage of its regime
    (`<stage>/<parameter>`): on several processes each rank takes its share of the batch.

    Adam hardly sees a wrong scale of the gradient (it divides by its size), so the weights after
    some steps cannot tell a sum over the ranks from their mean; the gradients can.
    """
    trainer = Trainer(cfg)
    dataset = dataset.with_action_chunk(cfg.model.action_chunk)
    rows = trainer.dist.share(cfg.batch_size)
    indices = np.random.default_rng(7).permutation(len(dataset))[: cfg.batch_size]
    batch = {k: torch.as_tensor(v) for k, v in dataset[indices[rows]].items()}
    found = {}
    for stage in dict.fromkeys([trainer.stage(1), trainer.stage(cfg.steps)]):
        torch.manual_seed(cfg.seed)
        model = build_model(cfg.model, dataset.statistics(), "cpu")
        generator = torch.Generator().manual_seed(1)
        trainer._total(trainer._losses(model, batch, stage, generator), stage).backward()
        trainer.dist.average_gradients(model.parameters(), cfg.batch_size)
        for name, p in model.named_parameters():
            if p.grad is not None:
                found[f"{stage}/{name}"] = p.grad
    return found


def watch_writes(root: Path) -> list[str]:
    """Record (in the returned list) each file this process opens for writing, creates, renames
    or removes under `root`."""
    writes: list[str] = []
    prefix = str(root)

    def hook(event: str, args: tuple[Any, ...]) -> None:
        if event == "open":
            path, mode, flags = args
            if mode is None:
                writing = bool(flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND))
            else:
                writing = any(c in mode for c in "wax+")
        else:
            path, writing = args[0], event in ("os.mkdir", "os.rename", "os.remove", "os.rmdir")
        if writing and isinstance(path, str | os.PathLike) and str(path).startswith(prefix):
            writes.append(f"{event} {path}")

    sys.addaudithook(hook)
    return writes


def worker(mode: str, data: Path, root: Path) -> None:
    """One rank. `fit`: every case (the first `fit` opens the process group, the others find it
    open), the resume case stopped at step 3 and resumed to 6 through `magic train`, and the
    gradients of every case. `kill`: the resume case, rank 0 dying in step `KILL_AT`. `hang`: the
    resume case, each rank writing its pid, rank 0 stopping in step `KILL_AT` until killed.
    `rerun`: `magic train --resume` of the case `hang` left."""
    rank = Distributed.from_environment().rank
    runs = root / "runs"
    writes = watch_writes(runs) if rank else []
    if mode == "kill":

        def die(policy: object, step: int) -> dict[str, float]:
            if step == KILL_AT:
                os.kill(os.getpid(), signal.SIGKILL)
            return {}

        Trainer(resume_config(runs / "killed")).fit(data, die, eval_every=1)
        return
    if mode == "hang":
        (root / f"rank{rank}.pid").write_text(str(os.getpid()))

        def hang(policy: object, step: int) -> dict[str, float]:
            if step == KILL_AT:  # rank 1 waits in step 5's all-reduce meanwhile
                (root / "hanging").write_text(str(step))
                time.sleep(600)
            return {}

        Trainer(resume_config(runs / "preempted")).fit(data, hang, eval_every=1)
        return
    if mode == "rerun":
        if train_main([*resume_argv(data, runs / "preempted"), "--resume"]):
            raise SystemExit("magic train failed")
        if rank:
            (root / f"rank{rank}-writes.json").write_text(json.dumps(writes))
        return
    dataset = PrismDataset(data, cache_images=True)
    found = cases(runs)
    for name, cfg in found.items():
        policy = Trainer(cfg).fit(dataset)
        if rank:
            torch.save(policy.model.state_dict(), root / f"rank{rank}-{name}.pt")
    stopped = resume_argv(data, runs / "stopped")
    if train_main([*stopped, "--steps", "3"]) or train_main([*stopped, "--resume"]):
        raise SystemExit("magic train failed")
    for name, cfg in found.items():
        torch.save(gradients(cfg, dataset), root / f"rank{rank}-gradients-{name}.pt")
    if rank:
        (root / f"rank{rank}-writes.json").write_text(json.dumps(writes))


def torchrun_command(mode: str, data: Path, root: Path) -> tuple[list[str], dict[str, str]]:
    """The command and environment of `worker(mode)` on two processes."""
    here = Path(__file__).parent
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(here), str(here.parents[1])]),
    }
    env.pop("WORLD_SIZE", None)
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc_per_node", "2", __file__, mode, str(data), str(root)]
    return command, env


def torchrun(mode: str, data: Path, root: Path) -> subprocess.CompletedProcess[str]:
    """Run `worker(mode)` on two processes; return the finished torchrun."""
    command, env = torchrun_command(mode, data, root)
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=180)


def wait_for(condition: Callable[[], bool], what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up after {timeout:.0f} s waiting for {what}")
        time.sleep(0.1)


def gone(pid: int) -> bool:
    """No process `pid`, or only its zombie (an orphan its new parent has not reaped yet)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return "\nState:\tZ" in status


def weights(path: Path) -> dict[str, dict[str, torch.Tensor]]:
    saved = load_checkpoint(path)
    return {"model": saved.model, "ema": saved.ema or {}}


def max_difference(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a)


def records(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """24 samples of 16 px in three episodes."""
    root = tmp_path_factory.mktemp("data16")
    write_shard(root / "shard_000.hdf5", num_episodes=3, steps=[6, 8, 10], image_size=16, seed=5)
    return root


@pytest.fixture(scope="module")
def two_processes(data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The root of every case trained on two processes (`runs/<case>`, `rank1-<case>.pt`)."""
    root = tmp_path_factory.mktemp("two")
    started = time.perf_counter()
    done = torchrun("fit", data, root)
    assert done.returncode == 0, done.stderr[-4000:]
    (root / "torchrun.log").write_text(done.stderr)
    print(f"two processes: {time.perf_counter() - started:.1f} s for {len(cases(root))} runs")
    return root


def test_shares_split_the_batch_and_bad_placements_are_named() -> None:
    """Contiguous shares that cover the batch once (the first ranks one row more); a batch smaller
    than the world, a fixed GPU and contradicting variables are errors naming the values."""
    for batch, world in ((7, 2), (8, 2), (10, 4), (3, 3)):
        ranks = [Distributed(r, world, r, world) for r in range(world)]
        rows = [np.arange(batch)[d.share(batch)] for d in ranks]
        assert np.array_equal(np.concatenate(rows), np.arange(batch))
        assert max(map(len, rows)) - min(map(len, rows)) <= 1
        assert sum(d.weight(batch) for d in ranks) == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="batch_size=1 is smaller than the 2 processes"):
        Distributed(0, 2, 0, 2).share(1)
    with pytest.raises(ConfigError, match="device='cuda:1' with 2 processes"):
        Distributed(0, 2, 0, 2).device_name("cuda:1")
    assert Distributed().device_name("cuda:1") == "cuda:1"  # one process: as configured
    assert Distributed(1, 2, 1, 2).device_name("cpu") == "cpu"
    env = {"RANK": "3", "WORLD_SIZE": "4", "LOCAL_RANK": "1", "LOCAL_WORLD_SIZE": "2"}
    assert Distributed.from_environment(env) == Distributed(3, 4, 1, 2)
    assert Distributed.from_environment({}) == Distributed()
    with pytest.raises(ConfigError, match="RANK=4, WORLD_SIZE=4"):
        Distributed.from_environment({**env, "RANK": "4"})
    with pytest.raises(ConfigError, match="WORLD_SIZE='two' is not an integer"):
        Distributed.from_environment({"WORLD_SIZE": "two"})


def test_two_processes_equal_one_in_every_regime(
    data: Path, two_processes: Path, tmp_path: Path
) -> None:
    """After the run, both ranks hold the same bits, within 1e-6 of one process trained on the
    same global batches (weights and their EMA); the logged losses agree to 1e-5."""
    dataset = PrismDataset(data, cache_images=True)
    for name, cfg in cases(tmp_path).items():
        Trainer(cfg).fit(dataset)
        two = two_processes / "runs" / name
        got, want = weights(two / CHECKPOINT_NAME), weights(cfg.out / CHECKPOINT_NAME)
        rank1 = torch.load(two_processes / f"rank1-{name}.pt", weights_only=True)
        for key, value in rank1.items():  # the acting weights: the EMA
            assert torch.equal(value, got["ema"][key]), (name, key)
        for part in ("model", "ema"):
            assert max_difference(got[part], want[part]) <= 1e-6, (name, part)
        logged, single = records(two), records(cfg.out)
        assert [r["step"] for r in logged] == [r["step"] for r in single], name
        for ours, theirs in zip(logged, single, strict=True):
            assert ours["loss"] == pytest.approx(theirs["loss"], rel=1e-5, abs=1e-7), name


def test_gradients_are_the_mean_over_the_global_batch(data: Path, two_processes: Path) -> None:
    """Each rank's averaged gradients are the same bits, within 1e-5 of the largest entry of one
    process's gradient of the whole batch, in every stage of every case (float32 sums in another
    order differ by ~1e-6 of it)."""
    dataset = PrismDataset(data, cache_images=True)
    for name, cfg in cases(two_processes / "single").items():
        want = gradients(cfg, dataset)
        got = [torch.load(two_processes / f"rank{r}-gradients-{name}.pt") for r in (0, 1)]
        assert got[0].keys() == got[1].keys() == want.keys(), name
        for key, value in want.items():
            assert torch.equal(got[0][key], got[1][key]), (name, key)
            error = float((got[0][key] - value).abs().max() / value.abs().max().clamp_min(1e-12))
            assert error <= 1e-5, (name, key, error)


def test_only_rank_0_writes(two_processes: Path) -> None:
    """Each run folder holds the usual four files, written by rank 0 alone; of `magic train`'s
    two runs (stop, resume) rank 0 alone reports."""
    runs = two_processes / "runs"
    assert {p.name for p in runs.iterdir()} == {*cases(runs), "stopped"}
    for run in runs.iterdir():
        assert {p.name for p in run.iterdir()} == RUN_FILES, run.name
    assert json.loads((two_processes / "rank1-writes.json").read_text()) == []
    assert (two_processes / "torchrun.log").read_text().count("magic train: trained") == 2


def test_stopped_run_resumes_through_magic_train(two_processes: Path) -> None:
    """`magic train --steps 3`, then `--steps 6 --resume`, on two processes: the bits of the
    uninterrupted two-process run, and its six logged steps."""
    runs = two_processes / "runs"
    got, want = weights(runs / "stopped" / CHECKPOINT_NAME), weights(runs / "resume/checkpoint.pt")
    for part in ("model", "ema"):
        assert max_difference(got[part], want[part]) == 0.0, part
    assert [r["step"] for r in records(runs / "stopped")] == list(range(1, 7))


def test_killed_run_resumes_to_the_uninterrupted_weights(
    data: Path, two_processes: Path, tmp_path: Path
) -> None:
    """Rank 0 is killed in step 4 of 6 (its checkpoint holds step 3); resumed from that checkpoint
    (here on one process) the run ends within 1e-6 of the uninterrupted two-process run."""
    killed = torchrun("kill", data, tmp_path)
    assert killed.returncode != 0
    assert "SIGKILL" in killed.stderr, killed.stderr[-4000:]
    run = tmp_path / "runs" / "killed"
    assert load_checkpoint(run / CHECKPOINT_NAME).step == 3
    assert {p.name for p in run.iterdir()} == RUN_FILES
    cfg = dataclasses.replace(resume_config(run), resume=True)
    Trainer(cfg).fit(PrismDataset(data, cache_images=True))
    got, want = weights(run / CHECKPOINT_NAME), weights(two_processes / "runs/resume/checkpoint.pt")
    for part in ("model", "ema"):
        assert max_difference(got[part], want[part]) <= 1e-6, part
    assert [r["step"] for r in records(run) if "loss" in r] == list(range(1, 7))


@pytest.mark.slow
def test_preempted_run_reruns_to_the_uninterrupted_bits(
    data: Path, two_processes: Path, tmp_path: Path
) -> None:
    """The launcher and both ranks SIGKILLed in step 4 of 6 (the checkpoint holds step 3), then
    the same `magic train` rerun with `--resume` on two processes: the bits of the uninterrupted
    two-process run and its six logged steps, the rerun's files written by rank 0 alone."""
    command, env = torchrun_command("hang", data, tmp_path)
    with (tmp_path / "torchrun.log").open("w") as log:
        launcher = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)

    def kill_all() -> list[int]:
        """SIGKILL the launcher, then the ranks that wrote their pid (it cannot react to them)."""
        ranks = [int(f.read_text()) for f in sorted(tmp_path.glob("rank*.pid"))]
        for pid in (launcher.pid, *ranks):
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)
        return ranks

    try:
        wait_for(lambda: (tmp_path / "hanging").exists() or launcher.poll() is not None, "step 4")
        assert launcher.poll() is None, (tmp_path / "torchrun.log").read_text()[-4000:]
        ranks = kill_all()
        assert len(ranks) == 2
        assert launcher.wait(timeout=30) == -signal.SIGKILL
        wait_for(lambda: all(map(gone, ranks)), "the killed ranks to exit", timeout=30)
    finally:
        kill_all()  # a failed check above leaves no rank sleeping
    run = tmp_path / "runs" / "preempted"
    assert load_checkpoint(run / CHECKPOINT_NAME).step == 3
    assert {p.name for p in run.iterdir()} == RUN_FILES
    rerun = torchrun("rerun", data, tmp_path)
    assert rerun.returncode == 0, rerun.stderr[-4000:]
    got, want = weights(run / CHECKPOINT_NAME), weights(two_processes / "runs/resume/checkpoint.pt")
    for part in ("model", "ema"):
        assert max_difference(got[part], want[part]) == 0.0, part
    assert [r["step"] for r in records(run) if "loss" in r] == list(range(1, 7))
    assert json.loads((tmp_path / "rank1-writes.json").read_text()) == []
    assert rerun.stderr.count("magic train: trained") == 1


def largest_differences(a: EvalResult, b: EvalResult) -> dict[str, float]:
    """Per named term, the largest |a − b| over the episodes' final and smallest values."""
    found: dict[str, float] = {}
    for ours, theirs in zip((*a.final, *a.smallest), (*b.final, *b.smallest), strict=True):
        assert ours.keys() == theirs.keys()
        for key, value in ours.items():
            found[key] = max(found.get(key, 0.0), abs(value - theirs[key]))
    return found


@pytest.mark.slow
def test_evaluator_scores_a_two_process_policy_as_one_process(
    data: Path, two_processes: Path, tmp_path: Path
) -> None:
    """`optimize.evaluate` gives the `prism` case written by torchrun on two processes the
    successes and steps of its one-process twin (2 reach episodes, 2 designs, π_R and π_P); each
    final and smallest term lies no farther from the twin's than the twin's own lie apart when
    only the evaluator's batch changes (envs_per_worker 1 against 2): not the same bits.

    The weights differ in ~1 % of their entries by up to 6e-7 (float32 sums in another order),
    so some float32 actions differ in their last bit, and 200 steps of an untrained policy carry
    that into the terms; the evaluator's batch of 1 or 2 observations does the same to one
    policy (docs/prism.md, "Training on several processes", has the numbers).
    """
    from optimize.evaluate import evaluate

    cfg = cases(tmp_path)["prism"]
    Trainer(cfg).fit(PrismDataset(data, cache_images=True))
    two_vs_one: dict[str, float] = {}
    batch_noise: dict[str, float] = {}
    # (run, envs_per_worker): the two-process policy, its twin, the twin with a batch of 1
    scored = ((two_processes / "runs/prism", 2), (cfg.out, 2), (cfg.out, 1))
    for morph in (None, {"bicep": 0.2}):
        for mode in ("onboard", "privileged"):
            two, one, alone = (
                evaluate(str(run), morph, "reach", 2, mode=mode, envs_per_worker=envs)
                for run, envs in scored
            )
            assert (two.seeds, two.successes, two.steps) == (one.seeds, one.successes, one.steps)
            for found, (a, b) in ((two_vs_one, (two, one)), (batch_noise, (alone, one))):
                for key, gap in largest_differences(a, b).items():
                    found[key] = max(found.get(key, 0.0), gap)
    assert two_vs_one.keys() == batch_noise.keys()
    print(f"largest differences: two processes {two_vs_one}; batch of 1 {batch_noise}")
    for key, gap in two_vs_one.items():
        assert gap <= batch_noise[key], (key, gap, batch_noise[key])


@pytest.mark.slow
def test_ray_train_workers_equal_torchrun(
    data: Path, two_processes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`train_with_ray` on 2 CPU workers (Ray Train's TorchTrainer, gloo) writes the four files
    of a run and the bits of the `prism` case of torchrun on two processes; the run folder's
    path may be relative (Ray starts each worker in a folder of its own)."""
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.train.torch")
    monkeypatch.chdir(tmp_path)
    cfg = cases(Path("runs"))["prism"]
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = train_with_ray(cfg, data, num_workers=2, storage_path="ray")
    finally:
        if started:
            ray.shutdown()
    assert out == tmp_path / "runs" / "prism"
    assert {p.name for p in out.iterdir()} == RUN_FILES
    got, want = weights(out / CHECKPOINT_NAME), weights(two_processes / "runs/prism/checkpoint.pt")
    for part in ("model", "ema"):
        assert max_difference(got[part], want[part]) == 0.0, part


def test_ray_train_missing_names_the_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Without Ray Train, `train_with_ray` is an ImportError naming the `ray` extra."""
    monkeypatch.setitem(sys.modules, "ray.train", None)  # `import ray.train` now fails
    with pytest.raises(ImportError, match=r"needs Ray Train .*pip install 'morphgym\[ray\]'"):
        train_with_ray(PRISMConfig(out=tmp_path / "run"), tmp_path, num_workers=2)


if __name__ == "__main__":
    worker(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]))
