# The paper's simulated results (Yoon & Kim 2015), the acceptance references.
# pp_* are peak-to-peak relative mesh accelerations [m/s^2]; impact is the cell's impact type.
# Table 8's numbers are not legible in the source text; its impact types are stated in §5.
cells:
  - {table: 4, preset: clutch_a, condition: wot, rpm: 1800,
     pp_engaged: 769.5, pp_unloaded: 4845.0, impact: double-sided}
  - {table: 4, preset: clutch_b, condition: wot, rpm: 1800,
     pp_engaged: 3.93, pp_unloaded: 0.56, impact: no-impact}
  - {table: 4, preset: clutch_c, condition: wot, rpm: 1800,
     pp_engaged: 3.68, pp_unloaded: 0.52, impact: no-impact}
  - {table: 4, preset: clutch_a, condition: wot, rpm: 3000,
     pp_engaged: 6.80, pp_unloaded: 1.07, impact: no-impact}
  - {table: 4, preset: clutch_b, condition: wot, rpm: 3000,
     pp_engaged: 5.30, pp_unloaded: 0.83, impact: no-impact}
  - {table: 4, preset: clutch_c, condition: wot, rpm: 3000,
     pp_engaged: 4.96, pp_unloaded: 0.77, impact: no-impact}
  - {table: 6, preset: clutch_a, condition: coast, rpm: 3000,
     pp_engaged: 1052.2, pp_unloaded: 5687.1, impact: double-sided}
  - table: 6
    preset: clutch_b
    condition: coast
    rpm: 3000
    pp_engaged: 808.5
    pp_unloaded: 3961.1
    impact: single-sided
    known_discrepancy: >-
      The model gives double-sided impacts: the unloaded gear touches its coast flank for
      about 0.5 % of the time (0.3-0.6 % for damping ratios 0.03-0.12), in brief contacts
      that a time plot like Fig. 15(d) hardly shows. The drive-flank rattle, the P-P level
      below clutch A and the stopper contact all agree with the paper.
  - {table: 6, preset: clutch_c, condition: coast, rpm: 3000,
     pp_engaged: 4.67, pp_unloaded: 0.73, impact: no-impact}
  - {table: 6, preset: dmf, condition: coast, rpm: 3000,
     pp_engaged: 0.48, pp_unloaded: 0.08, impact: no-impact}
  - {table: 8, preset: clutch_modified, condition: wot, rpm: 1800,
     pp_engaged: null, pp_unloaded: null, impact: no-impact}
  - {table: 8, preset: clutch_modified, condition: coast, rpm: 3000,
     pp_engaged: null, pp_unloaded: null, impact: no-impact}
