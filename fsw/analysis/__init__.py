"""Closed-loop analyses of a designed table that need the law: the convergence certificate and
the automatic D terms."""
