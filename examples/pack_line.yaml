# The 24 tasks of pack_cell.yaml taken apart on a line of stations instead of in one cell:
# each station is manual (an operator) or an HRC station (the operator and the nutrunner
# arm, or the operator and both arms). Every station costs 40 a pack, an arm 25 more; the
# plant owns two nutrunner arms and one handling arm (the layouts' limits). The cycle time
# is 26 steps (130 s). Illustrative numbers, as in pack_cell.yaml. Try:
#   hrcd solve examples/pack_line.yaml
#   hrcd solve examples/pack_line.yaml --compare-layouts   # what each robot owned buys
name: Two-module EV pack on a line of stations
description: 'The 24 tasks of pack_cell.yaml on a disassembly line: each station is
  a manual one (an operator) or an HRC one (an operator and one or two arms); a station
  costs 40 and an arm 25 more; at most two arms are owned (illustrative numbers).'
time_cost: 0
step_seconds: 5.0
tasks:
- id: disconnect_service_plug
  name: Pull the service plug (high voltage off)
  base_cost: 3.0
  human:
    duration: 2
  robot: null
- id: loosen_lid_bolts
  name: Loosen the pack lid bolts
  after:
  - disconnect_service_plug
  base_cost: 6.0
  screws: 12
  human:
    beta: 3.0
  robot:
    duration: 6
    fail_prob: 0.03
  tool: nutrunner
  zone: lid
- id: lift_lid
  name: Lift the pack lid
  after:
  - loosen_lid_bolts
  base_cost: 5.0
  human:
    beta: 2.0
    duration: 4
  robot:
    duration: 3
  tool: gripper
  zone: lid
- id: remove_lid_seal
  name: Peel off the lid seal
  after:
  - lift_lid
  base_cost: 2.0
  human:
    duration: 3
  robot:
    alpha: 2.0
    duration: 3
  tool: vacuum
  zone: lid
- id: disconnect_hv_cable_1
  name: Disconnect high-voltage cable 1
  after:
  - lift_lid
  base_cost: 4.0
  human:
    duration: 3
  robot: null
- id: disconnect_hv_cable_2
  name: Disconnect high-voltage cable 2
  after:
  - lift_lid
  base_cost: 4.0
  human:
    duration: 3
  robot: null
- id: unplug_bms_harness
  name: Unplug the BMS harness
  after:
  - lift_lid
  base_cost: 3.0
  human:
    duration: 4
  robot:
    alpha: 3.0
    duration: 5
    fail_prob: 0.1
  tool: gripper
  zone: bms
- id: loosen_bms_bolts
  name: Loosen the BMS bolts
  after:
  - unplug_bms_harness
  base_cost: 3.0
  screws: 4
  human:
    beta: 3.0
  robot:
    duration: 2
    fail_prob: 0.03
  tool: nutrunner
  zone: bms
- id: remove_bms
  name: Remove the BMS
  after:
  - loosen_bms_bolts
  base_cost: 4.0
  human:
    duration: 2
  robot:
    alpha: 2.0
    duration: 2
  tool: gripper
  zone: bms
- id: loosen_busbar_screws
  name: Loosen the busbar screws
  after:
  - disconnect_hv_cable_1
  - disconnect_hv_cable_2
  base_cost: 5.0
  screws: 8
  human:
    beta: 3.0
  robot:
    duration: 4
    fail_prob: 0.05
  tool: nutrunner
  zone: busbars
- id: remove_busbars
  name: Remove the busbars
  after:
  - loosen_busbar_screws
  base_cost: 4.0
  human:
    duration: 3
  robot:
    alpha: 2.0
    duration: 3
  tool: gripper
  zone: busbars
- id: disconnect_coolant_lines
  name: Disconnect and cap the coolant lines
  after:
  - remove_lid_seal
  base_cost: 5.0
  human:
    duration: 4
  robot: null
- id: loosen_module_1_bolts
  name: Loosen the bolts of module 1
  after:
  - remove_busbars
  base_cost: 4.0
  screws: 4
  human:
    beta: 3.0
  robot:
    duration: 2
    fail_prob: 0.03
  tool: nutrunner
  zone: bay_1
- id: lift_module_1
  name: Lift module 1 out
  after:
  - loosen_module_1_bolts
  - remove_bms
  base_cost: 8.0
  human:
    beta: 3.0
    duration: 6
  robot:
    duration: 3
  tool: vacuum
  zone: bay_1
  by:
    handling_arm: null
- id: remove_cooling_pad_1
  name: Remove the cooling pad under module 1
  after:
  - lift_module_1
  base_cost: 2.0
  human:
    duration: 2
  robot:
    alpha: 2.0
    duration: 2
  tool: vacuum
  zone: bay_1
- id: loosen_module_2_bolts
  name: Loosen the bolts of module 2
  after:
  - remove_busbars
  base_cost: 4.0
  screws: 4
  human:
    beta: 3.0
  robot:
    duration: 2
    fail_prob: 0.03
  tool: nutrunner
  zone: bay_2
- id: lift_module_2
  name: Lift module 2 out
  after:
  - loosen_module_2_bolts
  - remove_bms
  base_cost: 8.0
  human:
    beta: 3.0
    duration: 6
  robot:
    duration: 3
  tool: vacuum
  zone: bay_2
  by:
    handling_arm: null
- id: remove_cooling_pad_2
  name: Remove the cooling pad under module 2
  after:
  - lift_module_2
  base_cost: 2.0
  human:
    duration: 2
  robot:
    alpha: 2.0
    duration: 2
  tool: vacuum
  zone: bay_2
- id: label_modules
  name: Label both modules for grading
  after:
  - lift_module_1
  - lift_module_2
  base_cost: 2.0
  human:
    duration: 2
  robot: null
- id: loosen_cooling_plate_screws
  name: Loosen the cooling plate screws
  after:
  - remove_cooling_pad_1
  - remove_cooling_pad_2
  - disconnect_coolant_lines
  base_cost: 5.0
  screws: 6
  human:
    beta: 3.0
  robot:
    duration: 3
    fail_prob: 0.05
  tool: nutrunner
  zone: tray
- id: remove_cooling_plate
  name: Remove the cooling plate
  after:
  - loosen_cooling_plate_screws
  base_cost: 5.0
  human:
    beta: 2.0
    duration: 3
  robot:
    duration: 3
  tool: gripper
  zone: tray
- id: remove_tray_wiring
  name: Remove the wiring from the tray
  after:
  - remove_cooling_plate
  base_cost: 4.0
  human:
    duration: 5
  robot:
    alpha: 4.0
    duration: 6
    fail_prob: 0.1
  tool: gripper
  zone: tray
- id: collect_fasteners
  name: Sort the loose fasteners
  after:
  - loosen_module_1_bolts
  - loosen_module_2_bolts
  - loosen_cooling_plate_screws
  base_cost: 2.0
  human:
    duration: 3
  robot:
    duration: 2
  tool: vacuum
- id: clean_tray
  name: Clean the empty tray
  after:
  - remove_tray_wiring
  base_cost: 3.0
  human:
    duration: 4
  robot:
    duration: 4
  tool: vacuum
  zone: tray
line:
  cycle_time: 26
  stations: 8
  station_cost: 40
  layouts:
  - id: manual
    team:
    - &id001
      id: operator
      kind: human
  - id: hrc
    team:
    - *id001
    - &id002
      id: nutrunner_arm
      kind: robot
      tools:
      - nutrunner
      - gripper
      tool_change: 2
      tool_change_cost: 1.0
    cost: 25
    limit: 2
  - id: hrc2
    team:
    - *id001
    - *id002
    - id: handling_arm
      kind: robot
      tools:
      - gripper
      - vacuum
      tool_change: 3
      tool_change_cost: 1.5
    cost: 50
    limit: 1
