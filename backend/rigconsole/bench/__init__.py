"""Benchmarks of the console's hot paths, run by hand; every comparison is measured in one run."""
