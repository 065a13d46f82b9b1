"""What is made of a grid's results: read from its cells' small result files only, so that it
can be rebuilt from what is committed, without checkpoints.

    results.py   a grid's spec, cells and finished results (`Results`)
    stats.py     numbers over seeds, the paper's "Δ over the best baseline", curves
    paper.py     the paper's published numbers (Table I, Table II) as data
    tables.py    the report's tables (Table I's and Table II's layouts, returns, accuracy, timing)
    figures.py   learning curves (of a grid, and of run directories)
    report.py    `report.md` and its headline figures (`oscar experiment report`)
    summary.py   Table I across grids (`oscar experiment summary`)
"""
