"""Helpers shared by tests, importable as ``support`` (``pythonpath = ["tests"]`` in pyproject.toml), so
that no test module imports another."""
