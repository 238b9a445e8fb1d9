"""The job system: the job kinds and their configs (``kinds``), the queue that starts them
(``scheduler``), the process each job runs in (``worker``, ``python -m app.jobs.worker``),
what each kind does there (``runners``), the metric sink onto the database (``sink``) and
where the processes run (``executors``: local process groups or a Ray cluster).

The server process only queues and follows jobs; their work happens in the worker.
"""
