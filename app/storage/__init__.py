"""Persistence: the engine and sessions (``engine``), the SQLAlchemy tables (``models``),
the chunked metric store (``metric_store``) and the Alembic migrations (``migrations``)
that bring any database to the schema this code needs."""
