# Clutch type A (Table 1), single-mass flywheel.
description: Clutch type A, 4 stages (Table 1), single-mass flywheel
flywheel: single_mass
clutch:
  stiffness_kgfm_per_deg: [0.018, 0.11, 1.06, 3.27]
  hysteresis_kgfm: [0.1, 0.2, 2.0, 2.7]
  positive_angles_deg: [3.0, 9.0, 17.0, 22.5]   # where each stage ends
  negative_angles_deg: [-2.0, -3.0, -5.0, -8.5]
# Coast (§4.3): a stopper stage of 4 x 3.27 kgf m/deg, no extra hysteresis.
coast_stopper:
  stiffness_kgfm_per_deg: 13.08
  negative_angle_deg: -8.51
