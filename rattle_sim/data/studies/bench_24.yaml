# The fixed 24-cell study of `rattle-sim bench --study` (cells per minute with 1 and 2
# workers): two clutches, both conditions, six speeds, 1 s simulated per cell.
name: bench_24
description: "Benchmark: clutch A and C, WOT and coast, 6 speeds, 1 s per cell (rattle-sim bench --study)"
base: [clutch_a, clutch_c]
conditions: [wot, coast]
rpm: {from: 1800, to: 3000, step: 240}
options: {duration_s: 1.0}
