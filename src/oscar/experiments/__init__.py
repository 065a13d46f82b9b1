"""The paper's experiments as grids of runs: the named specs (`specs`), the scheduler that runs a
spec's cells on a local pool or Ray (`scheduler`), the analysis of their results into the
report's tables and figures (`analysis`), the model-accuracy measurement a grid's cells run
(`accuracy`), the `oscar experiment` command (`command`), and standalone studies (`studies`)."""
