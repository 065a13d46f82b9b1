"""The project's envs through other libraries' interfaces (each an optional extra).

`gymnasium` registers every task as a Gymnasium vector env (`oscar/Trace-v0`, ...) over the
project's own `TaskEnv`: `import oscar.integrations.gymnasium`, then `gymnasium.make_vec`. The
`gym` extra installs Gymnasium; the `skrl` extra adds skrl, whose own wrapper takes these envs
as they are (`examples/train_skrl_trace.py`). Nothing here is imported by `import oscar`.
"""
