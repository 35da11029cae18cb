# The band finding (docs/design/model.md): the paper's no-impact cells (Tables 4 and 6) with
# their P-P compared raw, mesh ringing included, fitting each mesh's own damping ratio up to
# critical.  Both go to critical damping and the unloaded pair's P-P still lies well above
# the paper's: the paper's quiet-cell P-P hold no mesh-mode ringing, whatever the damping.
# Run: rattle-sim calibrate paper_quiet_raw
name: paper_quiet_raw
description: "The paper's no-impact cells, raw P-P: the mesh damping that would match them (none does)"
cells:
  - {label: T4 B wot 1800, preset: clutch_b, condition: wot, rpm: 1800,
     pp_m_s2: {engaged: 3.93, unloaded: 0.56}, impact: no-impact}
  - {label: T4 C wot 1800, preset: clutch_c, condition: wot, rpm: 1800,
     pp_m_s2: {engaged: 3.68, unloaded: 0.52}, impact: no-impact}
  - {label: T4 A wot 3000, preset: clutch_a, condition: wot, rpm: 3000,
     pp_m_s2: {engaged: 6.80, unloaded: 1.07}, impact: no-impact}
  - {label: T4 B wot 3000, preset: clutch_b, condition: wot, rpm: 3000,
     pp_m_s2: {engaged: 5.30, unloaded: 0.83}, impact: no-impact}
  - {label: T4 C wot 3000, preset: clutch_c, condition: wot, rpm: 3000,
     pp_m_s2: {engaged: 4.96, unloaded: 0.77}, impact: no-impact}
  - {label: T6 C coast 3000, preset: clutch_c, condition: coast, rpm: 3000,
     pp_m_s2: {engaged: 4.67, unloaded: 0.73}, impact: no-impact}
  - {label: T6 DMF coast 3000, preset: dmf, condition: coast, rpm: 3000,
     pp_m_s2: {engaged: 0.48, unloaded: 0.08}, impact: no-impact}
parameters:
  damping.coupling_ratios.engaged_mesh: {initial: 0.124, bounds: [0.02, 1.0]}
  damping.coupling_ratios.unloaded_mesh: {initial: 0.0248, bounds: [0.005, 1.0]}
fit: {start_samples: 6}
