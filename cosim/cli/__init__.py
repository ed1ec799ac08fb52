"""The command line, ``python -m cosim``: ``main`` (run, compare, host-env, the dispatch) and
``sweep`` (python -m cosim sweep)."""
