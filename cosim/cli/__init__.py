"""The command line, ``python -m cosim``: ``main`` (the one parser and the exit statuses),
``run`` (run, compare), ``sweep``, ``host_env`` (host-env), ``common`` (what they share)."""
