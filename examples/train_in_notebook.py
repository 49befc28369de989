# %% [markdown]
# # Train a MAGIC policy and score designs, from Python
#
# The same stages as `magic run`, as notebook cells (VS Code / Jupyter read the `# %%` markers).
# Sizes are tiny so that this runs on a laptop CPU in a few minutes; scale `EPISODES`, `STEPS` and
# `IMAGE_SIZE` up for real results. It also runs as a script (`python examples/train_in_notebook.py`);
# that is why it uses one worker: `workers > 1` spawns processes, and a script that starts them from
# top-level code needs Python's `if __name__ == "__main__":` guard (a notebook does not).

# %%
from pathlib import Path

import morphgym  # import before mujoco: it picks the headless GL backend
from morphgym.collect import CollectConfig, collect
from optimize.evaluate import evaluate
from prism import PRISMConfig, Trainer, load_policy

OUT = Path("runs/notebook")
EPISODES, STEPS, IMAGE_SIZE = 40, 300, 64

# %% Collect expert demonstrations across random designs (Algorithm 1)
summary = collect(
    CollectConfig(
        task="reach",
        episodes=EPISODES,
        morph="random",
        workers=1,  # 2 in a notebook or under a __main__ guard: twice as fast on 2 cores
        out=OUT / "data",
        image_size=IMAGE_SIZE,
    )
)
print(summary["episodes"], "episodes,", f"{summary['success_rate']:.0%} of attempts succeeded")

# %% Train PRISM: one network, onboard and privileged branches aligned in latent space
cfg = PRISMConfig(
    out=OUT / "policy",
    steps=STEPS,
    batch_size=32,
    resume=(OUT / "policy" / "checkpoint.pt").exists(),
)
policy = Trainer(cfg).fit(OUT / "data")

# %% Act in an env with the onboard policy π_R
import gymnasium as gym  # noqa: E402

env = gym.make("MorphReach-v0", morph={"bicep": 0.1}, image_size=IMAGE_SIZE)
obs, _ = env.reset(seed=0)
policy = load_policy(OUT / "policy")
print("onboard action", policy.act(obs, mode="onboard"))
print("privileged action", policy.act(obs, mode="privileged"))

# %% Score two designs with the surrogate (same seeds for both: a paired comparison)
for design in (morphgym.Morphology.human(), morphgym.Morphology(bicep=0.2, torso=-0.1)):
    result = evaluate(str(OUT / "policy"), design, "reach", episodes=10, image_size=IMAGE_SIZE)
    lo, hi = result.interval
    print(design.to_dict(), f"success {result.success_rate:.0%} (95 % CI {lo:.0%}–{hi:.0%})")
