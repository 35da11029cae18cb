# Dual-mass flywheel (Table 1, MODEL_NOTES §10): 7 DOF.
description: Dual-mass flywheel with a linear clutch, 7 DOF (Table 1)
flywheel: dual_mass
dmf_spring:
  stiffness_kgfm_per_deg: [1.0]
  hysteresis_kgfm: [2.0]
  positive_angles_deg: [27.0]
  negative_angles_deg: [-27.0]
clutch_stiffness_n_m_per_rad: 1.0e4   # k_fc, between the secondary mass and the hub
