"""Metrics, benchmark runners, report tables and figures."""
