# Common driveline data of Yoon & Kim (2015), §2 and Tables 2-3, in the paper's units.
# Every preset starts from this file; a preset overrides only what differs.
# See docs/design/model.md for the errata resolved here.

inertias_kg_m2:
  flywheel: 0.138          # I_f
  hub: 5.76e-3             # I_h, clutch hub
  input_shaft: 4.53e-3     # I_ie
  unloaded_gear: 5.23e-4   # I_ou; the paper prints 7.80e-3 here (labels swapped, MODEL_NOTES §2)
  output_shaft: 7.80e-3    # I_OG; the paper prints 5.23e-4 here
  vehicle: 3.27            # I_VE2

# The two inertias whose printed labels are swapped; inertia_reading: as_printed swaps them back.
as_printed_swap: [unloaded_gear, output_shaft]

dual_mass_flywheel:
  primary_fraction: 0.7    # I_fa = 0.7 I_f, I_fb = 0.3 I_f (MODEL_NOTES §10)

input_shaft_stiffness_n_m_per_rad: 1.0e4   # k_i
drive_shaft_stiffness_n_m_per_rad: 663.0   # k_VE2

gear_mesh:
  stiffness_n_per_m: 2.7e8   # k_g
  backlash_mm: 0.1           # b
  smoothing_per_m: 1.0e10    # sigma_g (MODEL_NOTES §8)

gear_radii_mm:
  engaged_input: 35.5    # R_ie (3rd gear)
  engaged_output: 46.0   # R_oe
  unloaded_input: 45.9   # R_iu (5th gear)
  unloaded_output: 35.6  # R_ou

clutch_smoothing: 1.0e3  # sigma_c, per rad and per rad/s (MODEL_NOTES §8)

damping:
  # zeta per coupling (MODEL_NOTES §7; the paper gives none): rattle-sim calibrate paper
  # fits 0.124 +- 0.008 to Tables 4, 6 and 8 (engine dopri5), every impact type matching
  # from 0.0975 to 0.15 (see docs/design/model.md).
  ratio: 0.124
  unloaded_mesh_scale: 0.2  # the unloaded mesh uses 0.2 zeta
  # coupling_ratios: {clutch_damper: 0.1}  # a coupling's own zeta_j, instead of the above

engine:
  cylinders: 4
  strokes: 4
  # Table 2: mean [N m], harmonic amplitudes [N m] and phases [rad] of Eq. 29.
  wot:
    1800: {mean: 168.9, amplitudes: [251.5, 106.9, 29.8, 24.2, 18.0],
           phases: [-1.93, -2.58, 2.16, 0.72, -0.09]}
    3000: {mean: 192.32, amplitudes: [589.6, 143.3, 53.3, 24.2, 14.1],
           phases: [-1.71, -2.37, 3.14, 2.18, 1.40]}
  # Table 2 (700 rpm) plus the sixth harmonic of Table 5: the profile after a tip-out.
  idle: {mean: 22.0, amplitudes: [41.5, 14.4, 4.3, 2.7, 1.8, 1.0],
         phases: [-1.90, -2.69, 2.25, 0.64, -0.38, -1.37]}
  # Table 5's "before" column: Table 2 plus a sixth harmonic (none is given at 1800 rpm).
  coast_reference:
    1800: {mean: 168.9, amplitudes: [251.5, 106.9, 29.8, 24.2, 18.0],
           phases: [-1.93, -2.58, 2.16, 0.72, -0.09]}
    3000: {mean: 192.32, amplitudes: [589.6, 143.3, 53.3, 24.2, 14.1, 8.1],
           phases: [-1.71, -2.37, 3.14, 2.18, 1.40, 0.72]}

# Table 3 [N m]. The second row is the output-shaft drag T_Do (printed as a second T_Di).
drag_torques:
  1800: {input_shaft: 13.3, output_shaft: 10.3, unloaded_gear: 1.38, vehicle: 189.0}
  3000: {input_shaft: 26.9, output_shaft: 20.7, unloaded_gear: 2.8, vehicle: 189.0}

# The output side turns opposite to the engine (delta_3 = R_ie th_i + R_oe th_o), so the
# drags act as -T_Di on the input shaft and + on the others (MODEL_NOTES §5).
drag_signs: {input_shaft: -1, output_shaft: 1, unloaded_gear: 1, vehicle: 1}
