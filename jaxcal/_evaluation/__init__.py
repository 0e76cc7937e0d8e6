"""Evaluation: output errors of a model against the truth over the workspace, and the
compensation table."""
