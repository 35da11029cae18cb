# Which loose gear rattles where: the illustrative five-speed gearbox (not from the paper;
# see data/five_speed.yaml) in each of its gears, over the paper's speed range, WOT and
# coast.  In each cell the engaged pair drives the output shaft and the other four are
# loose; the records hold P-P and impact type per pair (pairs.<name>).
name: five_speed_gears
description: "Five-speed gearbox (illustrative): each gear engaged, 1800-3000 rpm, WOT and coast, impact per loose gear"
base: five_speed
conditions: [wot, coast]
rpm: {from: 1800, to: 3000, step: 300}
axes:
  gearbox.gear: [first, second, third, fourth, fifth]
