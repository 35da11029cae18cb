# A rattle map of every shipped preset over the paper's speed range.  Between the paper's
# speeds (1800 and 3000 rpm) the torque tables and the drags are interpolated, as the node
# does.
name: rattle_map
description: "Rattle map: every preset, 1800-3000 rpm in steps of 100, WOT and coast"
base: [clutch_a, clutch_b, clutch_c, clutch_modified, dmf]
conditions: [wot, coast]
rpm: {from: 1800, to: 3000, step: 100}
