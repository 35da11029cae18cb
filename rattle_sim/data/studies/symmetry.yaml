# Guideline 5 ("make the characteristic symmetric"): clutch A as built against clutch A
# made symmetric: its drive-side stage ends mirrored onto the coast side, and no stopper
# (as the symmetric modified clutch of Table 7 has none: its stages span the range).
name: symmetry
description: "Guideline 5: clutch A against clutch A with a symmetric characteristic, WOT 1800 and coast 3000"
base: clutch_a
points:
  - {condition: wot, rpm: 1800}
  - {condition: coast, rpm: 3000}
cells:
  - {}
  - clutch.negative_angles_deg: [-3.0, -9.0, -17.0, -22.5]
    coast_stopper: null
