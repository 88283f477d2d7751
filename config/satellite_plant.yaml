# Satellite plant defaults (docs/method.md §5.1) and the eq. (31) actuator faults (docs/method.md §5.8).
format: satellite_fdi/plant
format_version: 1
parameters:
  J:
  - [20.0, 0.0, 0.9]
  - [0.0, 17.0, 0.0]
  - [0.9, 0.0, 15.0]
  h_w: [0.1, 0.1, 0.1]
  orbital_rate: 0.0011
  disturbance_bias: [0.001, 0.0, 0.001]
  disturbance_cos: [0.003, 0.003, 0.0]
  disturbance_sin: [0.0, 0.0015, 0.003]
  controller_gain: 0.5
  omega0: [0.01, -0.01, 0.005]
  gyro_noise_std: 0.0
  dt: 0.002
  sample_time: 0.002
  seed: 1
faults:
  x:
    type: piecewise
    segments:
    - start: 60.0
      end: 80.0
      closed: right
      profile: {type: ramp, slope: 0.01, start: 60.0, end: 80.0, offset: 0.4, hold: false, closed: right}
    - start: 80.0
      end: inf
      closed: right
      profile: {type: constant, value: 0.8}
  y:
    type: piecewise
    segments:
    - start: 30.0
      end: 50.0
      closed: left
      profile: {type: ramp, slope: 0.03, start: 30.0, end: 50.0, offset: 0.0, hold: false, closed: left}
    - start: 50.0
      end: 80.0
      closed: left
      profile: {type: ramp, slope: -0.02, start: 50.0, end: 80.0, offset: 0.6, hold: false, closed: left}
  z: {type: sinusoid, amplitude: 0.2, phase: -1.57, start: 40.0, end: inf, offset: 0.0, closed: right, angular_frequency: 0.523,
    time_origin: 0.0}
