"""Diagram file formats: loading, saving and the safe expression evaluator."""
