"""Planning under robot failures: the schedule-level process, its exact expected-cost
optimum, strategies and their simulation."""
