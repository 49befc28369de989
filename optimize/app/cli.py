"""The ``magic`` command: one entry point whose subcommands live with the stage they run.

Each subcommand's options are generated (with tyro) from that stage's config dataclass; this module only
dispatches, so ``morphgym`` never imports torch and ``prism`` never imports mujoco.
"""

from __future__ import annotations

import importlib
import sys

#: subcommand -> (module, function, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "run": ("optimize.app.pipeline", "main", "the whole pipeline: collect, train, search, report"),
    "plan": ("optimize.app.plan", "main", "what magic run would do: each stage's work and time"),
    "demo": ("morphgym.demo", "main", "render designs from both cameras and step every env"),
    "collect": ("morphgym.collect", "main", "collect expert demonstrations across designs"),
    "perturb": (
        "morphgym.perturb",
        "main",
        "expert-labelled states near each reach demonstration (DART without rollouts)",
    ),
    "export": ("morphgym.export", "main", "a dataset as a LeRobot (v3.0) or Minari dataset"),
    "train": ("prism.cli", "train_main", "train a PRISM policy on a collected dataset"),
    "dagger": ("optimize.app.dagger", "main", "DAgger rounds: roll out a policy, relabel, retrain"),
    "optimize": ("optimize.search", "main", "search link lengths with the policy as surrogate"),
    "inspect": (
        "morphgym.inspection",
        "main",
        "a design's quality sheet: renders, reach, occlusion",
    ),
    "report": ("optimize.report", "main", "best designs vs the human design, plots and videos"),
}


def _usage() -> str:
    lines = ["usage: magic COMMAND [options]   (magic COMMAND --help for its options)", ""]
    lines += [f"  {name:<10} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(
            f"magic: unknown command {name!r}; valid commands are {sorted(COMMANDS)}\n",
            file=sys.stderr,
        )
        print(_usage(), file=sys.stderr)
        return 2
    module, func, _ = COMMANDS[name]
    return int(getattr(importlib.import_module(module), func)(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
