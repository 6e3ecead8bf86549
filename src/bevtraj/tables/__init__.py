"""The paper's tables on the embedded world, regenerated from the command line (``bevtraj tables``).

:mod:`~bevtraj.tables.budgets` fixes how much every model is trained (optimizer steps, never
wall-clock time), :mod:`~bevtraj.tables.specs` which models and ablations each table needs and how
its rows and columns read, :mod:`~bevtraj.tables.runner` trains, evaluates and writes the Markdown.
"""
