"""web/latency.js and web/check.js without a page: node imports them and drives scripted
frames, states and pongs; the figures are checked against numpy and closed forms."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from tests.support import ROOT

NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None and not os.environ.get("CI"), reason="node is not installed")


def run(script: str) -> dict:
    code = f"""
import {{ LatencyMeter, droppedFrames, quantile }} from "{(ROOT / 'web' / 'latency.js').as_uri()}";
import {{ DeviceCheck, onCheck, onCheckResult, onScreenedOut, CHECK_MS, PING_MS }} from "{(ROOT / 'web' / 'check.js').as_uri()}";
import {{ ScreenFlow }} from "{(ROOT / 'web' / 'flow.js').as_uri()}";
import {{ Screen }} from "{(ROOT / 'web' / 'screen_states.js').as_uri()}";
const out = {{}};
{script}
console.log(JSON.stringify(out));
"""
    proc = subprocess.run([NODE, "--input-type=module", "-e", code], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_quantiles_match_numpy_and_dropped_frames_count_the_skipped_ones():
    rng = np.random.default_rng(24)
    data = rng.gamma(2.0, 10.0, 101).round(3).tolist()
    qs = [0.0, 0.05, 0.5, 0.95, 1.0]
    out = run(f"out.q = {qs}.map((q) => quantile({data}, q)); out.empty = quantile([], 0.5);")
    assert out["q"] == pytest.approx(np.quantile(data, qs).tolist(), rel=1e-12)
    assert out["empty"] is None
    # 60 Hz frames with three stalls: 50 ms skips 2 frames, 33.3 ms skips 1, 25 ms (1.5 frames) none.
    frame = 1000 / 60
    intervals = [frame] * 100 + [50.0, 2 * frame, 1.5 * frame - 0.01]
    assert run(f"out.d = droppedFrames({intervals});")["d"] == 2 + 1


def test_the_meter_times_round_trips_and_displays_on_one_clock():
    out = run("""
    const m = new LatencyMeter();
    out.first = m.input([0.1, 0.2], 1000.0);                 // seq 1, no round trip known yet
    m.state({ seq: 1, echo: 1000.0, held: 12.5 }, 1110.0);   // 110 - 12.5 = 97.5 ms of network
    m.state({ seq: 1, echo: 1000.0, held: 45.0 }, 1143.0);   // the same input again: 98 ms, no display
    m.state({ seq: null, echo: null, held: null }, 1150.0);  // a stale tick: nothing
    m.frame(1150.0, 1151.0, true);                           // the first frame after: display 151 ms
    m.frame(1166.7, 1167.0, true);
    m.frame(1216.7, 1217.0, true);                           // a 50 ms stall
    out.second = m.input([0, 0], 1220.0);
    out.summary = m.summary(57);
    out.after = m.rtts.length;
    """)
    assert out["first"] == {"type": "input", "u": [0.1, 0.2], "seq": 1, "t": 1000.0, "rtt": None, "fps": None}
    assert out["second"]["seq"] == 2 and out["second"]["rtt"] == 98.0
    s = out["summary"]
    assert s["trial"] == 57 and s["samples"] == 2
    assert s["rtt_ms_median"] == pytest.approx(np.median([97.5, 98.0]))
    assert s["display_ms_median"] == 151.0 and s["display_ms_p95"] == 151.0
    assert s["fps_median"] == pytest.approx(1000 / np.median([16.7, 50.0]), abs=0.01)
    assert s["frames_dropped"] == 0  # two intervals: the median is their mean, 50 ms is < 1.5 of it
    assert out["after"] == 0


def test_the_device_check_measures_pings_frames_and_drift_then_sends_once():
    out = run("""
    const sent = [];
    const flow = new ScreenFlow({ send: () => true });
    flow.screen = Screen.CHECK;
    flow.device = "gamepad";
    const input = { padInfo: { id: "Pad", mapping: "standard" }, mapping: { xAxis: 0, yAxis: 1 },
                    axes: [0.03, -0.04], rawAxes() { return this.axes; } };
    const check = new DeviceCheck({ flow, input, send: (m) => { sent.push(m); return true; }, size: () => [1280, 720] });
    onCheck(flow, { type: "check", check: { requirements: { input: "gamepad" }, attempt: 1, attempts: 3 } });
    for (let now = 0; now <= CHECK_MS + 20; now += 1000 / 60) {
      check.frame(now);
      if (Math.abs(now - 1500) < 9) input.axes = [0.06, 0.08];     // one frame of a drifting stick: 0.1
      else input.axes = [0.03, -0.04];
      for (const p of sent.filter((m) => m.type === "ping" && !m.answered)) {  // answered 40 ms later
        if (now >= p.t + 40) { p.answered = true; check.pong({ type: "pong", id: p.id, t: p.t }, p.t + 40); }
      }
    }
    out.pings = sent.filter((m) => m.type === "ping").length;
    out.checks = sent.filter((m) => m.type === "device_check");
    out.measuring = flow.check.measuring;
    onCheckResult(flow, { type: "check_result", result: { passed: false, retries_left: 2, reasons: [{ code: "fps_low" }] } });
    out.failed = [flow.screen, flow.check.result.retries_left];
    out.retry = flow.advance();
    check.frame(5000);
    out.again = flow.check.measuring;
    onCheckResult(flow, { type: "check_result", result: { passed: true, retries_left: 0, reasons: [] } });
    out.passed = [flow.screen, flow.check];
    flow.screen = Screen.CHECK;
    onScreenedOut(flow, { type: "screened_out", screened_out: { reasons: [], completion: { code: "S1" } } });
    out.screened = [flow.screen, flow.completion.code];
    """)
    # Pings every 100 ms for the first 2.9 s of the 3 s check, from animation frames.
    assert 28 <= out["pings"] <= 30
    (fig,) = out["checks"]
    assert fig["rtt_ms_median"] == pytest.approx(40.0, abs=1e-6) and fig["pings"] >= 27
    assert fig["fps"] == pytest.approx(60.0, abs=0.1) and fig["drift"] == pytest.approx(0.1, abs=1e-9)
    assert (fig["input"], fig["width"], fig["height"]) == ("gamepad", 1280, 720)
    assert fig["gamepad"] == {"id": "Pad", "mapping": "standard"} and out["measuring"] is False
    assert out["failed"] == ["check", 2] and out["retry"] is True and out["again"] is True
    assert out["passed"] == ["instructions", None]
    assert out["screened"] == ["screened_out", "S1"]
