"""End to end in Debian's Chromium: invite link → drive with the keyboard → 3D view → scores."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from PIL import Image

from .conftest import ADMIN, LiveServer, SessionOpener

pytestmark = [pytest.mark.integration, pytest.mark.browser]

SCORES = {"response": 5, "feeling": 6, "jerk": 3, "pitch": 4}
# every text the placeholder over the 3D view shows, in order (progress while the drive starts)
RECORD_PLACEHOLDER = """
window.placeholderTexts = [];
document.addEventListener("DOMContentLoaded", () => {
  const box = document.getElementById("viewer-placeholder");
  if (!box) return; // the 3D view's own frame
  const note = () => window.placeholderTexts.push(box.textContent.trim());
  new MutationObserver(note).observe(box, { childList: true, subtree: true, characterData: true });
});
"""


def _speed_kph(page) -> float:
    return float(page.inner_text("#speed"))


def _throttle_applied(page) -> float:
    """The throttle the server applied in the newest state (the page's bar, 0..1)."""
    text = page.inner_text("#throttle-value")
    return float(text.rstrip(" %")) / 100 if text.endswith("%") else 0.0


def _camera_position(live: LiveServer, trial_id: int) -> np.ndarray:
    drive = live.app.state.drive_manager.drive(trial_id)
    cameras = drive.viewer.cameras()
    assert cameras, "the embedded viewer is connected through the proxy"
    return np.array(cameras[0])


def test_invite_drive_view_and_score(
    live_server: LiveServer, open_session: SessionOpener, browser
) -> None:
    session = open_session(["start_50"])
    invite = session["invites"][0]
    trial_id = session["trials"][0][0]["id"]
    context = browser.new_context(viewport={"width": 1100, "height": 680})
    # software WebGL here: start in the page's low-resolution mode (what it falls back to)
    context.add_init_script("localStorage.setItem('fcv.viewer.lowres', '1')")
    context.add_init_script(RECORD_PLACEHOLDER)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    try:
        page.goto(invite["url"])  # …/evaluate#token=…
        page.wait_for_selector(f"#trial-list button[data-trial='{trial_id}'].current")
        page.wait_for_function("() => document.getElementById('link').textContent === 'connected'")
        # the instructions come with the drive's greeting, a message after the socket opens
        page.wait_for_function("() => document.getElementById('instructions').children.length > 0")
        assert "50 %" in page.inner_text("#instructions")
        page.click("#start")
        page.wait_for_selector("#viewer:not([hidden])")
        page.frame_locator("#viewer").locator("canvas").first.wait_for(timeout=30000)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # until the viewer reported its camera
            drive = live_server.app.state.drive_manager.drive(trial_id)
            if drive is not None and drive.viewer is not None and drive.viewer.cameras():
                try:
                    _camera_position(live_server, trial_id)
                    break
                except AssertionError:
                    pass
            time.sleep(0.2)

        page.keyboard.down("KeyS")  # stand on the brake for the analysis' hold phase
        time.sleep(1.5)
        page.keyboard.up("KeyS")
        # focus the 3D view: the pedal keys must still drive the car and never move viser's camera
        page.locator("#viewer").click(position={"x": 200, "y": 200})
        before = _camera_position(live_server, trial_id)
        page.keyboard.down("KeyW")
        deadline = time.monotonic() + 30
        # held until the car moves and the server applied well over the 50 % the condition asks
        # (the key presses the pedal progressively; the car may reach 10 km/h before that)
        while (_speed_kph(page) < 10 or _throttle_applied(page) < 0.8) and (
            time.monotonic() < deadline
        ):
            time.sleep(0.2)
        page.keyboard.up("KeyW")
        assert _speed_kph(page) >= 10, "the speed gauge rises while the throttle key is held"
        # a blinded evaluator sees speed and pedals, no acceleration readout
        assert page.is_hidden("#accel") and "m/s" not in page.inner_text(".hud")
        texts = page.evaluate("window.placeholderTexts")
        assert "Preparing the drive…" in texts and "Loading the 3D view…" in texts, texts
        assert page.is_hidden("#viewer-placeholder")  # gone once the scene is drawn
        np.testing.assert_allclose(_camera_position(live_server, trial_id), before, atol=1e-6)
        assert page.inner_text("#latency") != "latency –"

        shot = Image.open(io.BytesIO(page.locator("#viewer").screenshot(timeout=60000)))
        pixels = np.asarray(shot.convert("RGB"), dtype=np.float64)
        assert pixels.std() > 15.0, "the 3D view rendered something"
        assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200

        page.click("#finish")
        page.wait_for_selector("#scoring:not([hidden])", timeout=30000)
        # the real-time loop's lateness is kept for the admin (the stored trial, checked below),
        # not shown to the evaluator; full throttle, not the 50 % asked, and finished below
        # 40 km/h: told so in plain words
        status = page.inner_text("#drive-status")
        assert "did not follow the instructions" in status and "Please drive it again" in status
        assert "more than the 50 % asked" in status, status
        for indicator, value in SCORES.items():
            page.click(f"#indicators label:has(input[name='score-{indicator}'][value='{value}'])")
        page.fill("#comment", "keyboard drive in the test")
        page.click("#submit")
        page.wait_for_function(
            "() => document.getElementById('score-status').textContent.startsWith('Saved')"
        )
        assert "scored" in page.inner_text(f"#trial-list button[data-trial='{trial_id}']")
        assert not errors, errors
    finally:
        context.close()

    stored = live_server.http.get(f"/api/sessions/{session['id']}/scores", headers=ADMIN).json()
    assert {s["indicator"]: s["score"] for s in stored} == SCORES
    assert all(s["trial_id"] == trial_id for s in stored)
    assert {s["comment"] for s in stored} == {"keyboard drive in the test"}
    trial = live_server.http.get(f"/api/sessions/{session['id']}/trials", headers=ADMIN).json()[0]
    assert trial["has_trace"] and trial["lateness"]["ticks"] > 0 and trial["complete"]
