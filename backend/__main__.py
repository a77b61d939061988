"""``python -m backend`` (what ``make run`` calls): serve the studio with uvicorn.

One worker, no auto-reload, websocket per-message deflate off (lower latency for the drive
socket), start-up objects frozen out of the garbage collector (``gc.freeze``). Prints the
URLs and, on the very first start, the generated admin token.
"""

from __future__ import annotations

import gc

import uvicorn

from backend.app import create_app
from backend.settings import Settings


def main() -> None:
    """Create the app from the environment's settings and serve it until interrupted."""
    settings = Settings()
    app = create_app(settings)
    base = settings.base_url
    print(f"FCV Driveability Studio: {base}/", flush=True)
    print(f"  API docs: {base}/docs    health: {base}/api/health", flush=True)
    print(f"  database: {settings.database_url}", flush=True)
    token = app.state.generated_admin_token
    if token:
        print(
            "  admin token (generated now, shown only this once; stored hashed):\n"
            f"    {token}\n  set STUDIO_ADMIN_TOKEN to use your own instead.",
            flush=True,
        )
    # What start-up made (libraries, routes, models: ~200 000 objects) is kept out of the
    # garbage collector's reach: a full collection of it holds the event loop, and with it
    # every drive's state stream, for ~70 ms.
    gc.collect()
    gc.freeze()
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        workers=1,
        reload=False,
        ws_per_message_deflate=False,
        log_level="info",
    )


if __name__ == "__main__":
    main()
