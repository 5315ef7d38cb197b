"""From a validated diagram to an executable plan (graph, order, layout)."""

from .plan import Plan, compile_diagram

__all__ = ["Plan", "compile_diagram"]
