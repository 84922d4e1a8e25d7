"""Experiments: scenario files, the in-process and multi-process graphs, the runner and the plots."""
