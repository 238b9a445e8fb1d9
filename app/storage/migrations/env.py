"""Alembic environment: runs on the connection ``app.storage.engine.migrate`` hands over,
or on the URL of the config when invoked through the ``alembic`` command."""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from app.storage.models import Base

target_metadata = Base.metadata


def run_migrations(connection) -> None:
    # batch mode lets later revisions alter SQLite tables (which have no ALTER COLUMN).
    context.configure(connection=connection, target_metadata=target_metadata,
                      render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


connection = context.config.attributes.get("connection")
if connection is not None:
    run_migrations(connection)
else:
    engine = create_engine(context.config.get_main_option("sqlalchemy.url"))
    with engine.begin() as fresh:
        run_migrations(fresh)
