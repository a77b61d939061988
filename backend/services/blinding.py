"""The blinding rule: which vehicle a caller may see behind a session variant.

Every output that names a session's vehicle to someone goes through :func:`visible_vehicle`:
the trials and scores (JSON and CSV), the trial traces, the drive socket's drive info and the
3D viewer's title. Everyone sees the blind label (``Vehicle A``); the vehicle's name (preset
or variant) is seen by the admin always and by the session's evaluators only when the session
is not blinded. The session's reference vehicle is never blinded: everyone sees it as
``Reference`` with its name. An evaluator never sees another session's vehicles at all; that
is the access check of :func:`backend.services.sessions.check_access`, made before.

A drive of a set (a difference test's, a staircase's) shows its evaluator neither the label nor
the name, only its number in the set ("Drive 2"): the label would tell which drives are the
same vehicle. (Sessions of sets have no reference vehicle.)
"""

from __future__ import annotations

from dataclasses import dataclass

from backend.auth import Principal
from backend.models import EvaluationSession, SessionVariant, Trial
from backend.vehicles import session_variant_spec


@dataclass(frozen=True)
class VisibleVehicle:
    """A session variant as one caller may see it."""

    label: str
    """The blind label (``Vehicle A``), shown to everyone."""
    name: str | None
    """The vehicle's name, or None when it is hidden from this caller."""
    reference: bool = False
    """The session's reference vehicle (its name is never hidden)."""

    @property
    def title(self) -> str:
        """``Vehicle A``, or ``Vehicle A (fcv_midsize)`` when the name may be seen."""
        return self.label if self.name is None else f"{self.label} ({self.name})"


def may_see_vehicles(principal: Principal, session: EvaluationSession) -> bool:
    """Whether ``principal`` may see the names of ``session``'s vehicles."""
    return principal.is_admin or not session.blinded


def visible_vehicle(
    principal: Principal,
    session: EvaluationSession,
    session_variant: SessionVariant,
    trial: Trial | None = None,
) -> VisibleVehicle:
    """``session_variant`` (a vehicle of ``session``) as ``principal`` may see it; driven in
    ``trial``, a drive of a set, as "Drive n" only to its evaluator."""
    if session_variant.session_id != session.id:
        raise ValueError(f"session variant {session_variant.id} is not in session {session.id}")
    if trial is not None and trial.set_id is not None and not principal.is_admin:
        return VisibleVehicle(label=f"Drive {trial.slot + 1}", name=None)
    seen = session_variant.reference or may_see_vehicles(principal, session)
    name = session_variant_spec(session_variant).name if seen else None
    return VisibleVehicle(
        label=session_variant.label, name=name, reference=session_variant.reference
    )
