"""Numerical infrastructure: CasADi code generation and compiled calls on numpy arrays."""
