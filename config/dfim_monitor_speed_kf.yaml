# DFIM fault monitor with the speed channel from an augmented Kalman filter with a load-torque state (docs/speed_channel.md); current channels as the base monitor. Made by `python -m dfim_fdi.speed_channel`
format: fdi_monitor/monitor
format_version: 1
channels: [speed, i_rd, i_rq]
observer:
  kind: channel_mix
  observers:
  - kind: pi_multiobserver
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
  - kind: kalman_bias
    model: dfim_arx8_load.yaml
    bias_intensity: [0.0021392484720523307, 0.06532260213075886, 0.009057977759425661]
    disturbance_intensity: [1.0]
    disturbance_time_constant: [0.5]
    leak_compensation:
      channels: [speed]
      dead_zone: [0.0, 0.6093769417599113, 0.3423080698595096]
      widen: 1.0
      hold_time: 0.1
  source: [1, 0, 0]
evaluation:
  source: fault_signal
  signal: lowpass
  tau: [0.02, 0.05, 0.05]
  adaptive:
    inputs: [0]
    smooth_tau: 0.005
    decay_tau: [0.1, 0.1, 0.1]
    gain: [7.242812276219328e-05, 0.002088996498573733, 0.0010865024225007994]
  thresholds: [0.17901079128337583, 0.7289924825569125, 0.24466591421983166]
  hysteresis: 0.8
  latch: true
  release_after_s: 3.0
  noise_adaptive:
    level: [0.011479718197935772, 0.0, 0.0]
    window_s: 0.5
    margin: 1.4
isolation:
  signature:
  - [1, 0, 0]
  - [0, 1, 0]
  - [0, 0, 1]
  mode: strong
validity:
  envelope: from_model
  margin: 0.3
  hold_s: 1.0
  disturbance:
    name: load (unmeasured)
    direction: [0.0, -0.974, -0.2267]
    tau: 0.05
    noise_perp: 0.0967
    consistency: 1.5
    cone: 0.3
    bound: 2.35
    hold_s: 3.0
    level: 0.8
estimate:
  lowpass_tau: [0.0, 0.2, 0.02]
provenance:
  made_by: dfim_fdi.reproduce
  observer: shipped_membership
  variant: lowpass_0.05s_activity_auto
  quick: false
  calibration_seeds: [100, 101, 102, 103, 104, 105]
  estimate_design_seeds: [400, 401, 402]
  model_sha256: 973e0c42831113835c094aa004e953ad09061c54f74b545445d1eacf76e01e05
  exported_with: python -m dfim_fdi.monitor_design --from DIR
  speed_channel:
    made_by: dfim_fdi.speed_channel
    arx_order: 8
    tau_b: [0.07, 0.01, 0.01]
    load_intensity: 1.0
    load_time_constant: 0.5
    tau_eval: 0.02
    safety_factor: 1.4
    design_margin: 0.8
    leak_compensation:
      dead_zone_sigmas: 2.0
      design_seeds: [2020, 2021, 2022, 2023, 2024, 2025, 2026, 2027, 2028, 2029]
      large_current_steps:
      - [i_rd, 3.0]
      - [i_rq, 1.0]
    noise_adaptive:
      design_seeds: [630, 631, 632, 633, 634, 635, 636, 637, 638, 639, 2020, 2021, 2022, 2023, 2024, 2025, 2026, 2027, 2028,
        2029]
      noise_x2_design_seeds: [2020, 2021, 2022, 2023, 2024, 2025, 2026, 2027, 2028, 2029]
      windows: [0.25, 0.5, 1.0]
      trace:
      - {window_s: 0.25, nominal_max_ratio: 1.452, margin: 1.55, noise_x2_worst: 0.9552}
      - {window_s: 0.5, nominal_max_ratio: 1.346, margin: 1.4, noise_x2_worst: 0.928}
      - {window_s: 1.0, nominal_max_ratio: 1.275, margin: 1.35, noise_x2_worst: 1.0595}
    calibration_seeds: [100, 101, 102, 103, 104, 105]
    design_free_seeds: [630, 631, 632, 633, 634, 635, 636, 637, 638, 639]
    design_current_fault_seeds: [610, 611]
    estimate_design_seeds: [400, 401, 402]
