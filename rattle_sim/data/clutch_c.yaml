# Clutch type C (Table 1), single-mass flywheel. Wide transition angles.
description: Clutch type C, 4 stages with zero-width stages (Table 1), single-mass flywheel
flywheel: single_mass
clutch:
  stiffness_kgfm_per_deg: [0.016, 0.05, 0.5, 1.01]
  hysteresis_kgfm: [0.09, 0.1, 2.0, 2.7]
  positive_angles_deg: [6.0, 15.0, 15.0, 36.5]     # stage 3 has zero width on this side
  negative_angles_deg: [-5.0, -5.0, -15.0, -26.5]  # stage 2 has zero width on this side
# No stopper: the coast mean torque stays inside the last stage (§4.3).
