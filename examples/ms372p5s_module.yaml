# The battery module of the paper (Samsung MS372P5s, section 4.3): 10 tasks in 8 levels,
# Table 5 base costs, 2 M6 and 6 M4 screws.
#
# Calibration (ours: the paper gives no α/β values or durations). A task's cost is
# multiplier × base_cost (α for the robot, 1..99, 99 = cannot; β for the human, 1..5).
# - Handling tasks (hand vs mechanical gripper) suit the human: β = 1, α = 3..5, and α = 99
#   where the gripper cannot do it (insulating gaskets, pole piece).
# - Loosening screws suits the servo tightening machine: α = 1 and one step per screw;
#   the human with an electric screwdriver is slower (two steps per M6 screw) and β = 3.
# With time_cost 2 per step, each level's choice is strictly best on its own, so the unique
# optimal allocation is the paper's Fig. 10 one: the robot loosens the M6 and the M4 screws,
# the human does everything else, removing the cells while the robot loosens M4.
# J* = 107.2 (costs) + 2 × 24 (makespan) = 155.2; tests/test_examples.py proves uniqueness.
name: Samsung MS372P5s-style module
description: >
  Module-level disassembly from the paper's section 4.3 (Table 5 base costs, Fig. 10 optimum).
time_cost: 2.0
step_seconds: 10.0
tasks:
  - id: remove_upper_cover
    name: Remove the upper cover
    level: 1
    base_cost: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 5, duration: 2}
  - id: loosen_m6_screws
    name: Loosen the M6 screws
    level: 2
    base_cost: 8
    screws: 2
    human: {beta: 3, duration: 4}
    robot: {alpha: 1, duration: 2, fail_prob: 0.05}
  - id: remove_m6_screws
    name: Remove the M6 screws
    level: 3
    base_cost: 12
    screws: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 3, duration: 2}
  - id: remove_part_collection
    name: Remove the PCB, pole piece and structural frame (component group 1)
    level: 4
    base_cost: 4
    human: {beta: 1, duration: 2}
    robot: {alpha: 4, duration: 3}
  - id: loosen_m4_screws
    name: Loosen the M4 screws
    level: 5
    base_cost: 7.2
    screws: 6
    human: {beta: 3, duration: 6}
    robot: {alpha: 1, duration: 6, fail_prob: 0.05}
  - id: remove_battery_cells
    name: Remove the battery cells
    level: 5
    base_cost: 6
    human: {beta: 1, duration: 3}
    robot: {alpha: 5, duration: 3}
  - id: remove_m4_screws
    name: Remove the M4 screws
    level: 6
    base_cost: 12
    screws: 6
    human: {beta: 1, duration: 3}
    robot: {alpha: 3, duration: 6}
  - id: remove_insulating_plates
    name: Remove the insulating gaskets
    level: 6
    base_cost: 20
    human: {beta: 1, duration: 2}
    robot: {alpha: 99}
  - id: remove_pcb
    name: Remove the PCB
    level: 7
    base_cost: 8
    human: {beta: 1, duration: 2}
    robot: {alpha: 4, duration: 2}
  - id: remove_pole_piece
    name: Remove the pole piece
    level: 8
    base_cost: 28
    human: {beta: 1, duration: 3}
    robot: {alpha: 99}
