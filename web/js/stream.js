// The session's WebSocket stream (docs/api.md): hello, then batches of every control step,
// and reset when the log restarts. Reconnects by itself with a growing delay.

import { sessionPath, wsUrl } from "./api.js";

const GONE = new Set([4404, 4410]); // close codes: unknown session, session deleted

export class Stream {
  /**
   * @param {string} session
   * @param {{onHello, onBatch, onReset, onState}} handlers
   */
  constructor(session, handlers) {
    this.session = session;
    this.h = handlers;
    this.ws = null;
    this.delay = 250;
    this.closed = false;
    this.index = {};
    this.columns = [];
    this.seq = -1;
    this.missed = 0;
    this.batches = 0;
    this.rows = 0;
    this.connect();
  }

  connect() {
    if (this.closed) return;
    const ws = new WebSocket(wsUrl(sessionPath(this.session, "/stream")));
    this.ws = ws;
    this.h.onState?.("connecting");
    ws.onopen = () => {
      this.delay = 250;
      this.h.onState?.("open");
    };
    ws.onmessage = (ev) => this.receive(ev.data);
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.h.onState?.("closed", ev);
      if (GONE.has(ev.code)) {
        this.closed = true; // the session no longer exists: no point in retrying
        this.h.onGone?.(ev.reason || "the session is gone");
      }
      if (this.closed) return;
      setTimeout(() => this.connect(), this.delay);
      this.delay = Math.min(5000, this.delay * 2);
    };
  }

  receive(text) {
    let msg;
    try {
      msg = JSON.parse(text);
    } catch {
      return;
    }
    if (msg.type === "hello") {
      this.columns = msg.columns;
      this.index = Object.fromEntries(msg.columns.map((c, i) => [c, i]));
      this.h.onHello?.(msg, this.index);
    } else if (msg.type === "batch") {
      this.seq = msg.seq;
      this.batches++;
      this.rows += msg.rows?.length || 0;
      this.missed += msg.missed || 0;
      this.h.onBatch?.(msg, this.index);
    } else if (msg.type === "reset") {
      this.h.onReset?.(msg);
    }
  }

  close() {
    this.closed = true;
    if (this.ws) this.ws.close();
  }
}
