# Table 7: the modified, symmetric clutch proposed in Section 5 against clutch A, from 1800
# to 3000 rpm in both conditions (Table 8 reports WOT 1800 and coast 3000).
name: modified_vs_a
description: "Table 7: the modified clutch against clutch A, 1800-3000 rpm, WOT and coast"
base: [clutch_a, clutch_modified]
conditions: [wot, coast]
rpm: {from: 1800, to: 3000, step: 300}
