"""Your own plant, from recorded bags alone: identify → design → calibrate → validate.

The generic offline workflow (no ROS, no DDS; the bag is read behind one call,
:func:`fdi_monitor.bag.read_topic_columns`, the bag layer's generated codec):

* :mod:`~fdi_monitor.workflow.records` -- ``TOPIC.FIELD`` signal names, reading the mapped
  fields of fault-free bags and aligning inputs and outputs on one time base;
* :mod:`~fdi_monitor.workflow.identify` -- multi-model identification from bags, NRMSE against a
  single global model on held-out data;
* :mod:`~fdi_monitor.workflow.calibrate` -- thresholds for a target false-alarm rate (alarms per
  hour), cross-validated on held-out bags;
* :mod:`~fdi_monitor.workflow.validate` -- additive sensor faults injected into recorded data:
  delays, false alarms, isolation, minimal detectable faults.

docs/own_plant.md walks through it on the induction motor of paper [DFIM] section 6.
"""
