# The paper's simulated results (Yoon & Kim 2015), the acceptance references.
# pp_* are peak-to-peak relative mesh accelerations [m/s^2]; impact is the cell's impact type;
# note says what the model shows in a cell where that needs saying.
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
    note: >-
      Single-sided, as in the paper, at the default damping ratio 0.124 and for any ratio
      from 0.0975 up: the unloaded gear rattles on its drive flank (about 13 impacts per
      firing cycle, out of contact 45 % of the time) and never reaches its coast flank,
      while the clutch rides its stopper 43 % of the time. It gets there through a
      double-sided transient of about 3 s (5 s at a ratio of 0.1), which the steady state
      waits out (its windows must show no trend). At 0.095 and below (0.05 among them) it
      stays double-sided.
  - {table: 6, preset: clutch_c, condition: coast, rpm: 3000,
     pp_engaged: 4.67, pp_unloaded: 0.73, impact: no-impact}
  - {table: 6, preset: dmf, condition: coast, rpm: 3000,
     pp_engaged: 0.48, pp_unloaded: 0.08, impact: no-impact}
  - {table: 8, preset: clutch_modified, condition: wot, rpm: 1800,
     pp_engaged: null, pp_unloaded: null, impact: no-impact}
  - {table: 8, preset: clutch_modified, condition: coast, rpm: 3000,
     pp_engaged: null, pp_unloaded: null, impact: no-impact}
