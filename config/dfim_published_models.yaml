# The six published local models of [DFIM] (Abid, Benhamed, Sbita 2015), eqs. (8)-(11),
# as transcribed with confidence levels in docs/method.md §3.6.  Row order of every vector: (speed, i_rd, i_rq).
# x_i(k+1) = A_i x_i(k) + B_i u(k) + D_i + E_i f(k),  y_i(k) = C_i x_i(k) + M f(k),  u = f_r (Hz),
# speed in rpm, currents in A, sample time 1 ms [D], M = 0.2 I and E_i = 0 (eqs. 34-35).
#
# Confidence (docs/method.md §3.6):
# - All magnitudes: HIGH (extracted cleanly; the diagonal / zero structure is explicit).
# - Signs: entries without a visible minus glyph are positive (HIGH).
#   * B_3[2] = -0.019 and B_4[2] = -0.004: MED-HIGH (minus glyph on the "=" line of the B block).
#   * The minus near 0.001 belongs to B_4 by glyph position, not to B_6 (B_6[2] = +0.001).
#   * D_3[3] = -0.856 and D_5[3] = -3.662: MED (minus glyphs one line below the "=" line).
#     Alternative reading: D_3[2] = -3.738 and D_5[2] = -2.263 (D_3[3], D_5[3] positive).
# - D_6[1] printed as a bare "0": MED (could be a truncated small number).
# - B_i, D_i and their signs do not enter the observer error dynamics (they cancel for an exact
#   model), so gains, LMI feasibility and classic-observer fault-estimation errors do not depend
#   on these choices; adaptive-validity results do (they depend on the spread between local outputs).
# - Sanity (docs/method.md §3.6): local steady states y_ss = (b u + d)/(1 - a) differ by hundreds at a common u
#   (speed: M1 1.39u+2.7 ... M6 34u+0), so each model is valid only near its own (unpublished) cluster.
#   The published speed gains are positive, whereas u = f_r gives a negative gain on the simulator
#   (-60/N_p rpm/Hz): the paper's input was probably f_s - f_r (docs/method.md §3; cannot be confirmed).
# - The cluster centres are not published, so no validity definition is given (validity: null):
#   the caller supplies V (synthetic validities in docs/method.md §4).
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
# model 1
- A: [[0.982, 0.0, 0.0], [0.0, 0.970, 0.0], [0.0, 0.0, 0.941]]
  B: [[0.025], [0.011], [0.070]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  D: [0.048, 0.911, 1.678]
  E: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
# model 2
- A: [[0.990, 0.0, 0.0], [0.0, 0.946, 0.0], [0.0, 0.0, 0.960]]
  B: [[0.081], [0.029], [0.095]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  D: [1.085, 4.690, 2.331]
  E: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
# model 3: B_3[2] sign MED-HIGH; D_3[3] sign MED (alternative D_3[2] = -3.738)
- A: [[0.977, 0.0, 0.0], [0.0, 0.945, 0.0], [0.0, 0.0, 0.982]]
  B: [[0.057], [-0.019], [0.135]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  D: [0.751, 3.738, -0.856]
  E: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
# model 4: B_4[2] sign MED-HIGH
- A: [[0.989, 0.0, 0.0], [0.0, 0.957, 0.0], [0.0, 0.0, 0.968]]
  B: [[0.012], [-0.004], [0.056]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  D: [0.550, 5.323, 3.188]
  E: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
# model 5: D_5[3] sign MED (alternative D_5[2] = -2.263)
- A: [[0.976, 0.0, 0.0], [0.0, 0.986, 0.0], [0.0, 0.0, 0.959]]
  B: [[0.057], [0.016], [0.079]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  D: [4.319, 2.263, -3.662]
  E: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
# model 6: D_6[1] printed as a bare "0" (MED); a = 0.999 on speed sets the LMI bound alpha < 9.995e-4 (docs/method.md §4.2)
- A: [[0.999, 0.0, 0.0], [0.0, 0.990, 0.0], [0.0, 0.0, 0.966]]
  B: [[0.034], [0.001], [0.067]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  D: [0.0, 0.025, 0.064]
  E: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
validity: null
provenance:
  source: "[DFIM] eqs. (8)-(11), transcription of docs/method.md §3.6"
  units_note: "speed rpm, currents A, u = f_r Hz (published input probably f_s - f_r, docs/method.md §3)"
  sample_time_note: "1 ms is a default [D] (poles 0.94-0.999 give 20-1000 sample time constants)"
  confidence:
    magnitudes: high
    signs_B3_B4: med-high
    signs_D3_D5: med
    D6_speed_zero: med
