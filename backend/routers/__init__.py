"""The REST API's routers, one module per resource; each is a thin layer over
:mod:`backend.services` (parse and authorise the request, call the service, pick JSON or CSV).

One style throughout: a module-level ``router = APIRouter(prefix=..., tags=[...],
dependencies=...)`` whose routes declare their response models (``backend.schemas``); state
that lives on ``app.state`` (database, settings, run worker, trace store) is reached through
the ``Annotated`` dependencies of :mod:`backend.deps`, never imported, and routers never
import each other (shared logic is a service). Authorisation is a router-level
dependency where every route of a module needs the same principal (``AdminOnly``), and a
parameter (``CurrentPrincipal``, ``CurrentEvaluator``) where the route needs to know who calls.

- :mod:`~backend.routers.meta`: health and the test matrix (public)
- :mod:`~backend.routers.vehicles`: presets and variants (admin)
- :mod:`~backend.routers.sessions`: session set-up, status, invites, progress, results (admin)
- :mod:`~backend.routers.scores`: a session's trials, traces and scores (admin or evaluator)
- :mod:`~backend.routers.me`: the calling evaluator (evaluator)
- :mod:`~backend.routers.runs`: headless batch runs (admin)
- :mod:`~backend.routers.sweeps`: parameter sweeps, their tables, rows saved as variants (admin)
- :mod:`~backend.routers.analysis`: results analysis of a session (admin)
- :mod:`~backend.routers.panel`: panel performance of a rating session (admin)
- :mod:`~backend.routers.refits`: stored refits and predictions (admin)

The drive socket (:mod:`backend.drive.ws`) follows the same style: a module-level router that
gets the app's drive manager through a dependency (``DriveManagerDep``). Router factories
(``make_router(obj)``) remain only where state must be injected: routes bound to an object that
:func:`backend.drive.register` creates together with them while it wires the drive package into
an app, and passes in: the sim host diagnostics (its ``DriveManager``), the viewer proxy (its
``ViewerRegistry``) and the replays (their ``ReplayManager``).
"""
