"""optimize: the surrogate evaluator, the morphology search and its report (joins morphgym and prism)."""

__all__: list[str] = []
