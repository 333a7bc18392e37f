"""Every schedule of alpha, in one place: how much assist each member gets at each iteration.

=================  ====================================================================================
``fixed``          the :class:`~.fixed.Schedule` protocol and the schedules set in advance: ``none``,
                   ``constant``, ``step``, ``linear``, ``exponential``, ``replay`` of a recorded trace
``adaptive``       each member learns its own alpha from its own alpha-0 evaluations
``handover``       Jump-Start RL's ladder of stages, moved down on the learner's own success
``pbt_config``     PBT's search spaces and its ``[pbt]`` table (:class:`~.pbt_config.PBTConfig`)
``evidence``       what PBT's exploit decides on: the ranking, the per-episode evidence and its tests
``pbt``            population based training's exploit and explore (:class:`~.pbt.PBT`)
``curriculum``     the one protocol the driver calls for every member's alpha, over a schedule or PBT
``facts``          what the report and the plots read of a schedule (:class:`~.facts.ScheduleFacts`)
=================  ====================================================================================

Each is pure seeded logic: no torch, no files, no process. The package imports only
:mod:`assistrl.validation`; the spec (:mod:`assistrl.spec.config`) names each schedule by an options model that
builds its curriculum, and the driver, the executors and the analysis import it, never the other way.
Inside, ``fixed`` and ``pbt_config`` import nothing of the package, ``adaptive`` and ``handover`` import
``fixed``, ``pbt`` imports ``evidence`` and ``pbt_config``, and ``curriculum`` imports the schedules and
``pbt``.
"""
