"""Benchmark bodies behind ``reform bench``."""
