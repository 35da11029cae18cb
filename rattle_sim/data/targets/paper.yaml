# The paper's Tables 4, 6 and 8 (Yoon & Kim 2015; the numbers of data/paper_tables.yaml) as
# calibration targets: the default damping ratio of data/driveline.yaml is fitted to them.
# - Every cell's impact type must match (Table 8 gives only the types, §5).
# - Rattling cells: the raw P-P.  The paper's P-P of a cell without impacts holds no
#   mesh-mode ringing (1.9 and 4.5 kHz), so the no-impact cells compare the model's P-P
#   below 1 kHz (MODEL_NOTES §7).
# Run: rattle-sim calibrate paper
name: paper
description: "The paper's Tables 4, 6 and 8: zeta from every impact type, rattling P-P raw, quiet P-P below 1 kHz"
cells:
  - {label: T4 A wot 1800, preset: clutch_a, condition: wot, rpm: 1800,
     pp_m_s2: {engaged: 769.5, unloaded: 4845.0}, impact: double-sided}
  - {label: T4 B wot 1800, preset: clutch_b, condition: wot, rpm: 1800,
     pp_m_s2: {engaged: 3.93, unloaded: 0.56}, impact: no-impact, band_hz: 1000}
  - {label: T4 C wot 1800, preset: clutch_c, condition: wot, rpm: 1800,
     pp_m_s2: {engaged: 3.68, unloaded: 0.52}, impact: no-impact, band_hz: 1000}
  - {label: T4 A wot 3000, preset: clutch_a, condition: wot, rpm: 3000,
     pp_m_s2: {engaged: 6.80, unloaded: 1.07}, impact: no-impact, band_hz: 1000}
  - {label: T4 B wot 3000, preset: clutch_b, condition: wot, rpm: 3000,
     pp_m_s2: {engaged: 5.30, unloaded: 0.83}, impact: no-impact, band_hz: 1000}
  - {label: T4 C wot 3000, preset: clutch_c, condition: wot, rpm: 3000,
     pp_m_s2: {engaged: 4.96, unloaded: 0.77}, impact: no-impact, band_hz: 1000}
  - {label: T6 A coast 3000, preset: clutch_a, condition: coast, rpm: 3000,
     pp_m_s2: {engaged: 1052.2, unloaded: 5687.1}, impact: double-sided}
  - {label: T6 B coast 3000, preset: clutch_b, condition: coast, rpm: 3000,
     pp_m_s2: {engaged: 808.5, unloaded: 3961.1}, impact: single-sided}
  - {label: T6 C coast 3000, preset: clutch_c, condition: coast, rpm: 3000,
     pp_m_s2: {engaged: 4.67, unloaded: 0.73}, impact: no-impact, band_hz: 1000}
  - {label: T6 DMF coast 3000, preset: dmf, condition: coast, rpm: 3000,
     pp_m_s2: {engaged: 0.48, unloaded: 0.08}, impact: no-impact, band_hz: 1000}
  - {label: T8 mod wot 1800, preset: clutch_modified, condition: wot, rpm: 1800,
     impact: no-impact}
  - {label: T8 mod coast 3000, preset: clutch_modified, condition: coast, rpm: 3000,
     impact: no-impact}
parameters:
  damping.ratio: {initial: 0.1, bounds: [0.03, 0.3]}
fit: {start_samples: 8}
