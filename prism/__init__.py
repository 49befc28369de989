"""prism: the PRISM trainer and the MAGIC policy (in progress)."""
