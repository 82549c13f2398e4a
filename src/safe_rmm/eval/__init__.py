"""Closed-loop evaluation: episodes, metrics, result cells and reports."""
