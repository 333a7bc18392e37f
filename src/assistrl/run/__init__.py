"""A run on disk: the run folder, every file in it, and what a run records as it goes.

==============  =====================================================================================
``folder``      the folder's schema: each file's name and columns, the seeds a run derives from its
                ``seed``, the check of an ``--out`` path (its docstring says what each file holds)
``atomic``      every write: to a temporary name, renamed into place
``json_files``  ``config.json`` (the resolved spec) and ``backend.json``
``tables``      the CSV tables' one writer and their checked readers
``checkpoint``  ``checkpoint.pt`` and ``final_repeat{r}.pt`` (``weights_only`` loads)
``lock``        one writer per folder (``.lock``)
``log``         the run log: the rows and the copies of a run as it trains (:class:`~.log.RunLog`)
``tblog``       TensorBoard's event files (``tb/``)
``lineage``     a PBT run's lineage, from its results rows
``holdpoint``   the ``ASSISTRL_HOLD`` hold point, where a test holds a run still
==============  =====================================================================================

The driver (:mod:`assistrl.driver`) writes a run folder through this package; the spec (a replayed run),
the executors (the hold point), the analysis, the API and the tools read it through it. So the package
sits below the spec: it imports only :mod:`assistrl.algorithms` (the metric names) and
:mod:`assistrl.validation`, and the assists, torch and pandas inside the functions that need them.
Inside, ``folder`` imports nothing of the package; ``atomic`` imports ``folder``; the writers and readers
import both; ``log`` imports the writers and ``tblog``.
"""
