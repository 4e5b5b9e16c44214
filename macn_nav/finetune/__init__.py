"""
On-robot learning (paper §IV.C, robot evaluation), free of ROS.

``learner_node`` and ``macn_learn_bag`` feed it and publish what it returns:
:mod:`~macn_nav.finetune.config` (:class:`LearnerConfig`, :class:`GateConfig`,
:class:`LearnerNodeSettings`, the paper's rewards), :mod:`~macn_nav.finetune.parameters` (the
node's parameters and params files, derived from those dataclasses),
:mod:`~macn_nav.finetune.episodes` (decisions paired with their scans into episodes, and their
rollouts), :mod:`~macn_nav.finetune.gate` (the evaluation gate),
:mod:`~macn_nav.finetune.store` (the run's files), :mod:`~macn_nav.finetune.tuner` (the
fine-tuner: updates, publications, rollbacks, resume), :mod:`~macn_nav.finetune.recorded` (a
bag read back as the nodes received it), :mod:`~macn_nav.finetune.from_bag` (learning from a
bag) and :mod:`~macn_nav.finetune.open_loop` (evaluating a checkpoint over a bag,
``macn_bag evaluate``). Formerly ``macn_nav.learning`` and ``macn_nav.offline``.
"""
