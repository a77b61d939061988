"""Benchmark: what the evaluator page's cues deliver in headless Chromium, and what moving the
camera from the server would deliver instead.

Default (``photon``): starts the studio (``python -m backend``, drive_bench's server helpers)
with a session of N evaluators (default 1, then ``--drives 8``) under the default cue profile,
opens each invite in its own browser context of one headless Chromium (``/usr/bin/chromium``
through Playwright) with a stub gamepad whose rumble actuator records its calls, and drives
each trial at the same time: cruise assist to the condition's speed, then number keys pressed
and let go every ``--period-ms`` (each press and each release is an input). Measured in each
page (``window.studioCues.snapshot()``): pedal-to-photon (key event to the first animation
frame showing a state that includes it), sound lag (key event to the audio update, plus the
audio output's own latency), rumble lag (key event to the ``playEffect`` call), the driver
camera's update rate (new camera poses drawn per second) and the frame rate. The drives are
finished and the stored trials' ``photon_latency`` is read back. ``--socket-drives K`` runs K
more drives at the same time from drive_bench's websocket clients (the server's load of
1 + K drives with one page measured: a panel's evaluators each have a computer of their own).
Those clients (pedals at 50 Hz, every state message decoded in Python) run in a process of
their own at the lowest CPU priority (nice 19): on a panel they run on the other evaluators'
computers, here they may only use what the server and the measured page leave. They open no 3D
view, as the evaluator pages of this session do not (its cue profile's driver's-eye view
replaces the 3D chase view unless the evaluator switches that on); ``--socket-viewers`` has
each also read its drive's 3D view (every viewer message decoded), as a page showing the chase
view would.

``--viser-camera``: the alternative, the server moving a viser client's camera. One
:class:`backend.viewer.scene.DriveViewer` in this process, in its driver's-eye camera, is fed
states whose pitch oscillates at 5 Hz at ``--feed-hz`` (30 and 60 by default); a headless
Chromium shows the viewer. Reported: camera messages reaching the browser per second (decoded
from the websocket frames), the viewer page's frame rate, the server thread's CPU share.

Usage::

    .venv/bin/python -m benchmarks.cue_bench [--drives 1] [--socket-drives 0] [--seconds 30]
        [--low-res] [--json]
    .venv/bin/python -m benchmarks.cue_bench --viser-camera [--seconds 10]

Target (issue): pedal-to-photon p99 under 50 ms on loopback, for 1 and 8 concurrent drives.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import multiprocessing
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from benchmarks.drive_bench import (  # the sibling benchmark's server and drive helpers
    ADMIN_TOKEN,
    _drive,
    _free_port,
    _start_server,
    _wait_healthy,
)

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--autoplay-policy=no-user-gesture-required"]
CONDITION = "cruise_50"
VISER_SUBPROTOCOL = "viser-v1.1.1"
# a gamepad with a rumble actuator that records every effect (no real hardware here)
GAMEPAD_STUB = """
(() => {
  const calls = [];
  const actuator = {
    effects: ["dual-rumble"], type: "dual-rumble",
    playEffect(type, params) {
      calls.push({ at: performance.now(), type, ...params });
      return Promise.resolve("complete");
    },
    reset() { return Promise.resolve("complete"); },
  };
  const pad = {
    id: "stub gamepad", index: 0, connected: true, mapping: "standard", timestamp: 0,
    axes: [0, 0, 0, 0],
    buttons: Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 })),
    vibrationActuator: actuator, hapticActuators: [],
  };
  navigator.getGamepads = () => [pad, null, null, null];
  window.rumbleCalls = calls;
})();
"""


def _session(base: str, drives: int) -> tuple[int, list[dict[str, Any]]]:
    admin = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
    body = {
        "name": "cue bench",
        "variants": ["fcv_midsize"],
        "conditions": [CONDITION],
        "evaluators": [{"name": f"Bench driver {i + 1}"} for i in range(drives)],
        "cues": {},
    }
    created = httpx.post(f"{base}/api/sessions", json=body, headers=admin, timeout=30)
    created.raise_for_status()
    session = created.json()
    httpx.post(f"{base}/api/sessions/{session['id']}/open", headers=admin, timeout=30)
    return session["id"], session["invites"]


async def _drive_page(
    browser: Any, invite: dict[str, Any], seconds: float, period_ms: float, low_res: bool
) -> dict[str, Any]:
    context = await browser.new_context(viewport={"width": 1100, "height": 680})
    context.set_default_timeout(180000)  # eight pages on two cores: every step may be slow
    await context.add_init_script(GAMEPAD_STUB)
    if low_res:  # the page's low-resolution mode: a quarter of the pixels
        await context.add_init_script("localStorage.setItem('fcv.viewer.lowres', '1')")
    page = await context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    try:
        await page.goto(invite["url"])
        await page.wait_for_function(
            "() => document.getElementById('link').textContent === 'connected'", timeout=180000
        )
        await page.wait_for_function(
            "() => document.getElementById('instructions').children.length > 0", timeout=180000
        )
        await page.check("#cruise-assist")
        await page.click("#start")
        await page.wait_for_function(
            "() => !document.getElementById('finish').disabled", timeout=180000
        )
        await page.wait_for_timeout(6000)  # the cruise assist brings the car up to speed
        end = time.monotonic() + seconds
        keys = ("Digit2", "Digit3")
        k = 0
        while time.monotonic() < end:
            key = keys[k % 2]
            await page.keyboard.down(key)
            await page.wait_for_timeout(period_ms)
            await page.keyboard.up(key)
            await page.wait_for_timeout(period_ms)
            k += 1
        snapshot = await page.evaluate("() => window.studioCues.snapshot()")
        rumble = await page.evaluate("() => window.rumbleCalls.length")
        await page.click("#finish")
        await page.wait_for_function(
            "() => !document.getElementById('start').disabled || "
            "!document.getElementById('scoring').hidden",
            timeout=180000,
        )
        return {"snapshot": snapshot, "rumble_calls": rumble, "errors": errors}
    finally:
        await context.close()


def _socket_drives_main(
    ws_base: str, sockets: list[tuple[int, str]], seconds: float, viewers: bool, out: Any
) -> None:
    """The drives without a page, in a child process at the lowest CPU priority; puts their
    pedal-to-state round trips (ms, pooled) on ``out``."""
    os.nice(19)

    async def run() -> list[Any]:
        results: list[Any] = await asyncio.gather(
            *(
                _drive(ws_base, trial, token, seconds, i, viewers)
                for i, (trial, token) in enumerate(sockets)
            ),
            return_exceptions=True,
        )
        return results

    results = asyncio.run(run())
    out.put([x for r in results if isinstance(r, dict) for x in r["rtts_ms"]])


async def _photon(
    invites: list[dict[str, Any]],
    sockets: list[tuple[int, str]],
    ws_base: str,
    seconds: float,
    period_ms: float,
    low_res: bool,
    socket_viewers: bool = False,
) -> list[Any]:
    from playwright.async_api import async_playwright

    others = None
    ctx = multiprocessing.get_context("spawn")
    rtts = ctx.Queue()
    async with async_playwright() as pw:
        browser = await pw.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS
        )
        try:
            if sockets:
                # drives without a page (drive_bench's clients: pedals at 50 Hz, every state
                # read) from the pages' start to their end (their cruise-assist run-up included)
                others = ctx.Process(
                    target=_socket_drives_main,
                    args=(ws_base, sockets, seconds + 10, socket_viewers, rtts),
                    daemon=True,
                )
                others.start()
            results = await asyncio.gather(
                *(_drive_page(browser, invite, seconds, period_ms, low_res) for invite in invites),
                return_exceptions=True,
            )
            pages = [
                r if isinstance(r, dict) else {"failed": f"{type(r).__name__}: {r}"[:300]}
                for r in results
            ]
            if others is not None:
                # the socket drives' own pedal-to-state round trips: the server's share
                socket_rtts = await asyncio.to_thread(rtts.get, True, 90)
                for page in pages:
                    page["socket_rtts_ms"] = socket_rtts
            return pages
        finally:
            if others is not None:
                others.join(60)
                if others.is_alive():
                    others.terminate()
            await browser.close()


def _socket_trials(base: str, invites: list[dict[str, Any]]) -> list[tuple[int, str]]:
    out = []
    for invite in invites:
        headers = {"Authorization": f"Bearer {invite['token']}"}
        sessions = httpx.get(f"{base}/api/me", headers=headers, timeout=30).json()
        trials = httpx.get(
            f"{base}/api/sessions/{sessions['session_id']}/trials", headers=headers, timeout=30
        ).json()
        out.append((int(trials[0]["id"]), str(invite["token"])))
    return out


def photon(
    drives: int,
    seconds: float,
    period_ms: float,
    low_res: bool,
    socket_drives: int = 0,
    socket_viewers: bool = False,
) -> dict[str, Any]:
    """Run the pedal-to-photon benchmark with ``drives`` concurrent pages and
    ``socket_drives`` more drives from websocket clients."""
    with tempfile.TemporaryDirectory(prefix="cue-bench-") as tmp:
        scratch = Path(tmp)
        port = _free_port()
        base = f"http://127.0.0.1:{port}"
        server = _start_server(scratch, port)
        try:
            _wait_healthy(base, server)
            session_id, invites = _session(base, drives + socket_drives)
            sockets = _socket_trials(base, invites[drives:])
            ws_base = "ws" + base[len("http") :]
            pages = asyncio.run(
                _photon(
                    invites[:drives], sockets, ws_base, seconds, period_ms, low_res, socket_viewers
                )
            )
            trials = httpx.get(
                f"{base}/api/sessions/{session_id}/trials",
                headers={"Authorization": f"Bearer {ADMIN_TOKEN}"},
                timeout=30,
            ).json()
        finally:
            server.terminate()
            server.wait(30)
    failed = [p["failed"] for p in pages if "failed" in p]
    pages = [p for p in pages if "failed" not in p]
    if not pages:
        raise RuntimeError(f"every page failed: {failed}")
    samples = np.concatenate([np.asarray(p["snapshot"]["photon_ms"], dtype=float) for p in pages])
    sound = [p["snapshot"]["latency"]["sound_p50_ms"] for p in pages]
    socket_rtts = np.asarray(pages[0].get("socket_rtts_ms", []), dtype=float)
    rumble = [p["snapshot"]["latency"]["rumble_p50_ms"] for p in pages]
    return {
        "drives": drives,
        "socket_drives": socket_drives,
        "socket_viewers": socket_viewers,
        "seconds": seconds,
        "low_res": low_res,
        "inputs": int(samples.size),
        "photon_p50_ms": float(np.percentile(samples, 50)) if samples.size else None,
        "photon_p99_ms": float(np.percentile(samples, 99)) if samples.size else None,
        "photon_max_ms": float(samples.max()) if samples.size else None,
        "socket_rtt_p50_ms": float(np.percentile(socket_rtts, 50)) if socket_rtts.size else None,
        "socket_rtt_p99_ms": float(np.percentile(socket_rtts, 99)) if socket_rtts.size else None,
        "parts_per_page": [p["snapshot"]["latency_parts"] for p in pages],
        "sound_p50_ms_per_page": sound,
        "rumble_p50_ms_per_page": rumble,
        "rumble_calls_per_page": [p["rumble_calls"] for p in pages],
        "camera_hz_per_page": [p["snapshot"]["camera_hz"] for p in pages],
        "frame_hz_per_page": [p["snapshot"]["frame_hz"] for p in pages],
        "stored": [t.get("photon_latency") for t in trials if t.get("photon_latency")],
        "page_errors": [e for p in pages for e in p["errors"]],
        "pages_failed": failed,
        "cpu_count": os.cpu_count(),
        "load_average": " ".join(f"{x:.2f}" for x in os.getloadavg()),
    }


def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def _decode_frames(payload: bytes) -> list[dict[str, Any]]:
    import msgspec
    import zstandard

    size = int.from_bytes(payload[:8], "little")
    packed = int.from_bytes(payload[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(payload[16 : 16 + packed], max_output_size=size)
    decoded = msgspec.msgpack.decode(inner)
    messages = decoded.get("messages", []) if isinstance(decoded, dict) else []
    return [m for m in messages if isinstance(m, dict)]


def _threads_cpu_s(native_ids: set[int]) -> float:
    """CPU time (user + system, s) of this process's threads ``native_ids`` (Linux /proc)."""
    total = 0
    tick = os.sysconf("SC_CLK_TCK")
    for tid in native_ids:
        with contextlib.suppress(OSError):
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / tick


def viser_camera(feed_hz: float, seconds: float) -> dict[str, Any]:
    """Feed a driver's-eye viser viewer at ``feed_hz`` and measure what reaches a browser."""
    import threading

    from playwright.sync_api import sync_playwright

    from backend.viewer.scene import CAMERAS, DriveViewer
    from sim_core.layout import STATE_INDEX

    before = {t.native_id for t in threading.enumerate() if t.native_id is not None}
    viewer = DriveViewer(wheelbase_m=2.8, wheel_radius_m=0.33, engineering_readouts=False)
    arrivals: list[float] = []
    pitches: list[float] = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport={"width": 800, "height": 500})

            def on_socket(ws: Any) -> None:
                def on_frame(payload: str | bytes) -> None:
                    if not isinstance(payload, bytes):
                        return
                    now = time.perf_counter()
                    messages = _decode_frames(payload)
                    kinds = {m.get("type") for m in messages}
                    if "SetCameraPositionMessage" in kinds:
                        arrivals.append(now)  # one camera update per frame, however many
                    for message in messages:
                        if message.get("type") == "SetCameraUpDirectionMessage":
                            up = message.get("position") or (0.0, 0.0, 1.0)
                            pitches.append(math.atan2(-float(up[0]), float(up[2])))

                ws.on("framereceived", on_frame)

            page.on("websocket", on_socket)
            # at half the pixel ratio, as the evaluator page's low-resolution mode draws it
            page.goto(f"http://127.0.0.1:{viewer.port}/?fixedDpr=0.5")
            page.wait_for_selector("canvas", timeout=180000)
            deadline = time.monotonic() + 30
            while not viewer.server.get_clients() and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(2.0)
            viewer._camera = CAMERAS[1]  # the driver's eye: the camera moved every update
            page.evaluate(
                "() => { window.frames = 0; const f = () => { window.frames += 1;"
                " requestAnimationFrame(f); }; requestAnimationFrame(f); }"
            )
            row = np.zeros(len(STATE_INDEX))
            arrivals.clear()
            # viser's own threads (its event loop and workers) and this one, which encodes
            now_ids = {t.native_id for t in threading.enumerate() if t.native_id is not None}
            server = (now_ids - before) | {threading.get_native_id()}
            cpu0, wall0 = _threads_cpu_s(server), time.perf_counter()
            t0 = time.perf_counter()
            k = 0
            while time.perf_counter() - t0 < seconds:
                t = k / feed_hz
                row[STATE_INDEX["time_s"]] = t
                row[STATE_INDEX["speed_mps"]] = 14.0
                row[STATE_INDEX["distance_m"]] = 14.0 * t
                row[STATE_INDEX["pitch_rad"]] = 0.01 * math.sin(2 * math.pi * 5.0 * t)
                viewer.update(row, 0.3, 0.0, False, 0.0)
                k += 1
                time.sleep(max(t0 + k / feed_hz - time.perf_counter(), 0.0))
            wall = time.perf_counter() - wall0
            cpu = _threads_cpu_s(server) - cpu0
            frames = page.evaluate("() => window.frames")
            browser.close()
    finally:
        viewer.stop()
    gaps = np.diff(arrivals) * 1e3 if len(arrivals) > 1 else np.zeros(0)
    return {
        "feed_hz": feed_hz,
        "seconds": wall,
        "camera_updates_per_s": len(arrivals) / wall,
        "camera_gap_p50_ms": float(np.percentile(gaps, 50)) if gaps.size else None,
        "camera_gap_p99_ms": float(np.percentile(gaps, 99)) if gaps.size else None,
        "viewer_frames_per_s": frames / wall,
        "server_cpu_share": cpu / wall,
        "pitch_samples": len(pitches),
    }


def main() -> None:
    """Run the benchmark and print a summary (JSON with ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--period-ms", type=float, default=250.0, help="key press and release")
    parser.add_argument("--low-res", action="store_true", help="the page's low-resolution mode")
    parser.add_argument(
        "--socket-drives", type=int, default=0, help="more drives at once, without a page"
    )
    parser.add_argument(
        "--socket-viewers", action="store_true", help="the drives without a page read their 3D view"
    )
    parser.add_argument("--viser-camera", action="store_true", help="measure the server path")
    parser.add_argument("--feed-hz", type=float, nargs="*", default=[30.0, 60.0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.viser_camera:
        results = [viser_camera(hz, args.seconds) for hz in args.feed_hz]
        if args.json:
            print(json.dumps(results, indent=2))
            return
        for r in results:
            print(
                f"viser driver camera fed at {r['feed_hz']:g} Hz: {r['camera_updates_per_s']:.1f}"
                f" camera updates/s reach the browser (gap p50 {r['camera_gap_p50_ms']:.1f} ms,"
                f" p99 {r['camera_gap_p99_ms']:.1f} ms), the viewer draws"
                f" {r['viewer_frames_per_s']:.1f} frames/s, this process (viser server) used"
                f" {r['server_cpu_share'] * 100:.0f} % of a CPU"
            )
        return
    summary = photon(
        args.drives, args.seconds, args.period_ms, args.low_res, args.socket_drives,
        args.socket_viewers,
    )  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(
        f"{summary['drives']} concurrent drive(s) in headless Chromium"
        f" (+ {summary['socket_drives']} without a page"
        f"{', reading their 3D view' if summary['socket_viewers'] else ''})"
        f"{' (low resolution)' if args.low_res else ''}, {args.seconds:g} s of key inputs each,"
        f" {summary['cpu_count']} CPUs, load average {summary['load_average']}"
    )
    if summary["inputs"]:
        print(
            f"  pedal-to-photon: p50 {summary['photon_p50_ms']:.1f} ms, p99"
            f" {summary['photon_p99_ms']:.1f} ms, max {summary['photon_max_ms']:.1f} ms"
            f" ({summary['inputs']} inputs)"
        )
    for parts in summary["parts_per_page"]:
        if parts["transport_p50_ms"] is None:
            continue
        print(
            "  per page, input to the state's arrival p50/p99 "
            f"{parts['transport_p50_ms']:.1f}/{parts['transport_p99_ms']:.1f} ms, arrival to "
            f"the frame {parts['display_p50_ms']:.1f}/{parts['display_p99_ms']:.1f} ms"
        )
        split = [("the page's wait for the input", "input_wait"), ("the server", "server"),
                 ("sockets, event loops and the page's wait for the state", "wire")]  # fmt: skip
        print(
            "    of the first: "
            + ", ".join(
                f"{label} {_ms(parts.get(f'{key}_p50_ms'))}/{_ms(parts.get(f'{key}_p99_ms'))}"
                for label, key in split
            )
            + " (p50/p99 ms)"
        )
    if summary["socket_rtt_p99_ms"] is not None:
        print(
            "  the drives without a page, pedal-to-state round trip p50/p99 "
            f"{summary['socket_rtt_p50_ms']:.1f}/{summary['socket_rtt_p99_ms']:.1f} ms"
        )
    print(f"  sound lag p50 per page (ms, incl. audio output): {summary['sound_p50_ms_per_page']}")
    print(f"  rumble lag p50 per page (ms, to playEffect): {summary['rumble_p50_ms_per_page']}")
    print(f"  driver camera updates/s per page: {summary['camera_hz_per_page']}")
    print(f"  animation frames/s per page: {summary['frame_hz_per_page']}")
    print(f"  stored with the trials: {summary['stored']}")
    if summary["page_errors"]:
        print(f"  page errors: {summary['page_errors']}")
    if summary["pages_failed"]:
        print(f"  pages that did not finish: {summary['pages_failed']}")


if __name__ == "__main__":
    main()
