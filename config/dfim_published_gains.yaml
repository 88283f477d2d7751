# Published PI multiobserver gains, [DFIM] eq. (36) (docs/method.md §4.5).
# K_Pi = diag(...) per local model (rows: speed, i_rd, i_rq), K_I = diag(0.134, 0.127, 0.131).
# These satisfy LMI (17) only for alpha ~ 1e-4 (docs/method.md §4), not for the paper's 0 < alpha < 0.5.
# The certificate below was computed with:
#   fdi-monitor design pi-check --model config/dfim_published_models.yaml --gains config/dfim_published_gains.yaml --write-into-gains
format: fdi_monitor/pi_gains
format_version: 1
method: published
K_P:
- - [0.121, 0.0, 0.0]
  - [0.0, 0.057, 0.0]
  - [0.0, 0.0, 0.114]
- - [0.123, 0.0, 0.0]
  - [0.0, 0.115, 0.0]
  - [0.0, 0.0, 0.118]
- - [0.12, 0.0, 0.0]
  - [0.0, 0.115, 0.0]
  - [0.0, 0.0, 0.122]
- - [0.123, 0.0, 0.0]
  - [0.0, 0.118, 0.0]
  - [0.0, 0.0, 0.12]
- - [0.12, 0.0, 0.0]
  - [0.0, 0.124, 0.0]
  - [0.0, 0.0, 0.118]
- - [0.273, 0.0, 0.0]
  - [0.0, 0.277, 0.0]
  - [0.0, 0.0, 0.274]
K_I:
- [0.134, 0.0, 0.0]
- [0.0, 0.127, 0.0]
- [0.0, 0.0, 0.131]
certificate:
  method: pi_check
  solver: CLARABEL
  status: optimal_inaccurate,optimal,optimal
  feasible: true
  vertex_max_eig: [-0.014461499787657312, -0.015836017290051976, -0.01288644831872432, -0.016095045964241238, -0.01577836473808267,
    -0.001769391412029313]
  alpha: 8.902906056754839e-05
  gamma: null
  objective: null
  tolerance: 0.0
  extra:
    per_channel: true
    spectral_radius_alpha_limit: [8.911817874629469e-05, 0.0008148550921086573, 0.0026834645320763517]
    channel_alpha: [8.902906056754839e-05, 0.0008140402370165486, 0.0026807810675442754]
    vertex_spectral_radius: [0.999, 0.999, 0.999, 0.999, 0.999, 0.9999108778498749]
    necessary_alpha_bound: 0.0009994999999999865
    slowest_vertex_eigenvalue: [0.9999108778498749, 0.9991848126426776, 0.9973129252826554]
    certified_alpha: 8.911816591578026e-05
    runtime_s: 0.960643391000076
  margin: 0.001769391412029313
provenance: {source: '[DFIM] eq. (36), docs/method.md §4.5'}
