# Clutch type B (Table 1), single-mass flywheel, with preload.
description: Clutch type B, 2 stages with preload (Table 1), single-mass flywheel
flywheel: single_mass
clutch:
  stiffness_kgfm_per_deg: [0.89, 1.52]
  hysteresis_kgfm: [2.0, 2.7]
  positive_angles_deg: [0.0, 13.5]    # phi_p1 = 0: the positive side starts in stage 2
  negative_angles_deg: [-11.0, -14.0]
  preload:                            # Eq. 20
    positive_kgfm: 0.78               # T_Pr1, for delta > phi_Pr
    negative_kgfm: -0.17              # T_Pr2, for delta < phi_Pr
    angle_deg: 0.0                    # phi_Pr
coast_stopper:
  stiffness_kgfm_per_deg: 13.08
  negative_angle_deg: -13.51
