"""The grid scheduler: a spec expanded into cells with dependencies, run on a local pool or on
Ray, idempotent and resumable; it writes each cell's small result into the grid directory and
knows nothing of what is made of them (`oscar.experiments.analysis`).

    cells.py         Cell, the expansion of a spec, the selection of some cells
    kinds.py         the kinds of cell in one table: command, result, run size
    commands.py      what a cell runs (an `oscar` command line)
    collect.py       what a finished cell leaves (its result, from its command's files)
    griddir.py       the grid directory: its files, creating and opening one
    cores.py         leasing a cell's cores
    launch.py        a cell's process (forked or exec'd), ending with the grid
    execute.py       running one cell to its end and recording its outcome
    options.py       RunOptions and what they mean on this machine
    local.py         the local executor (a pool of processes)
    ray_executor.py  the Ray executor
    reuse.py         copying finished cells from other grids
    run.py           run_grid: the orchestration, with an on-finish callback
    status.py        a grid's status from its files (`oscar experiment status`)
"""
