# DFIM fault monitor, chosen by `fdi-monitor reproduce seed000 --out DIR`; write it here with `python -m dfim_fdi.monitor_design --from DIR`
format: fdi_monitor/monitor
format_version: 1
channels: [speed, i_rd, i_rq]
observer:
  kind: pi_multiobserver
  model: dfim_multimodel.yaml
  validity: membership
  gains:
    method: b11_simple
    K_P:
    - - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
    - - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
    - - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
    - - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
    - - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
    - - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0]
    K_I:
    - [0.1, 0.0, 0.0]
    - [0.0, 0.1, 0.0]
    - [0.0, 0.0, 0.1]
evaluation:
  source: fault_signal
  signal: lowpass
  tau: 0.05
  adaptive:
    inputs: [0]
    smooth_tau: 0.005
    decay_tau: [0.2, 0.1, 0.1]
    gain: [0.004587491606888111, 0.002088996498573733, 0.0010865024225007994]
  thresholds: [0.5839650975070158, 0.7289924825569125, 0.24466591421983166]
  # latch: holds an ERROR across the gaps of a fault near the detection limit, clears by itself
  # after release_after_s at or below hysteresis x threshold (dfim_fdi.monitor_design.DECISION)
  hysteresis: 0.8
  latch: true
  release_after_s: 3.0
isolation:
  signature:
  - [1, 0, 0]
  - [0, 1, 0]
  - [0, 0, 1]
  mode: strong
validity:      # docs/validity.md: plausibility of every sample, and the identification data's envelope
  envelope: from_model
  margin: 0.3    # chosen on design seeds 700-702 (python -m dfim_fdi.validity_study design)
  hold_s: 1.0
  # the unmeasured load moves the i_rd and i_rq fault signals along one direction: ERRORs it explains
  # are WARN "outside model validity" (docs/validity.md; chosen on design seeds 610, 611 by
  # `python bench/design_load_rule.py`, dfim_fdi.monitor_design.LOAD_RULE)
  disturbance:
    name: load (unmeasured)
    direction: [0.0, -0.974, -0.2267]
    tau: 0.05
    noise_perp: 0.0967
    consistency: 1.5
    cone: 0.15
    bound: 2.35
    hold_s: 3.0
    level: 0.8
    onset_level: 1.0   # an unexplained sample starts an ERROR only above the threshold itself
    # the speed channel sees the load only at its steps: a small speed exceedance during a load step
    # of the matching sign starts no ERROR (python bench/design_load_rule.py, design seeds 610, 611, 2030-2039)
    transient: {sign: [-1.0, 0.0, 0.0], min_step: 0.335, bound: 1.33, hold_s: 0.0}
estimate:      # docs/detection.md §3: located jumps of the residual, segment means, a drift line on speed
  # chosen on design seeds 2010-2019 by `python -m dfim_fdi.estimate_study` (scored on 2110-2119)
  kind: jump
  lookback: [1.0, 0.3, 0.3]
  hold: 0.0
  blend: 0.05
  memory: 0.0
  resume_tolerance: 0.0
  line_threshold: [0.24, .inf, .inf]
  line_min: [2.0, 0.5, 0.5]
  idle_tau: null
  track_tau: 0.2
  track_threshold: [1.2, 1.1, 0.55]
  # the previous low pass beside the segment model, reported (to the segment's close) once the
  # model's fit error LPF_window((b - level)^2) exceeds threshold^2 (sinusoids, merged pulses)
  fallback_tau: [0.05, 0.2, 0.02]
  fallback_window: [1.0, 0.3, 1.0]
  fallback_threshold: [1.44, 0.66, 0.33]
  fallback_latch: true
provenance:
  made_by: dfim_fdi.reproduce
  observer: shipped_membership
  variant: lowpass_0.05s_activity_auto
  quick: false
  calibration_seeds: [100, 101, 102, 103, 104, 105]
  estimate_design_seeds: [2010, 2011, 2012, 2013, 2014, 2015, 2016, 2017, 2018, 2019]
  estimate_made_by: python -m dfim_fdi.estimate_study --fallback-only   # the reproduction chooses a low pass on 400-402
  model_sha256: 973e0c42831113835c094aa004e953ad09061c54f74b545445d1eacf76e01e05
  exported_with: python -m dfim_fdi.monitor_design --from DIR
