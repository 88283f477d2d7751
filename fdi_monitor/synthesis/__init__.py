"""LMI gain synthesis with cvxpy (docs/method.md §4.2 for the PI multiobserver, §5.6 for the
descriptor PMID/PD observers).  Every design returns gains plus a :class:`Certificate`."""
from fdi_monitor.synthesis.certificate import Certificate, SynthesisError, lmi_max_eig

__all__ = ["Certificate", "SynthesisError", "lmi_max_eig"]
