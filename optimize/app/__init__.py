"""optimize.app: the application on top of the search library: the ``magic`` command and the
pipeline it runs.

- ``cli``: the ``magic`` command, which dispatches to the subcommand of each stage.
- ``config``: ``magic run``'s :class:`~optimize.app.config.RunConfig`, which holds each stage's
  own config.
- ``presets``: the run configs of every scale (``--config tiny|quick|small|medium|paper|…``).
- ``pipeline``: ``magic run``: collection → PRISM → search → report, each stage resumable.
- ``dagger``: ``magic dagger``: roll out a policy, relabel with the expert, retrain.

A notebook imports from the modules: ``from optimize.app.pipeline import run``, ``from
optimize.app.presets import PRESETS``. The package itself imports nothing, so that ``magic
--help`` (``optimize.app.cli``) stays fast.
"""
