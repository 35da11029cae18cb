# An illustrative five-speed gearbox: NOT FROM THE PAPER.  The paper's driveline with clutch
# type A (Table 1), in 3rd gear, and four loose gears (1st, 2nd, 4th, 5th) each meshing with
# its driving gear on the input shaft.  3rd and 5th are the paper's pairs (§2, Table 3);
# 1st, 2nd and 4th are scaled from the paper's 5th gear:
#   - ratio (driven over driving radius): 3.45, 1.94, 0.97, a typical passenger-car box; the
#     radii divide the paper's centre distance, 81.5 mm (35.5 + 46.0 = 45.9 + 35.6);
#   - loose-gear inertia: the 5th's 5.23e-4 kg m^2 times (R / 35.6 mm)^4, R the loose gear's
#     pitch radius (a disc of the 5th's face width and density: I ~ R^4);
#   - drag: the 5th's Table 3 drag (1.38 N m at 1800 rpm, 2.8 at 3000) times (R / 35.6 mm)^2;
#   - backlash, mesh stiffness and the loose pairs' damping scale: the paper's (gear_mesh,
#     damping.unloaded_mesh_scale).
# 3rd carries an inertia and a drag too, so that a study can engage another gear
# (gear: first ... fifth); its values follow the same scaling.
description: 'Illustrative five-speed gearbox in 3rd (not from the paper): clutch A, loose 1st, 2nd, 4th, 5th'
flywheel: single_mass
clutch:
  stiffness_kgfm_per_deg: [0.018, 0.11, 1.06, 3.27]
  hysteresis_kgfm: [0.1, 0.2, 2.0, 2.7]
  positive_angles_deg: [3.0, 9.0, 17.0, 22.5]
  negative_angles_deg: [-2.0, -3.0, -5.0, -8.5]
coast_stopper:
  stiffness_kgfm_per_deg: 13.08
  negative_angle_deg: -8.51
gearbox:
  gear: third
  centre_distance_mm: 81.5
  pairs:
    - {name: first, ratio: 3.45, inertia_kg_m2: 5.19e-3, drag_nm: {1800: 4.35, 3000: 8.82}}
    - {name: second, ratio: 1.94, inertia_kg_m2: 2.72e-3, drag_nm: {1800: 3.15, 3000: 6.39}}
    - {name: third, driving_radius_mm: 35.5, driven_radius_mm: 46.0, inertia_kg_m2: 1.46e-3,
       drag_nm: {1800: 2.30, 3000: 4.67}}
    - {name: fourth, ratio: 0.97, inertia_kg_m2: 8.44e-4, drag_nm: {1800: 1.75, 3000: 3.56}}
    - {name: fifth, driving_radius_mm: 45.9, driven_radius_mm: 35.6, inertia_kg_m2: 5.23e-4,
       drag_nm: {1800: 1.38, 3000: 2.8}}
