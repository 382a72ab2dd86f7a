"""Evaluation: scores of a model against ground truth, report tables and figures."""

from siam.evaluate.stage import run

__all__ = ["run"]
