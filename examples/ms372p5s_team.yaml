# The paper's module (examples/ms372p5s_module.yaml: the same tasks, base costs and the
# operator's and robots' multipliers) in a cell of three: the operator, a nutrunner arm
# that can also mount a gripper (a change of end-effector takes 2 steps and costs 1) and a
# gripper arm with a cell gripper.
#
# Illustrative numbers, ours (not the paper's): the gripper arm handles the component
# group, the cells and the loose M4 screws at the operator's cost (α 1) in 2 steps, what a
# purpose-built gripper could do; the M4 screws and the insulating gaskets share the top of
# the cell stack, where one worker fits at a time (zone cell_stack). Every other number is
# the paper module's.
# Screw tasks need the nutrunner, handling tasks the gripper; the gaskets and the pole
# piece remain the operator's.
name: Samsung MS372P5s-style module, one operator and two robots
description: >
  The paper's module (section 4.3, Table 5 base costs) in a cell with an operator and two
  robots: a nutrunner arm that also carries a gripper, and a gripper arm.
time_cost: 2.0
step_seconds: 10.0
team:
  - id: operator
    kind: human
  - id: nutrunner_arm
    kind: robot
    tools: [nutrunner, gripper]
    start_tool: nutrunner
    tool_change: 2
    tool_change_cost: 1.0
  - id: gripper_arm
    kind: robot
    tools: [gripper]
tasks:
  - id: remove_upper_cover
    name: Remove the upper cover
    level: 1
    base_cost: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 5, duration: 2}
    tool: gripper
  - id: loosen_m6_screws
    name: Loosen the M6 screws
    level: 2
    base_cost: 8
    screws: 2
    human: {beta: 3, duration: 4}
    robot: {alpha: 1, duration: 2, fail_prob: 0.05}
    tool: nutrunner
  - id: remove_m6_screws
    name: Remove the M6 screws
    level: 3
    base_cost: 12
    screws: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 3, duration: 2}
    tool: gripper
  - id: remove_part_collection
    name: Remove the PCB, pole piece and structural frame (component group 1)
    level: 4
    base_cost: 4
    human: {beta: 1, duration: 2}
    robot: {alpha: 4, duration: 3}
    tool: gripper
    by:
      gripper_arm: {alpha: 1, duration: 2}   # its wide gripper takes the group at once
  - id: loosen_m4_screws
    name: Loosen the M4 screws
    level: 5
    base_cost: 7.2
    screws: 6
    human: {beta: 3, duration: 6}
    robot: {alpha: 1, duration: 6, fail_prob: 0.05}
    tool: nutrunner
  - id: remove_battery_cells
    name: Remove the battery cells
    level: 5
    base_cost: 6
    human: {beta: 1, duration: 3}
    robot: {alpha: 5, duration: 3}
    tool: gripper
    by:
      gripper_arm: {alpha: 1, duration: 2}   # a cell gripper
  - id: remove_m4_screws
    name: Remove the M4 screws
    level: 6
    base_cost: 12
    screws: 6
    human: {beta: 1, duration: 3}
    robot: {alpha: 3, duration: 6}
    tool: gripper
    zone: cell_stack
    by:
      gripper_arm: {alpha: 1, duration: 2}   # its screw pick-up
  - id: remove_insulating_plates
    name: Remove the insulating gaskets
    level: 6
    base_cost: 20
    human: {beta: 1, duration: 2}
    robot: {alpha: 99}
    zone: cell_stack
  - id: remove_pcb
    name: Remove the PCB
    level: 7
    base_cost: 8
    human: {beta: 1, duration: 2}
    robot: {alpha: 4, duration: 2}
    tool: gripper
  - id: remove_pole_piece
    name: Remove the pole piece
    level: 8
    base_cost: 28
    human: {beta: 1, duration: 3}
    robot: {alpha: 99}
