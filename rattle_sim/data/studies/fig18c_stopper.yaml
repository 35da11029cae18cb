# Fig. 18(c) and guideline 3 ("do not engage the stopper at high clutch torque"): clutch A's
# coast stopper (4 x 3.27 kgf m/deg) moved from where it is (-8.51 deg) outward until the
# clutch no longer reaches it (a stopper taken out altogether, coast_stopper: null, gives
# the -14 deg result).  WOT never reaches the stopper: its cells are the control.
name: fig18c_stopper
description: "Fig. 18(c): clutch A, where the coast stopper begins, at WOT 1800 and coast 3000"
base: clutch_a
points:
  - {condition: wot, rpm: 1800}
  - {condition: coast, rpm: 3000}
axes:
  coast_stopper.negative_angle_deg: [-8.51, -9.0, -9.5, -10.0, -11.0, -12.0, -14.0]
