"""Loaded by pytest before any test module: importing sensectl first pins the numeric
environment (``sensectl.numeric_env.pin``) before a test or a plugin loads numpy, so the suite
computes the same bits as the command line."""

import sensectl  # noqa: F401
