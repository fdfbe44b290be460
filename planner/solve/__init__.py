"""Solving: optimality conditions, Newton continuation, per-sample and whole-path NLPs."""
