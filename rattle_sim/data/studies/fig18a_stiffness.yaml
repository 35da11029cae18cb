# Fig. 18(a) and guideline 1 ("use compliant springs"): the stiffness of the stage the
# clutch works in.  The paper sketches a two-stage damper whose second stage carries the
# load; clutch A carries it in its fourth stage (17-22.5 deg in WOT, -5 to -8.5 deg and the
# stopper in coast), so this study varies that stage around its 3.27 kgf m/deg.
name: fig18a_stiffness
description: "Fig. 18(a): clutch A, stiffness of the working stage (stage 4) at WOT 1800 and coast 3000"
base: clutch_a
points:
  - {condition: wot, rpm: 1800}
  - {condition: coast, rpm: 3000}
axes:
  clutch.stiffness_kgfm_per_deg[3]: [1.0, 1.5, 2.0, 2.5, 3.27, 4.5, 6.0]
