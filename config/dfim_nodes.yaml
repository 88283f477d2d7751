# ROS 2 parameters file — DFIM drive (seed 000): simulator, observer, recorder.
# Used by launch/dfim_monitor.launch.py (ros2 launch) and `fdi-monitor launch dfim` /
# `fdi-monitor demo dfim` (DDS backend). Every parameter is documented in docs/nodes.md;
# the values here are the presets' defaults (test_nodes_params.py checks that they agree).

dfim_simulator:
  ros__parameters:
    # Plant: 'dfim' or 'satellite'.
    plant: "dfim"
    # Seed of the plant's random streams (excitation, load, sensor noise).
    seed: 0
    # DFIM operating scenario (dfim_fdi.plant.SCENARIOS); unused by the satellite.
    scenario: "monitoring"
    # Fault scenario: YAML mapping channel → fdi_monitor.faults spec, in plant units.
    faults: "{speed: {type: step, amplitude: 10.0, start: 15.0, end: 25.0}, i_rd: {type: step, amplitude: 3.0, start: 30.0, end: 40.0}, i_rq: {type: step, amplitude: 1.0, start: 45.0, end: 55.0}}"
    # Sensor noise σ per output in plant units; [-1.0] keeps the plant default.
    noise_std: [-1.0]
    # Simulated time to publish, s (0: until stopped).
    duration_s: 0.0
    # Simulated seconds per wall-clock second (> 0).
    realtime_factor: 1.0
    # Wall time to wait before the first sample (discovery and matching).
    start_delay_s: 1.0
    # Wait (up to wait_timeout_s) until this many subscriptions match the measurement and the input topic.
    wait_for_subscribers: 0
    # Wait (up to wait_timeout_s) until this many subscriptions match each truth topic (a recorder).
    wait_for_truth_subscribers: 0
    # Longest wait for wait_for_subscribers, s.
    wait_timeout_s: 10.0
    # Wall time to keep the node alive after the last sample (reliable delivery).
    linger_s: 0.5
    # Measured outputs y (SI units).
    measurement_topic: "/dfim/measurement"
    # Plant input u (SI units).
    input_topic: "/dfim/input"
    # Fault- and noise-free outputs (SI).
    truth_output_topic: "/dfim/truth/output"
    # True faults per channel (SI).
    truth_fault_topic: "/dfim/truth/fault"
    # header.frame_id of every message.
    frame_id: "dfim"
    # Publisher history: 0 = reliable keep-all (a slow subscriber slows the simulator down instead of losing samples), N = reliable keep-last N.
    qos_depth: 0

dfim_observer:
  ros__parameters:
    # Monitor file (CONTRACTS.md 'Monitor'); a bare name is looked up in the package's config/ directory, a relative path against the working directory.
    monitor_file: "dfim_monitor.yaml"
    # Plant name, used as DiagnosticStatus.hardware_id.
    plant: "dfim"
    # Topic carrying the measured outputs y.
    measurement_topic: "/dfim/measurement"
    # Message type of measurement_topic.
    measurement_type: "geometry_msgs/msg/Vector3Stamped"
    # Field path of each output y_j in the measurement message.
    measurement_fields: ["vector.x", "vector.y", "vector.z"]
    # Unit of each measurement field on the topic (SI).
    measurement_units: ["rad/s", "A", "A"]
    # Unit of each output in the model (conversion topic → model).
    model_output_units: ["rpm", "A", "A"]
    # Topic carrying the inputs u (equal to measurement_topic: one message carries both).
    input_topic: "/dfim/input"
    # Message type of input_topic.
    input_type: "geometry_msgs/msg/Vector3Stamped"
    # Field path of each input u_i in the input message.
    input_fields: ["vector.x"]
    # Unit of each input field on the topic.
    input_units: ["Hz"]
    # Unit of each input in the model.
    model_input_units: ["Hz"]
    # Topic-side unit of each fault channel's residual, evaluation and fault estimate.
    fault_units: ["rad/s", "A", "A"]
    # Model-side unit of each fault channel's fault signal.
    model_fault_units: ["rpm", "A", "A"]
    # Output estimate ŷ (Vector3Stamped, topic units).
    estimate_topic: "/dfim/observer/output_estimate"
    # Residual y − ŷ (Vector3Stamped, topic units).
    residual_topic: "/dfim/observer/residual"
    # Fault estimate (MonitorStep.fault_signal, Vector3Stamped, topic units).
    fault_topic: "/dfim/observer/fault_estimate"
    # Evaluated residual compared with the thresholds (Vector3Stamped, topic units).
    evaluation_topic: "/dfim/observer/evaluation"
    # diagnostic_msgs/DiagnosticArray output.
    diagnostics_topic: "/diagnostics"
    # Input silence (node clock) after which every channel is STALE.
    stale_timeout_s: 1.0
    # How often the silence is checked (node clock).
    stale_check_period_s: 0.2
    # Exit after this much input silence following the last message (0: never); for batch-like runs (demo).
    idle_exit_s: 0.0
    # A gap of more missing samples re-initialises observer and evaluation from the next valid sample.
    max_gap_samples: 50
    # How long (stamp time) a channel stays at least WARN after an input problem.
    warn_hold_s: 1.0
    # Diagnostics publication period in stamp time (also published at once on any change).
    diagnostics_period_s: 0.1
    # When input queues up (a backlog), up to this many samples go through the monitor's batch path at once (same numbers as step by step); 1 = always one by one.
    max_batch: 256
    # Most messages of one stream kept waiting for their partner (same stamp) while the other stream lags behind (a memory bound; the executor may deliver long runs of one topic).
    sync_queue: 100000
    # Input subscription history: 0 = reliable keep-all (loss-free), N = reliable keep-last N.
    input_qos_depth: 0
    # Output publisher history: 0 = reliable keep-all (loss-free towards a recorder), N = reliable keep-last N.
    output_qos_depth: 0

# The recorder (docs/recorder.md); `fdi-monitor launch --record` and the launch file
# add `output` and the list of `topics` of this plant.
dfim_recorder:
  ros__parameters:
    compression: "zstd"
    max_chunk_age: 1.0
    discovery_period: 0.5
