"""Synthetic raw files in the real formats, with known truth, for tests, benchmarks and the demo."""
