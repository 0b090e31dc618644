// Wiring: input manager + renderer + flow + transport, one animation-frame loop.

import { loadError } from "./authority.js";
import { DeviceCheck, onCheck, onCheckResult, onScreenedOut } from "./check.js";
import { InputManager } from "./input.js";
import { KEYBOARD, keyboardError } from "./keyboard.js";
import { LatencyMeter } from "./latency.js";
import { Renderer } from "./renderer.js";
import { Transport, participantSocketUrl } from "./transport.js";
import { Screen } from "./screen_states.js";
import { ParticipantPage } from "./ui.js";

const MIN_SEND_MS = 16; // once per animation frame, and at most ~60 Hz on 120 Hz displays
const NOT_A_PRESS = new Set(["Tab", "Shift", "Control", "Alt", "Meta", "CapsLock", "Escape"]);

function start() {
  const statusNode = document.getElementById("status");
  let target;
  try {
    target = participantSocketUrl(location);
  } catch (err) {
    statusNode.textContent = err.message;
    console.error(err);
    return;
  }

  if (loadError) console.error(loadError); // and in the status line (ParticipantPage.status)
  if (keyboardError) console.error(keyboardError);

  let page = null;
  const input = new InputManager(window, {
    keyboard: KEYBOARD,
    onPadConnected: (pad) => {
      document.getElementById("device").textContent = `Gamepad: ${pad.id} (${pad.mapping || "non-standard mapping"})`;
      // A pad plugged in after the press step (e.g. a keyboard user switching): describe it.
      if (page && page.flow.device) page.sendMeta();
      if (page) page.status("");
    },
    onPadDisconnected: (info) => {
      document.getElementById("device").textContent = "";
      page.status(`Gamepad disconnected (${info ? info.id : "unknown"}): reconnect it and press one of its buttons, or use the keyboard.`);
    },
  });
  const renderer = new Renderer(document.getElementById("scene"));
  let transport = null;
  let lastHidden = null; // last visibility reported to the server
  page = new ParticipantPage({ send: (msg) => transport.send(msg), renderer, input });
  const flow = page.flow;
  const latency = new LatencyMeter(); // round trip, display latency, frame rate (docs/latency.md)
  const check = new DeviceCheck({ flow, input, send: (msg) => transport.send(msg),
    size: () => [window.innerWidth, window.innerHeight] });
  let summaryFor = null; // the trial whose last state arrived: its latency summary goes after one more frame
  transport = new Transport(target.url, {
    handlers: {
      hello: (m) => {
        page.onHello(m);
        // A new connection is a new server session: repeat a hidden / unfocused state.
        const hidden = lastHidden;
        lastHidden = null;
        if (hidden) sendVisibility(true, "reconnect");
      },
      trial: (m) => {
        latency.reset(); // a trial's summary has its own samples (also after an interrupted one)
        page.onTrial(m);
      },
      state: (m) => {
        latency.state(m, performance.now());
        flow.onState(m);
        if (m.last) summaryFor = flow.trial?.id ?? flow.lastTrialAnnounced?.id ?? null;
      },
      check: (m) => onCheck(flow, m),
      check_result: (m) => onCheckResult(flow, m),
      screened_out: (m) => {
        onScreenedOut(flow, m);
        transport.close();
      },
      pong: (m) => check.pong(m, performance.now()),
      trial_end: (m) => flow.onTrialEnd(m),
      questionnaire: (m) => flow.onQuestionnaire(m),
      done: (m) => {
        flow.onDone(m);
        transport.close();
      },
      error: (m) => page.onError(m),
    },
    onStatus: (st) => page.onConnection(st),
    onProtocolError: (err) => {
      // Never swallow protocol drift silently: show it and log it.
      page.status(`Protocol error: ${err.message}`);
      console.error(err);
    },
  });

  window.addEventListener("keydown", (e) => {
    // Auto-repeat of a held key is not a press (holding Enter must not skip screens).
    if (e.isComposing || e.repeat || NOT_A_PRESS.has(e.key)) return;
    if (flow.screen === Screen.QUESTIONNAIRE) {
      page.form.key(e); // the form's own keys (Tab, arrows, Space, typing) work as usual
    } else if (flow.screen === Screen.PRESS) {
      e.preventDefault();
      flow.anyPress("keyboard");
    } else if (e.key === "Enter" || e.key === " ") {
      e.preventDefault(); // we advance here; stop the focused button from clicking too
      page.advance();
    }
  });

  // Tell the server when the participant cannot see or steer (its stale-input rule applies).
  const sendVisibility = (hidden, reason) => {
    if (hidden === lastHidden) return;
    lastHidden = hidden;
    transport.send({ type: "visibility", hidden, reason });
    if (!hidden) renderer.snap();
    latency.pause(); // the gap is not a frame interval
  };
  document.addEventListener("visibilitychange", () => sendVisibility(document.hidden, "visibilitychange"));
  window.addEventListener("blur", () => sendVisibility(true, "blur"));
  window.addEventListener("focus", () => sendVisibility(document.hidden, "focus"));
  window.addEventListener("resize", () => renderer.resize());

  let lastSend = -Infinity;
  const loop = (now) => {
    const polled = input.poll(now);
    page.frame(now, polled);
    check.frame(now);
    if (flow.wantsInput() && now - lastSend >= MIN_SEND_MS) {
      // The stick becomes (u_x, u_y) in one place: the study's mapping (controls.js).
      // `level`: a released keyboard's horizontal axis, levelled by the server (controls.js).
      const level = flow.controls.levelField(polled, flow.device);
      if (transport.send({ ...latency.input(flow.inputFor(polled.stick), performance.now()), ...level })) lastSend = now;
    }
    renderer.draw(now);
    latency.frame(now, performance.now(), flow.screen === Screen.RUNNING || summaryFor !== null);
    if (summaryFor !== null) {
      transport.send(latency.summary(summaryFor));
      summaryFor = null;
    }
    requestAnimationFrame(loop);
  };
  requestAnimationFrame(loop);

  page.render();
  transport.connect();
  // Diagnostics hook (read-only use: tests and the experimenter's console).
  window.hsc = { flow, page, input, renderer, transport, latency, check };
}

start();
