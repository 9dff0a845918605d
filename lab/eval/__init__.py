"""Evaluation: the lockstep evaluator, the metrics, the paper's Table II, run series."""
