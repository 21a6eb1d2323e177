"""``hrcd station``: the plan where the disassembly happens — live state, replanning after
every event, an operator page and a robot/PLC API, every event kept in SQLite."""
