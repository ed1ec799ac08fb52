"""Sweeps of many co-simulations: specs (``spec``), the runs table and resume (``sweep``), the
executors (``executors``: one run, serial, process pool; ``dask_executor``), and summary.md with
the sweep's plots (``report``)."""
