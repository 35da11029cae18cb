# The mostly quiet map of `rattle-sim bench --study` (its time with and without shooting):
# the clutches with a quiet orbit over most of the speed range, both conditions, every
# 50 rpm from 1800 to 3000 rpm, each cell run to its steady state.
name: bench_map
description: "Benchmark: clutch C, the modified clutch and the DMF, WOT and coast, 1800-3000 rpm every 50 rpm, to steady state (rattle-sim bench --study)"
base: [clutch_c, clutch_modified, dmf]
conditions: [wot, coast]
rpm: {from: 1800, to: 3000, step: 50}
