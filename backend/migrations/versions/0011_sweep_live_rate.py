"""A sweep's simulated seconds so far and the wall time they took, kept as it runs.

- ``sweeps.sim_s`` and ``sweeps.run_wall_s`` (NULL until the sweep's first progress; at the
  end, the execution's totals): the page shows the simulated seconds per wall second while it
  runs, not only once it is done.

Revision ID: 0011
Revises: 0010
Create Date: 2027-01-12
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

AUTOINCREMENT = {"sqlite_autoincrement": True}


def upgrade() -> None:
    """Apply this revision."""
    with op.batch_alter_table("sweeps", table_kwargs=AUTOINCREMENT) as batch:
        batch.add_column(sa.Column("sim_s", sa.Float(), nullable=True))
        batch.add_column(sa.Column("run_wall_s", sa.Float(), nullable=True))


def downgrade() -> None:
    """Revert this revision."""
    with op.batch_alter_table("sweeps", table_kwargs=AUTOINCREMENT) as batch:
        batch.drop_column("run_wall_s")
        batch.drop_column("sim_s")
