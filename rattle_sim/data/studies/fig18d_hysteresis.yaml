# Fig. 18(d) and guideline 4 ("keep the hysteresis relatively high"): the hysteresis of the
# stage the clutch works in (clutch A's stage 4, 2.7 kgf m; see fig18a_stiffness for why
# stage 4 plays the paper's "second stage").
name: fig18d_hysteresis
description: "Fig. 18(d): clutch A, hysteresis of the working stage (stage 4) at WOT 1800 and coast 3000"
base: clutch_a
points:
  - {condition: wot, rpm: 1800}
  - {condition: coast, rpm: 3000}
axes:
  clutch.hysteresis_kgfm[3]: [0.5, 1.0, 1.5, 2.0, 2.7, 4.0, 6.0]
