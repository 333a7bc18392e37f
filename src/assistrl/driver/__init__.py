"""The driver: what makes a run, from a validated spec to a finished run folder.

==============  =====================================================================================
``experiment``  :func:`~.experiment.run`: the checks before any file is touched (the executor, one
                environment and its memory, the device), the run folder opened or resumed, and the
                loop over repeats and iterations that asks the curriculum, the executor and the run log
``costs``       a run's estimated wall time, timed on a cut of its own spec before it starts
==============  =====================================================================================

The driver makes every decision and is the one part that imports the executors, the spec, the
schedules and the run folder together, so it sits above all of them; the trainer, the assists and the
machine's memory it imports only inside the checks that need them. The API, the command line and the
tools import it. Inside, ``costs`` imports nothing of ``experiment`` and ``experiment`` nothing of
``costs``.
"""
