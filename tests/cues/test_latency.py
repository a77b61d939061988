"""The page's pedal-to-photon measurement (frontend/drive/latency.js) on scripted timelines with
known answers: which frame completes an input, and how its latency splits into the page's wait
for the input, the server's share, the rest of the way and the display."""

from __future__ import annotations

from .jsmodule import run_module

MODULE = "frontend/drive/latency.js"


def test_an_input_splits_into_its_parts_and_they_add_up() -> None:
    out = run_module(
        MODULE,
        """
const l = new m.PhotonLatency();
l.input(100, 104);           // key event at 100 ms, its handler ran at 104
l.sent(105);                 // the pedal message carrying it
l.arrived(90, 112, null, false, 3);   // a state of an older message: not this input's
l.shown(90, 113);
l.arrived(105, 130, null, false, 12); // the first state echoing it, 12 ms in the server
l.arrived(105, 150, null, false, null); // the same echo again
l.shown(105, 140);
return { photon: l.photon, parts: l.breakdown(), inflight: l.inflight.length };
""",
    )
    assert out["photon"] == [40]  # 100 -> the frame at 140
    parts = out["parts"]
    assert parts["transport_p50_ms"] == 30 and parts["display_p50_ms"] == 10
    assert parts["input_wait_p50_ms"] == 4 and parts["server_p50_ms"] == 12
    assert parts["wire_p50_ms"] == 130 - 105 - 12  # sent at 105, arrived at 130
    # the parts add up to the photon latency (the handler sent the message 1 ms after it ran)
    total = parts["input_wait_p50_ms"] + 1 + parts["server_p50_ms"] + parts["wire_p50_ms"]
    assert total + parts["display_p50_ms"] == out["photon"][0]
    assert out["inflight"] == 0


def test_a_server_share_counts_only_for_the_message_the_state_first_echoes() -> None:
    out = run_module(
        MODULE,
        """
const l = new m.PhotonLatency();
l.input(0, 1); l.sent(2);     // the first input's message...
l.input(5, 5); l.sent(6);     // ...superseded by the next before a state echoed it
l.arrived(6, 30, null, false, 9);  // first state: echoes the second message only
l.shown(6, 35);
return { photon: l.photon, server: l.server, wire: l.wire, wait: l.inputWait };
""",
    )
    assert out["photon"] == [35, 30]  # both inputs are in the state (echo 6 >= 2 and 6)
    assert out["server"] == [9] and out["wire"] == [30 - 6 - 9]  # known for the second only
    assert out["wait"] == [1, 0]


def test_a_handler_time_before_the_event_counts_as_no_wait() -> None:
    # a gamepad's timestamp from another clock domain, slightly after the poll
    out = run_module(
        MODULE,
        """
const l = new m.PhotonLatency();
l.input(50, 49); l.sent(51); l.arrived(51, 60, null, false, null); l.shown(51, 70);
return { wait: l.inputWait, server: l.server, parts: l.breakdown() };
""",
    )
    assert out["wait"] == [0] and out["server"] == []
    assert out["parts"]["server_p99_ms"] is None and out["parts"]["wire_p99_ms"] is None
