# DFIM fault monitor with a second residual generator for the speed sensor: an augmented Kalman
# filter on a coupled ARX(8) model (config/dfim_arx8.yaml); current channels as config/dfim_monitor.yaml.
# Made by dfim_fdi.monitor_design.design_speed_channel (docs/detection.md)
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
    model: dfim_arx8.yaml
    bias_intensity: [0.0005499148025790071, 0.0034857590475142553, 0.0007082045153712831]
  source: [1, 0, 0]
evaluation:
  source: fault_signal
  signal: lowpass
  tau: [0.02, 0.05, 0.05]
  adaptive:
    inputs: [0]
    smooth_tau: 0.005
    decay_tau: [0.1, 0.1, 0.1]
    gain: [1.3921781679311329e-05, 0.002088996498573733, 0.0010865024225007994]
  thresholds: [0.24136878352011945, 0.7289924825569125, 0.24466591421983166]
  hysteresis: 0.5
  latch: true
  release_after_s: 1.0
isolation:
  signature:
  - [1, 0, 0]
  - [0, 1, 0]
  - [0, 0, 1]
  mode: strong
estimate:
  lowpass_tau: [0.0, 0.2, 0.02]
provenance:
  made_by: dfim_fdi.reproduce
  observer: shipped_membership
  variant: lowpass_0.05s_activity_auto
  quick: false
  calibration_seeds: [100, 101, 102, 103, 104, 105]
  estimate_design_seeds: [400, 401, 402]
  model_sha256: 4c3c86e33fee09172ec9b79b9e63208060a43baeca5bf3f1283b8a957af311df
  exported_with: python -m dfim_fdi.monitor_design --from DIR
  speed_channel:
    made_by: dfim_fdi.monitor_design.design_speed_channel
    arx_order: 8
    tau_b: [0.1, 0.03, 0.03]
    tau_eval: 0.02
    equation_error_scale: 1.0
    safety_factor: 1.2
    calibration_seeds: [100, 101, 102, 103, 104, 105]
    design_free_seeds: [630, 631, 632, 633, 634, 635, 636, 637, 638, 639]
