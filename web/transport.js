// WebSocket client: typed message dispatch, reconnect with exponential back-off.
//
// The server is authoritative and records everything; the client only shows state and
// sends input. A reconnect resumes the protocol: the server sends `hello` again.

export class ProtocolError extends Error {
  constructor(message) {
    super(message);
    this.name = "ProtocolError";
  }
}

/**
 * Parse one frame and call `handlers[msg.type](msg)`.
 * Throws ProtocolError for invalid JSON, a missing type, or a type with no handler: a
 * client that silently ignores messages it does not understand hides protocol drift.
 */
export function dispatch(handlers, data) {
  let msg;
  try {
    msg = JSON.parse(data);
  } catch (err) {
    throw new ProtocolError(`server sent a frame that is not JSON (${err.message}): ${String(data).slice(0, 80)}`);
  }
  if (msg === null || typeof msg !== "object" || typeof msg.type !== "string") {
    throw new ProtocolError(`server sent a message without a "type" field: ${String(data).slice(0, 80)}`);
  }
  const handler = Object.hasOwn(handlers, msg.type) ? handlers[msg.type] : undefined;
  if (typeof handler !== "function") {
    throw new ProtocolError(
      `server sent unknown message type "${msg.type}"; this page understands ${Object.keys(handlers).join(", ")}`,
    );
  }
  handler(msg);
  return msg;
}

/** Back-off before reconnect attempt `n` (0-based), ms: 0.5, 1, 2, 4, 8, 8, ... with ±20 % jitter. */
export function backoffMs(n, random = Math.random) {
  const base = Math.min(8000, 500 * 2 ** n);
  return Math.round(base * (0.8 + 0.4 * random()));
}

/** ws(s)://host/ws/participant/<token> for the page at /p/<token>. */
export function participantSocketUrl(loc) {
  const m = /^\/p\/([^/]+)\/?$/.exec(loc.pathname);
  if (!m) throw new ProtocolError(`this page must be opened at /p/<token>, found ${loc.pathname}`);
  const scheme = loc.protocol === "https:" ? "wss:" : "ws:";
  return { token: decodeURIComponent(m[1]), url: `${scheme}//${loc.host}/ws/participant/${m[1]}` };
}

// Close codes after which reconnecting cannot help (the server said why in an error).
// 4409 (already connected: another tab, or our previous socket not yet closed) retries.
// (A page of a foreign origin is refused in the HTTP handshake: it sees 1006 and retries.)
const FINAL_CLOSE_CODES = new Set([4403, 4404]);

export class Transport {
  /**
   * @param {string} url
   * @param {{handlers: object, onStatus: (status: object) => void, onProtocolError: (err: Error) => void}} opts
   */
  constructor(url, { handlers, onStatus, onProtocolError, WebSocketImpl = WebSocket }) {
    this.url = url;
    this.handlers = handlers;
    this.onStatus = onStatus;
    this.onProtocolError = onProtocolError;
    this.WebSocketImpl = WebSocketImpl;
    this.ws = null;
    this.attempt = 0;
    this.timer = null;
    this.stopped = false;
    this.received = 0;
    this.sent = 0;
  }

  get open() {
    return this.ws !== null && this.ws.readyState === 1;
  }

  connect() {
    this.stopped = false;
    clearTimeout(this.timer);
    this.onStatus({ state: "connecting", attempt: this.attempt });
    const ws = new this.WebSocketImpl(this.url);
    this.ws = ws;
    ws.onopen = () => {
      this.attempt = 0;
      this.onStatus({ state: "open" });
    };
    ws.onmessage = (ev) => {
      this.received += 1;
      try {
        dispatch(this.handlers, ev.data);
      } catch (err) {
        this.onProtocolError(err);
      }
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      if (this.stopped) {
        this.onStatus({ state: "closed", code: ev.code, reason: ev.reason });
      } else if (FINAL_CLOSE_CODES.has(ev.code)) {
        this.stopped = true;
        this.onStatus({ state: "refused", code: ev.code, reason: ev.reason });
      } else {
        const delay = backoffMs(this.attempt);
        this.attempt += 1;
        this.onStatus({ state: "reconnecting", code: ev.code, reason: ev.reason, delay, attempt: this.attempt });
        this.timer = setTimeout(() => this.connect(), delay);
      }
    };
    // onerror is always followed by onclose; the back-off lives there.
    ws.onerror = () => {};
  }

  /** Send one message; returns false (and drops it) when the socket is not open. */
  send(msg) {
    if (!this.open) return false;
    this.ws.send(JSON.stringify(msg));
    this.sent += 1;
    return true;
  }

  /** Close for good (done screen): no reconnect. */
  close() {
    this.stopped = true;
    clearTimeout(this.timer);
    if (this.ws) this.ws.close(1000, "done");
  }
}
