# The modified, symmetric clutch damper of Table 7 (from clutch type A).
description: Modified symmetric 3-stage clutch (Table 7), single-mass flywheel
flywheel: single_mass
clutch:
  stiffness_kgfm_per_deg: [0.018, 0.11, 1.06]
  hysteresis_kgfm: [0.1, 0.2, 2.0]
  positive_angles_deg: [3.0, 9.0, 27.0]
  negative_angles_deg: [-3.0, -9.0, -27.0]
