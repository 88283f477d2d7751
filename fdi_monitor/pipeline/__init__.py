"""What the observer node and the offline replay share, without any middleware.

One concept per module:

* :mod:`~fdi_monitor.pipeline.config` — the parameter table and its checks;
* :mod:`~fdi_monitor.pipeline.mapping` — message fields ↔ vectors, units;
* :mod:`~fdi_monitor.pipeline.pairing` — measurement/input pairing by stamp;
* :mod:`~fdi_monitor.pipeline.guard` — stamp and content checks, counters;
* :mod:`~fdi_monitor.pipeline.core` — guard → monitor → status records;
* :mod:`~fdi_monitor.pipeline.status` — status records and their messages;
* :mod:`~fdi_monitor.pipeline.stale` — silence on the node clock;
* :mod:`~fdi_monitor.pipeline.app` — the whole chain from messages to output values.
"""
from fdi_monitor.pipeline.app import OUTPUT_KEYS, ObserverApp, Sample, normalise_type
from fdi_monitor.pipeline.config import PARAMETERS, ObserverConfig, preset_parameters, resolve_config_file
from fdi_monitor.pipeline.core import ObserverCore, Outcome
from fdi_monitor.pipeline.guard import PROBLEM_KINDS, InputGuard, Verdict
from fdi_monitor.pipeline.pairing import PairSync

__all__ = ["OUTPUT_KEYS", "ObserverApp", "Sample", "normalise_type", "PARAMETERS", "ObserverConfig",
           "preset_parameters", "resolve_config_file", "ObserverCore", "Outcome", "PROBLEM_KINDS",
           "InputGuard", "Verdict", "PairSync"]
