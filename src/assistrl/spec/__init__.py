"""The spec of an experiment: what a run is asked to do, validated in one place before any file is written.

===========  ==========================================================================================
``config``   the whole spec (:class:`~.config.ExperimentConfig`) and the registry of schedules
             (:func:`~.config.register_schedule`)
``schedule`` each schedule's options model, which checks its options and builds its curriculum
``files``    a TOML spec with overrides, and the merge of two spec tables
``flags``    ``assistrl train``'s flags, from the same fields
``presets``  the preset spec files this version ships (``assistrl/presets/NAME.toml``)
===========  ==========================================================================================

The spec reads another run's folder (a ``replay`` of a recorded trace, a resumed run's ``config.json``),
so it sits above :mod:`assistrl.run`, and it builds every schedule, so above :mod:`assistrl.schedules`;
it imports the assists and the algorithm registry, and the trainer and the plugins only inside the
functions that need them. The executors, the driver, the analysis and the front ends import it.
Inside, ``schedule`` and ``presets`` import nothing of the package (``schedule`` names
``config.ExperimentConfig`` for type checking only), ``config`` imports ``schedule``, ``files`` and
``flags`` import ``config``.
"""
