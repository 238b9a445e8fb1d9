"""reprdice's dashboard server.

- :mod:`app.api`: the HTTP routes (thin: validation and one service call), their
  dependencies and the pydantic schemas of requests and answers.
- :mod:`app.services`: what the routes call: jobs, datasets, artifacts, metrics, the demo,
  live events and the inspector's choice of rollout.
- :mod:`app.jobs`: the job kinds, the scheduler, the worker process and its runners, the
  metric sink and the executors (local process groups, Ray).
- :mod:`app.storage`: the database engine, tables, metric store and migrations.
- :mod:`app.viewer`: the viser inspector, rollout videos and feature projections.

Each package imports only those listed after it (``tests/app/test_layers.py``). ``app``
imports the library (``reprdice``); the library never imports ``app``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("reprdice")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0"
