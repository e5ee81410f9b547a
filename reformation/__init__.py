"""The outer edge: the ``reform`` command line, the launcher, benchmarks and analysis."""

__version__ = "0.1.0"
