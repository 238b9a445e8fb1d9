"""Who launched each job, and job ids that are never handed out twice.

On SQLite the jobs table is rebuilt with AUTOINCREMENT, every row keeping its id (SQLite
then remembers the largest id it has seen, so the ids of jobs deleted before this revision
but above today's largest may still come again once; none after). Foreign keys are off
while the table is swapped, or dropping the old table would cascade into the metric
chunks (``app.storage.engine.migrate`` sees to that). PostgreSQL's sequence is already
monotonic: it only gains the column.

Timestamps need no rewrite: they were always written in UTC, and are read back as UTC
(``app.storage.models.UTCDateTime``).

Revision ID: 0003
Revises: 0002
Create Date: 2026-01-20
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    connection = op.get_bind()
    launched_by = sa.Column("launched_by", sa.String(64), nullable=True)
    if connection.dialect.name != "sqlite":
        op.add_column("jobs", launched_by)
        return
    # ``app.storage.engine.migrate`` runs revisions with foreign keys off (and alembic's own
    # command has SQLite's default, off): a transaction cannot change the pragma, and
    # with them on, dropping the old table would delete every metric chunk.
    if connection.exec_driver_sql("PRAGMA foreign_keys").scalar():
        chunks = connection.exec_driver_sql("SELECT COUNT(*) FROM metric_chunks").scalar()
        if chunks:
            raise RuntimeError("migration 0003 must run with foreign keys off (PRAGMA "
                               "foreign_keys=OFF before the migration's transaction)")
    with op.batch_alter_table("jobs", recreate="always",
                              table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.add_column(launched_by)


def downgrade() -> None:
    with op.batch_alter_table("jobs", recreate="always") as batch:
        batch.drop_column("launched_by")
