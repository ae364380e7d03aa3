"""Evaluation: episode runner, metrics, statistics and reports."""
