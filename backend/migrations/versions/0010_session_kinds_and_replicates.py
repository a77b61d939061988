"""Session kinds, replicates and sets of drives.

- ``evaluation_sessions.kind`` (``rating`` for existing sessions), ``replicates`` (1) and
  ``design`` (the kind's settings, NULL for rating sessions);
- ``trial_sets``: an evaluator's set of drives answered with one choice (triangle, duo–trio,
  paired comparison, a staircase's standard + comparison pair);
- ``trials.replicate`` (1), ``set_id``, ``slot`` (0) and ``overrides``; the trial's identity
  (evaluator, session variant, condition) gains the replicate and the slot.

On SQLite the changed tables are recreated in batch mode and stay ``AUTOINCREMENT``.

Revision ID: 0010
Revises: 0009
Create Date: 2027-01-10
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

KINDS = "kind IN ('rating', 'triangle', 'duo_trio', 'paired', 'staircase')"
OLD_IDENTITY = "uq_trials_evaluator_id_session_variant_id_condition_id"
AUTOINCREMENT = {"sqlite_autoincrement": True}


def upgrade() -> None:
    """Apply this revision."""
    with op.batch_alter_table("evaluation_sessions", table_kwargs=AUTOINCREMENT) as batch:
        batch.add_column(
            sa.Column("kind", sa.String(length=16), nullable=False, server_default="rating")
        )
        batch.add_column(sa.Column("replicates", sa.Integer(), nullable=False, server_default="1"))
        batch.add_column(sa.Column("design", sa.JSON(), nullable=True))
        batch.create_check_constraint(op.f("ck_evaluation_sessions_kind"), KINDS)
        batch.create_check_constraint(
            op.f("ck_evaluation_sessions_replicates"), "replicates BETWEEN 1 AND 3"
        )
    op.create_table(
        "trial_sets",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("evaluator_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("condition_id", sa.String(length=64), nullable=False),
        sa.Column("replicate", sa.Integer(), nullable=False),
        sa.Column("order", sa.String(length=8), nullable=False),
        sa.Column("correct", sa.Integer(), nullable=False),
        sa.Column("level", sa.Float(), nullable=True),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("answer", sa.Integer(), nullable=True),
        sa.Column("is_correct", sa.Boolean(), nullable=True),
        sa.Column("answered_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["evaluator_id"],
            ["evaluators.id"],
            name=op.f("fk_trial_sets_evaluator_id_evaluators"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trial_sets")),
        sa.UniqueConstraint(
            "evaluator_id", "position", name=op.f("uq_trial_sets_evaluator_id_position")
        ),
        sqlite_autoincrement=True,
    )
    op.create_index(op.f("ix_trial_sets_evaluator_id"), "trial_sets", ["evaluator_id"])
    with op.batch_alter_table("trials", table_kwargs=AUTOINCREMENT) as batch:
        batch.add_column(sa.Column("replicate", sa.Integer(), nullable=False, server_default="1"))
        batch.add_column(sa.Column("set_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("slot", sa.Integer(), nullable=False, server_default="0"))
        batch.add_column(sa.Column("overrides", sa.JSON(), nullable=True))
        batch.drop_constraint(OLD_IDENTITY, type_="unique")
        batch.create_unique_constraint(
            "uq_trials_identity",
            ["evaluator_id", "session_variant_id", "condition_id", "replicate", "slot"],
        )
        batch.create_foreign_key(
            op.f("fk_trials_set_id_trial_sets"),
            "trial_sets",
            ["set_id"],
            ["id"],
            ondelete="CASCADE",
        )
        batch.create_index(op.f("ix_trials_set_id"), ["set_id"])


def downgrade() -> None:
    """Revert this revision (sets of drives and replicates are deleted first: the old
    identity of a trial allows one per evaluator, vehicle and condition)."""
    gone = "SELECT id FROM trials WHERE set_id IS NOT NULL OR replicate <> 1"
    for table in ("scores", "score_history", "pending_traces"):
        op.execute(f"DELETE FROM {table} WHERE trial_id IN ({gone})")
    op.execute("DELETE FROM trials WHERE set_id IS NOT NULL OR replicate <> 1")
    with op.batch_alter_table("trials", table_kwargs=AUTOINCREMENT) as batch:
        batch.drop_index(op.f("ix_trials_set_id"))
        batch.drop_constraint(op.f("fk_trials_set_id_trial_sets"), type_="foreignkey")
        batch.drop_constraint("uq_trials_identity", type_="unique")
        batch.create_unique_constraint(
            OLD_IDENTITY, ["evaluator_id", "session_variant_id", "condition_id"]
        )
        batch.drop_column("overrides")
        batch.drop_column("slot")
        batch.drop_column("set_id")
        batch.drop_column("replicate")
    op.drop_index(op.f("ix_trial_sets_evaluator_id"), table_name="trial_sets")
    op.drop_table("trial_sets")
    with op.batch_alter_table("evaluation_sessions", table_kwargs=AUTOINCREMENT) as batch:
        batch.drop_constraint(op.f("ck_evaluation_sessions_replicates"), type_="check")
        batch.drop_constraint(op.f("ck_evaluation_sessions_kind"), type_="check")
        batch.drop_column("design")
        batch.drop_column("replicates")
        batch.drop_column("kind")
