# A small EV battery pack (two modules under one lid) taken apart in a cell of four: an
# operator, a nutrunner arm that also mounts a gripper (a change of end-effector takes 2
# steps and costs 1), a handling arm with a gripper and a vacuum cup (3 steps, cost 1.5),
# and a lifting arm with a vacuum cup for the modules.
#
# Illustrative numbers, ours: the task list follows the usual order of a pack teardown
# (high voltage off first, lid, harness and BMS, busbars, modules, cooling plate, tray);
# base costs, multipliers (β for the operator, α for the robots, as in the paper's
# section 4.3) and durations are plausible values chosen for this example, not measured
# ones. High-voltage and coolant steps are the operator's only. Places where one worker
# fits at a time are zones: the lid, the BMS, the busbars, each module bay, the tray. One
# step is 5 s.
name: Two-module EV pack, one operator and three robots
description: >
  A 24-task pack teardown in a cell of an operator and three robots with a nutrunner, a
  gripper and vacuum cups, tool changes and zones (illustrative numbers).
time_cost: 2.0
step_seconds: 5.0
team:
  - id: operator
    kind: human
  - id: nutrunner_arm
    kind: robot
    tools: [nutrunner, gripper]
    tool_change: 2
    tool_change_cost: 1.0
  - id: handling_arm
    kind: robot
    tools: [gripper, vacuum]
    tool_change: 3
    tool_change_cost: 1.5
  - id: lifting_arm
    kind: robot
    tools: [vacuum]
tasks:
  - id: disconnect_service_plug
    name: Pull the service plug (high voltage off)
    after: []
    base_cost: 3
    human: {beta: 1, duration: 2}
    robot: {alpha: 99}
  - id: loosen_lid_bolts
    name: Loosen the pack lid bolts
    after: [disconnect_service_plug]
    base_cost: 6
    screws: 12
    human: {beta: 3, duration: 12}
    robot: {alpha: 1, duration: 6, fail_prob: 0.03}
    tool: nutrunner
    zone: lid
  - id: lift_lid
    name: Lift the pack lid
    after: [loosen_lid_bolts]
    base_cost: 5
    human: {beta: 2, duration: 4}
    robot: {alpha: 1, duration: 3}
    tool: gripper
    zone: lid
  - id: remove_lid_seal
    name: Peel off the lid seal
    after: [lift_lid]
    base_cost: 2
    human: {beta: 1, duration: 3}
    robot: {alpha: 2, duration: 3}
    tool: vacuum
    zone: lid
  - id: disconnect_hv_cable_1
    name: Disconnect high-voltage cable 1
    after: [lift_lid]
    base_cost: 4
    human: {beta: 1, duration: 3}
    robot: {alpha: 99}
  - id: disconnect_hv_cable_2
    name: Disconnect high-voltage cable 2
    after: [lift_lid]
    base_cost: 4
    human: {beta: 1, duration: 3}
    robot: {alpha: 99}
  - id: unplug_bms_harness
    name: Unplug the BMS harness
    after: [lift_lid]
    base_cost: 3
    human: {beta: 1, duration: 4}
    robot: {alpha: 3, duration: 5, fail_prob: 0.1}
    tool: gripper
    zone: bms
  - id: loosen_bms_bolts
    name: Loosen the BMS bolts
    after: [unplug_bms_harness]
    base_cost: 3
    screws: 4
    human: {beta: 3, duration: 4}
    robot: {alpha: 1, duration: 2, fail_prob: 0.03}
    tool: nutrunner
    zone: bms
  - id: remove_bms
    name: Remove the BMS
    after: [loosen_bms_bolts]
    base_cost: 4
    human: {beta: 1, duration: 2}
    robot: {alpha: 2, duration: 2}
    tool: gripper
    zone: bms
  - id: loosen_busbar_screws
    name: Loosen the busbar screws
    after: [disconnect_hv_cable_1, disconnect_hv_cable_2]
    base_cost: 5
    screws: 8
    human: {beta: 3, duration: 8}
    robot: {alpha: 1, duration: 4, fail_prob: 0.05}
    tool: nutrunner
    zone: busbars
  - id: remove_busbars
    name: Remove the busbars
    after: [loosen_busbar_screws]
    base_cost: 4
    human: {beta: 1, duration: 3}
    robot: {alpha: 2, duration: 3}
    tool: gripper
    zone: busbars
  - id: disconnect_coolant_lines
    name: Disconnect and cap the coolant lines
    after: [remove_lid_seal]
    base_cost: 5
    human: {beta: 1, duration: 4}
    robot: {alpha: 99}
  - id: loosen_module_1_bolts
    name: Loosen the bolts of module 1
    after: [remove_busbars]
    base_cost: 4
    screws: 4
    human: {beta: 3, duration: 4}
    robot: {alpha: 1, duration: 2, fail_prob: 0.03}
    tool: nutrunner
    zone: bay_1
  - id: lift_module_1
    name: Lift module 1 out
    after: [loosen_module_1_bolts, remove_bms]
    base_cost: 8
    human: {beta: 3, duration: 6}
    robot: {alpha: 1, duration: 3}
    tool: vacuum
    zone: bay_1
    by:
      handling_arm: null   # a module is too heavy for its cup
  - id: remove_cooling_pad_1
    name: Remove the cooling pad under module 1
    after: [lift_module_1]
    base_cost: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 2, duration: 2}
    tool: vacuum
    zone: bay_1
  - id: loosen_module_2_bolts
    name: Loosen the bolts of module 2
    after: [remove_busbars]
    base_cost: 4
    screws: 4
    human: {beta: 3, duration: 4}
    robot: {alpha: 1, duration: 2, fail_prob: 0.03}
    tool: nutrunner
    zone: bay_2
  - id: lift_module_2
    name: Lift module 2 out
    after: [loosen_module_2_bolts, remove_bms]
    base_cost: 8
    human: {beta: 3, duration: 6}
    robot: {alpha: 1, duration: 3}
    tool: vacuum
    zone: bay_2
    by:
      handling_arm: null   # a module is too heavy for its cup
  - id: remove_cooling_pad_2
    name: Remove the cooling pad under module 2
    after: [lift_module_2]
    base_cost: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 2, duration: 2}
    tool: vacuum
    zone: bay_2
  - id: label_modules
    name: Label both modules for grading
    after: [lift_module_1, lift_module_2]
    base_cost: 2
    human: {beta: 1, duration: 2}
    robot: {alpha: 99}
  - id: loosen_cooling_plate_screws
    name: Loosen the cooling plate screws
    after: [remove_cooling_pad_1, remove_cooling_pad_2, disconnect_coolant_lines]
    base_cost: 5
    screws: 6
    human: {beta: 3, duration: 6}
    robot: {alpha: 1, duration: 3, fail_prob: 0.05}
    tool: nutrunner
    zone: tray
  - id: remove_cooling_plate
    name: Remove the cooling plate
    after: [loosen_cooling_plate_screws]
    base_cost: 5
    human: {beta: 2, duration: 3}
    robot: {alpha: 1, duration: 3}
    tool: gripper
    zone: tray
  - id: remove_tray_wiring
    name: Remove the wiring from the tray
    after: [remove_cooling_plate]
    base_cost: 4
    human: {beta: 1, duration: 5}
    robot: {alpha: 4, duration: 6, fail_prob: 0.1}
    tool: gripper
    zone: tray
  - id: collect_fasteners
    name: Sort the loose fasteners
    after: [loosen_module_1_bolts, loosen_module_2_bolts, loosen_cooling_plate_screws]
    base_cost: 2
    human: {beta: 1, duration: 3}
    robot: {alpha: 1, duration: 2}
    tool: vacuum
  - id: clean_tray
    name: Clean the empty tray
    after: [remove_tray_wiring]
    base_cost: 3
    human: {beta: 1, duration: 4}
    robot: {alpha: 1, duration: 4}
    tool: vacuum
    zone: tray
