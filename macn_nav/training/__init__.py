"""
Simulation training of a MACN policy (``macn_train``, ``macn_eval``), free of ROS.

:mod:`~macn_nav.training.settings` (the run settings and their YAML presets),
:mod:`~macn_nav.training.starts` (route start poses), :mod:`~macn_nav.training.env` (the
simulator in the trainer's form), :mod:`~macn_nav.training.loop` (one seed's run: logs,
checkpoints, resume), :mod:`~macn_nav.training.curves` (``episodes.csv`` and learning curves)
and :mod:`~macn_nav.training.evaluation` (scoring a checkpoint). A run has two phases when its
preset asks for a warm start: the imitation phase (DAgger from a privileged path teacher), then
the A2C phase (A2C + AR alone); "fine-tuning" is the on-robot learner's word
(``learner_node``), not used here.
"""
