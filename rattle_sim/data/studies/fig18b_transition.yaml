# Fig. 18(b) and guideline 2 ("avoid transition regimes"): clutch A's transition from
# stage 3 to stage 4 (17 deg on the drive side) moved through the WOT operating range
# (the clutch twists over about 17-22 deg at WOT 1800 rpm).
name: fig18b_transition
description: "Fig. 18(b): clutch A, the stage 3/4 transition angle at WOT 1800 and coast 3000"
base: clutch_a
points:
  - {condition: wot, rpm: 1800}
  - {condition: coast, rpm: 3000}
axes:
  clutch.positive_angles_deg[2]: [11.0, 13.0, 15.0, 17.0, 19.0, 21.0]
