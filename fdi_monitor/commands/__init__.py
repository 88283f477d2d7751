"""Subcommands of ``fdi-monitor``: one module each, exposing ``register(subparsers)``.

Modules here must import heavy dependencies (cvxpy, matplotlib, DDS) inside their
``func`` so that ``fdi-monitor --help`` stays fast and works without them.
"""
