name: three
time_cost: 0.0
line:
  cycle_time: 10
  stations: 3
  station_cost: 1.0
  layouts:
  - id: manual
    team:
    - id: op
      kind: human
  - id: hrc
    team:
    - id: op
      kind: human
    - id: arm
      kind: robot
      tools:
      - a
      - b
      tool_change: 1
    cost: 2.0
    limit: 1
tasks:
- id: t1
  base_cost: 1.0
  human:
    duration: 4
  robot:
    duration: 3
- id: t2
  after:
  - t1
  base_cost: 1.0
  human:
    duration: 5
  robot: {}
- id: t3
  after:
  - t1
  base_cost: 2.0
  human:
    duration: 6
  robot: null
