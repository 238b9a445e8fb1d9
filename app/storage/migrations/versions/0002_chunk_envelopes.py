"""Per-chunk min/max envelopes, so downsampled reads of long curves skip the raw points.

Revision ID: 0002
Revises: 0001
Create Date: 2025-12-13
"""

from __future__ import annotations

import numpy as np
import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("metric_chunks") as batch:
        batch.add_column(sa.Column("envelope_steps", sa.LargeBinary, nullable=True))
        batch.add_column(sa.Column("envelope_values", sa.LargeBinary, nullable=True))
    # Chunks written before this revision get their envelope now.
    from app.storage.metric_store import STEP_DTYPE, VALUE_DTYPE, envelope

    connection = op.get_bind()
    chunks = sa.table("metric_chunks", sa.column("job_id"), sa.column("key_id"),
                      sa.column("chunk"), sa.column("step_data"), sa.column("value_data"),
                      sa.column("envelope_steps"), sa.column("envelope_values"))
    for row in connection.execute(sa.select(chunks.c.job_id, chunks.c.key_id, chunks.c.chunk,
                                            chunks.c.step_data, chunks.c.value_data)).all():
        steps, values = envelope(np.frombuffer(row.step_data, STEP_DTYPE),
                                 np.frombuffer(row.value_data, VALUE_DTYPE))
        connection.execute(chunks.update().where(
            chunks.c.job_id == row.job_id, chunks.c.key_id == row.key_id,
            chunks.c.chunk == row.chunk).values(envelope_steps=steps.tobytes(),
                                                envelope_values=values.tobytes()))


def downgrade() -> None:
    with op.batch_alter_table("metric_chunks") as batch:
        batch.drop_column("envelope_values")
        batch.drop_column("envelope_steps")
