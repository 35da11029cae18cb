# Fig. 18(b) and guideline 2 ("avoid transition regimes where the preload acts"): clutch B,
# whose preload (+0.78 / -0.17 kgf m) acts from 0 deg, where its drive side starts directly
# in stage 2.  Here the drive side gets a first stage (0.89 kgf m/deg, as on the coast side)
# ending at the first angle, and stage 2 ends at the second: from 16 to 19 deg that
# transition lies inside the WOT operating range (about 17-19 deg).  Moving the preload
# angle itself would shift the whole characteristic (Eq. 21) and change nothing relative to
# it.
name: fig18b_preload
description: "Fig. 18(b): clutch B with preload, a drive-side transition moved into the WOT range; WOT 1800 and coast 3000"
base: clutch_b
points:
  - {condition: wot, rpm: 1800}
  - {condition: coast, rpm: 3000}
axes:
  clutch.positive_angles_deg: [[0.0, 13.5], [10.0, 13.5], [14.0, 25.0], [16.0, 25.0],
                               [17.0, 25.0], [18.0, 25.0], [19.0, 25.0], [20.0, 25.0]]
