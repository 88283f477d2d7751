# Decoupled multi-model (local models with their own states, Orjuela et al.) of the DFIM
# V/Hz drive, identified from simulated data (docs/method.md §3, §3.5; dfim_fdi.identify). Reproduce with:
#   fdi-monitor identify dfim --out config/dfim_multimodel_decoupled.yaml --report docs/dfim_identification/report_decoupled.json --duration 120 --seed 0 --validation-seed 1 --radius 0.15 --order-method rdi --m-max 4 --kappa 10 --rdi-form raw --order-policy per_cluster --coupling none --weighting membership --weight-radius 1 --lam 1 --rho-max 0.999
# Validation NRMSE (held-out seed 1): one-step speed 0.01374, i_rd 0.1298, i_rq 0.02452; free run speed 0.1572, i_rd 1.006, i_rq 0.08813
# Local structures, per model for (speed, i_rd, i_rq): order+coupled outputs (outputs 0 speed, 1 i_rd, 2 i_rq; 1+12 = first order with lags of outputs 1 and 2):
#   1,1,1; 1,1,1; 1,1,1; 1,1,1; 1,1,1; 1,1,1
# Output units: rpm, A, A; input f_r in Hz; sample time 1 ms; M = 0.2 I.
format: fdi_monitor/decoupled_multimodel
format_version: 1
sample_time: 0.001
input_names: [f_r]
output_names: [speed, i_rd, i_rq]
output_units: [rpm, A, A]
M:
- [0.2, 0.0, 0.0]
- [0.0, 0.2, 0.0]
- [0.0, 0.0, 0.2]
models:
- A:
  - [0.9585911217654207, 0.0, 0.0]
  - [0.0, 0.9570735637939516, 0.0]
  - [0.0, 0.0, 0.7714437234666914]
  B:
  - [-1.1688713114478566]
  - [0.030811545171496913]
  - [0.015073457204298858]
  C:
  - [1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  D: [58.62269741335408, -1.5036955208275784, -3.7995692943244004]
  E:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
- A:
  - [0.9610912236855125, 0.0, 0.0]
  - [0.0, 0.9598485599761526, 0.0]
  - [0.0, 0.0, 0.7844678784292266]
  B:
  - [-1.0878533118131786]
  - [0.03825084700004322]
  - [0.01870022072203292]
  C:
  - [1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  D: [54.705770488707536, -1.7760370428267647, -3.7845192037108295]
  E:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
- A:
  - [0.949291902342666, 0.0, 0.0]
  - [0.0, 0.9595041576226443, 0.0]
  - [0.0, 0.0, 0.778147815895759]
  B:
  - [-1.4124737415781892]
  - [0.028529160177933683]
  - [0.005732316262472275]
  C:
  - [1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  D: [70.7283125310464, -1.4440240356763616, -3.2549305667592408]
  E:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
- A:
  - [0.9525736773904968, 0.0, 0.0]
  - [0.0, 0.947956918458246, 0.0]
  - [0.0, 0.0, 0.7939747810392283]
  B:
  - [-1.326560877523477]
  - [0.032529065198534574]
  - [0.020296210948418388]
  C:
  - [1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  D: [66.8680598645238, -1.4417978577591222, -3.708644605156259]
  E:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
- A:
  - [0.9609534297080371, 0.0, 0.0]
  - [0.0, 0.9612059171310111, 0.0]
  - [0.0, 0.0, 0.7739035189196733]
  B:
  - [-1.1091135912236192]
  - [0.03322670757499659]
  - [0.01932282052977959]
  C:
  - [1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  D: [55.652968566358204, -1.5783033044801962, -3.9585154161648246]
  E:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
- A:
  - [0.9660290304051015, 0.0, 0.0]
  - [0.0, 0.9596577133215586, 0.0]
  - [0.0, 0.0, 0.8021818386567943]
  B:
  - [-0.9569384395425965]
  - [0.03434527616694156]
  - [0.014662470182003451]
  C:
  - [1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  D: [48.13624213489914, -1.5536979647937383, -3.3508326487683084]
  E:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
validity:
  kind: gaussian_membership
  radius: 0.15
  signals: [u0, y0, y1, y2]
  centres:
  - [0.5980640140157721, 0.3775064014298056, 0.5180320783099543, 0.3806766082136884]
  - [0.4540594926507483, 0.5737670307703275, 0.5202594543334883, 0.37535490967356117]
  - [0.7188882081300928, 0.2147609891399127, 0.5154854828104146, 0.3811469778224016]
  - [0.3046381737031411, 0.7765690494853464, 0.5243943787994014, 0.36982115113576214]
  - [0.5242550451643287, 0.47394637067959106, 0.5172078449414029, 0.37719428872627486]
  - [0.3791216979498155, 0.6747802476468462, 0.5202544891296289, 0.3707963826099696]
  z_min: [39.91604657119811, -46.523299809867666, -39.1220614666644, -24.4732156448734]
  z_max: [53.252451021204166, 245.89630991915809, 35.195208093893726, 4.617007598582147]
provenance:
  data:
    identification:
      simulator: dfim_fdi.plant.DfimSimulator
      seed: 0
      params: {R_s: 0.05, R_r: 0.38, L_s: 0.05, L_r: 0.05, M_sr: 0.0473, J_t: 0.05, f_t: 0.003, N_p: 2, f_s: 50.0, V_sd: 311.0,
        V_sq: 0.0, K_vf: 6.22, V_0: 5.0, V_rmax: 350.0, K_p: 0.5, K_i: 40.0, K_ad: -0.2, f_r_max: 60.0, sample_time: 0.001,
        step: 0.0001}
      scenario:
        name: identification
        speed_ref: {kind: aprbs, low: 0.0, high: 200.0, hold_min: 0.1, hold_max: 0.5}
        load: {kind: prbs9, offset: 0.0, amplitude: 2.0, clock: 0.2}
        noise_std: [0.5, 0.05, 0.1]
      faults: {}
      block_size: 1000
      warm_start: true
      initial_state:
        x: [0.001134331373538447, -0.9899399278297982, 0.001065835781458066, -1.006862704943663, 10.443000562091623, -0.016177798977918552]
        integrator: 2.1649789645827867e-05
      duration: 120.0
    validation:
      simulator: dfim_fdi.plant.DfimSimulator
      seed: 1
      params: {R_s: 0.05, R_r: 0.38, L_s: 0.05, L_r: 0.05, M_sr: 0.0473, J_t: 0.05, f_t: 0.003, N_p: 2, f_s: 50.0, V_sd: 311.0,
        V_sq: 0.0, K_vf: 6.22, V_0: 5.0, V_rmax: 350.0, K_p: 0.5, K_i: 40.0, K_ad: -0.2, f_r_max: 60.0, sample_time: 0.001,
        step: 0.0001}
      scenario:
        name: validation
        speed_ref: {kind: aprbs, low: 0.0, high: 200.0, hold_min: 0.1, hold_max: 0.5}
        load: {kind: prbs9, offset: 0.0, amplitude: 2.0, clock: 0.2}
        noise_std: [0.5, 0.05, 0.1]
      faults: {}
      block_size: 1000
      warm_start: true
      initial_state:
        x: [0.0011376790556915086, -0.989940164509789, 0.0010776341168252743, -1.006746129122653, 9.42971506186004, -0.016021233219936606]
        integrator: -4.154739067763203e-06
      duration: 120.0
  config: {duration: 120.0, seed: 0, validation_seed: 1, scenario: identification, validation_scenario: validation, noise_std: null,
    eval_skip: 1000, global_orders: multimodel_max}
  identification:
    method: fdi_monitor.identification.identify_multimodel (docs/method.md §3, §3.5)
    options: {radius: 0.15, target_clusters: null, squash: 1.5, accept: 0.5, reject: 0.15, max_points: 5000, order_method: rdi,
      fixed_order: null, m_max: 4, kappa: 10.0, rdi_form: raw, order_policy: per_cluster, coupling: none, coupling_margin: 10.0,
      weighting: membership, weight_radius: 1.0, lam: 1.0, P0: 10000.0, w_min: 0.001, rho_max: 0.999, skip: 1000, fault_gain: 0.2}
    radius_used: 0.15
    n_samples: 120000
    clusters_found: 6
    structures:
    - - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
    - - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
    - - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
    - - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
    - - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
    - - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
      - order: 1
        coupled: []
        affine: true
    order_tests:
    - - order: 1
        method: rdi
        rdi: [1.0, 1029.1023674346036, 1597.603314456832, 5724.998290970081, 5804.060448449413]
        aic: [null, 19910.001946930213, 5524.942359391942, -5484.288537134358, -11560.072926282372]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 385.5841398354888, 5673.980934530666, 7092.558941893879, 296126.01955330506]
        aic: [null, -48771.93480189994, -98944.68640998911, -106358.77498302358, -108233.46590853312]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 383.5062162754632, 8394.116890710931, 1134.8386205042925, 160.77839233202087]
        aic: [null, -73952.8528100386, -77730.50738069639, -83824.36126444311, -86911.0729700813]
        reason: ''
    - - order: 1
        method: rdi
        rdi: [1.0, 491.9978667410001, 5374.000410927021, 216.08267552613003, 6766.3462217582855]
        aic: [null, 19825.516250793706, 4983.551264276162, -3654.547405806492, -8402.10339473895]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 602.1429617818583, 3097.4473200945968, 16014.431997913252, 283.81134224410476]
        aic: [null, -37782.11199829359, -77087.21250858449, -81973.7794516747, -83086.45659514105]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 29.768638101833965, 5924.715665974339, 164.6717436466713, 313.64880661897945]
        aic: [null, -54359.08252410974, -58085.38038418565, -63022.05254797609, -65120.410666348245]
        reason: ''
    - - order: 1
        method: rdi
        rdi: [1.0, 80450.3611046199, 210111.0097816609, 340301.7590142027, 21643.23848092163]
        aic: [null, -5387.2233938929085, -6266.2600386360655, -9844.243763182245, -13645.020876318831]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 21776.58354937122, 28023.233356154262, 119794.68929529688, 428030.8175947931]
        aic: [null, -70504.52247459063, -104440.99089544892, -115044.83476208948, -117145.50949218763]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 5022.497424188793, 15778.815588293332, 184473.4327834418, 577392.6935531376]
        aic: [null, -87269.6569044401, -89259.58403757379, -93566.78278143468, -96568.78500756931]
        reason: ''
    - - order: 1
        method: rdi
        rdi: [1.0, 103729.27335890618, 474566.0697904146, 226559.28692657084, 382946.10116910766]
        aic: [null, -7083.161441653162, -8267.045869904827, -9798.196819712419, -12182.86027689364]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 36723.34975308578, 87975.67137264989, 330397.1802312522, 1060437.2379613023]
        aic: [null, -68958.32318866573, -92046.79101025328, -101562.05355133992, -104653.30478173621]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 12824.449327713348, 83273.6728984761, 37552.58817808041, 41276.043030185836]
        aic: [null, -78798.39966511008, -81115.17179872924, -83112.23330692743, -85009.40282839452]
        reason: ''
    - - order: 1
        method: rdi
        rdi: [1.0, 759.6252488035784, 196615.515364004, 159.71576702901217, 32.355286900003584]
        aic: [null, 20194.203455172883, 4358.9382688216265, -3560.1936220423004, -8044.410131335278]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 323.69291725771603, 9416.409943890718, 5376.383526652915, 1263.3654086605811]
        aic: [null, -31836.49631782866, -68235.27885551358, -72755.23820993716, -73788.36305539854]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 90.57185657416868, 3878.4781114873113, 617.1815751946058, 327.34343379427236]
        aic: [null, -47176.318957808464, -51411.56114181281, -56365.14528705669, -58561.11725429463]
        reason: ''
    - - order: 1
        method: rdi
        rdi: [1.0, 276.38459210272606, 477.9056922473734, 1478.4082838939944, 2715.1268409799923]
        aic: [null, 11882.136687983226, 3023.7995338145233, -3152.129500451086, -6747.794016616381]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 150.37340695416097, 2186.307599259894, 8564.98248330077, 4025.582369241405]
        aic: [null, -31288.805803937496, -57714.01122335047, -61987.01010805701, -63060.00242919717]
        reason: ''
      - order: 1
        method: rdi
        rdi: [1.0, 238.6451264646105, 10513.964535169393, 12.120147258705675, 204.92717480077127]
        aic: [null, -43058.807281927235, -44938.195738540664, -48280.819793728515, -49684.27777692227]
        reason: ''
    rejected: []
  command: fdi-monitor identify dfim --out config/dfim_multimodel_decoupled.yaml --report docs/dfim_identification/report_decoupled.json
    --duration 120 --seed 0 --validation-seed 1 --radius 0.15 --order-method rdi --m-max 4 --kappa 10 --rdi-form raw --order-policy
    per_cluster --coupling none --weighting membership --weight-radius 1 --lam 1 --rho-max 0.999
