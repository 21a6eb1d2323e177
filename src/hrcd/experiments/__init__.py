"""Experiments: many training runs and what they add up to, above the learner.

- :mod:`~hrcd.experiments.parallel`: independent runs in a pool of processes;
- :mod:`~hrcd.experiments.ray_tasks`: the same runs as Ray tasks, locally or on a cluster;
- :mod:`~hrcd.experiments.compare`: ``hrcd compare`` (algorithms × seeds, Table 7);
- :mod:`~hrcd.experiments.sweep_file`: sweep files and the trials they name;
- :mod:`~hrcd.experiments.trial`: one trial's run directory, whichever engine runs it;
- :mod:`~hrcd.experiments.sweep`: ``hrcd sweep`` and its local engine;
- :mod:`~hrcd.experiments.sweep_tune`: its Ray Tune engine.
"""
