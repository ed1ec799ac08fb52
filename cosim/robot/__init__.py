"""The dual-arm robot on the engine: its system (``system``, names from ``dualarm.interface``),
the Python API (``api``: run, compare, run_system), the figures (``plots``), the text and HTML
reports (``report``, ``html_report``) and the pytest plugin (``testing``)."""
