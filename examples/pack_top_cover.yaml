# The section 5 experiment: removing the top cover of a battery module held by 8 hexagon
# bolts (paper, Figs. 12-13, Table 8), in DAG mode: each bolt is loosened, then collected;
# the count is checked once all are collected; then the cover is lifted and the parts
# separated.
#
# Calibration (ours), one step = 2.5 s:
# - loosening a bolt: the human 6 steps (15 s, Table 8's 15 s x 8 = 120 s), the servo
#   tightening machine 4 steps (10 s; the paper measured 9.5 s, 76 s for all 8);
# - collecting a loosened bolt 1 step, checking the count 8 steps, lifting the cover 12,
#   separating the parts 60 (the rest of Table 8's "about 340 s" manual total).
# Manual-only takes 136 steps (340 s). With time_cost 2, the optimum hands every bolt to the
# robot and has the human collect each bolt as soon as it is loose: 113 steps (282.5 s),
# Table 8's "about 280 s".
name: Battery module top cover (8 bolts)
description: >
  The paper's section 5 demonstration on the HRC workstation (Table 8: manual vs HRC).
time_cost: 2.0
step_seconds: 2.5
tasks:
  - id: loosen_bolt_1
    name: Loosen bolt 1
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_2
    name: Loosen bolt 2
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_3
    name: Loosen bolt 3
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_4
    name: Loosen bolt 4
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_5
    name: Loosen bolt 5
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_6
    name: Loosen bolt 6
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_7
    name: Loosen bolt 7
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: loosen_bolt_8
    name: Loosen bolt 8
    after: []
    base_cost: 5
    screws: 1
    human: {beta: 4, duration: 6}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
  - id: collect_bolt_1
    name: Collect bolt 1
    after: [loosen_bolt_1]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_2
    name: Collect bolt 2
    after: [loosen_bolt_2]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_3
    name: Collect bolt 3
    after: [loosen_bolt_3]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_4
    name: Collect bolt 4
    after: [loosen_bolt_4]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_5
    name: Collect bolt 5
    after: [loosen_bolt_5]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_6
    name: Collect bolt 6
    after: [loosen_bolt_6]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_7
    name: Collect bolt 7
    after: [loosen_bolt_7]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: collect_bolt_8
    name: Collect bolt 8
    after: [loosen_bolt_8]
    base_cost: 1
    human: {beta: 1, duration: 1}
    robot: null
  - id: check_bolt_count
    name: Check the bolts are all out
    after: [collect_bolt_1, collect_bolt_2, collect_bolt_3, collect_bolt_4, collect_bolt_5, collect_bolt_6, collect_bolt_7, collect_bolt_8]
    base_cost: 2
    human: {beta: 1, duration: 8}
    robot: null
  - id: lift_top_cover
    name: Lift the top cover (+Z)
    after: [check_bolt_count]
    base_cost: 10
    human: {beta: 1, duration: 12}
    robot: null
  - id: separate_parts
    name: Separate the cover into single parts
    after: [lift_top_cover]
    base_cost: 20
    human: {beta: 1, duration: 60}
    robot: null
