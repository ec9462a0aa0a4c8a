"""The experiments wing: what runs experiments and writes ``results/``: the tools
(``tools.py``), the LightningCLI (``lightning.py``), sweeps, the servo benchmark's run driver,
the training and data benchmarks, the data preview, and the reports."""
