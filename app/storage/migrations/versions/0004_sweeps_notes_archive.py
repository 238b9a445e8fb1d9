"""Sweeps, and the run management columns of jobs.

A ``sweeps`` table (a base config crossed with axes; its cells are jobs), and on ``jobs``:
``sweep_id`` (the sweep a job is a cell of), ``notes`` and ``archived``. Existing jobs keep
their rows and ids, with empty notes, not archived and in no sweep.

On SQLite the jobs table is rebuilt to hold the new foreign key (SQLite cannot add one to
a table), keeping AUTOINCREMENT; foreign keys are off while it is swapped
(``app.storage.engine.migrate`` sees to that), as for revision 0003.

Revision ID: 0004
Revises: 0003
Create Date: 2026-02-02
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "sweeps",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(200), nullable=False, server_default=""),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("base", sa.JSON, nullable=False),
        sa.Column("axes", sa.JSON, nullable=False),
        sa.Column("launched_by", sa.String(64), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sqlite_autoincrement=True,
    )
    connection = op.get_bind()
    columns = [
        sa.Column("sweep_id", sa.Integer, nullable=True),
        sa.Column("notes", sa.Text, nullable=False, server_default=""),
        sa.Column("archived", sa.Boolean, nullable=False, server_default=sa.false()),
    ]
    sqlite = connection.dialect.name == "sqlite"
    if sqlite and connection.exec_driver_sql("PRAGMA foreign_keys").scalar():
        chunks = connection.exec_driver_sql("SELECT COUNT(*) FROM metric_chunks").scalar()
        if chunks:
            raise RuntimeError("migration 0004 must run with foreign keys off (PRAGMA "
                               "foreign_keys=OFF before the migration's transaction)")
    with op.batch_alter_table("jobs", recreate="always" if sqlite else "never",
                              table_kwargs={"sqlite_autoincrement": True}) as batch:
        for column in columns:
            batch.add_column(column)
        batch.create_foreign_key("fk_jobs_sweep_id", "sweeps", ["sweep_id"], ["id"],
                                 ondelete="SET NULL")
        batch.create_index("ix_jobs_sweep_id", ["sweep_id"])


def downgrade() -> None:
    sqlite = op.get_bind().dialect.name == "sqlite"
    with op.batch_alter_table("jobs", recreate="always" if sqlite else "never",
                              table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_index("ix_jobs_sweep_id")
        batch.drop_constraint("fk_jobs_sweep_id", type_="foreignkey")
        for name in ("archived", "notes", "sweep_id"):
            batch.drop_column(name)
    op.drop_table("sweeps")
