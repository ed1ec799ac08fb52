"""A user's own package named ``dualarm`` (tests/test_foreign_modules.py): a modified copy of
the project's math that an FMU bundles. Nothing of the project's dualarm is in it."""

#: This copy's mark: the host's dualarm has no attribute of this name.
OWN_COPY = True
