// The session's WebSocket stream (docs/api.md): hello, then batches, and reset when the log
// restarts. Reconnects by itself with a growing delay. The page asks for the compact form:
// binary frames (little-endian float64 column arrays) holding only the columns it needs.
// Every batch reaches the handlers in one shape, whatever the frame format:
//   {type: "batch", seq, first_step, steps, stride, missed, n, cols: {name: Float64Array}, events, status}
// (`n` rows were sent out of the `steps` control steps from `first_step`).

import { sessionPath, wsUrl } from "./api.js";

const GONE = new Set([4403, 4404, 4410]); // close codes: access revoked, unknown session, session deleted
const MAGIC = 0x32425749; // "IWB2" read as a little-endian uint32

// HEADER: a binary batch frame's header (byte offset, type; little-endian), docs/api.md
// "Binary frames". Its one source is server/streaming/messages.py HEADER_FIELDS;
// tests/server/test_stream_messages.py checks this block equals it.
// BEGIN HEADER
const HEADER = {
  magic: { at: 0, type: "char4" },
  header_bytes: { at: 4, type: "uint16" },
  value_bytes: { at: 6, type: "uint8" },
  flags: { at: 7, type: "uint8" },
  seq: { at: 8, type: "uint32" },
  n_rows: { at: 12, type: "uint32" },
  first_step: { at: 16, type: "uint64" },
  steps: { at: 24, type: "uint64" },
  missed: { at: 32, type: "uint64" },
  stride: { at: 40, type: "uint32" },
  n_cols: { at: 44, type: "uint16" },
  n_status: { at: 46, type: "uint16" },
  meta_bytes: { at: 48, type: "uint32" },
  column_ids: { at: 52, type: "uint16[]" },
};
// END HEADER

/**
 * The Status object of a frame's status block, as a JSON batch carries it (docs/api.md,
 * "Binary frames"; server/streaming/view.py status_from_block): non-finite -> null, the
 * booleans true/false, "metrics.x" -> metrics.x, metrics {samples: 0} before the first step.
 * @param {Float64Array} block
 * @param {{fields: string[], booleans: string[]}} layout  hello's `status_block`
 * @param {{state: string, reason: string|null}} strings  the frame's trailer
 */
export function statusFromBlock(block, layout, strings) {
  if (block.length !== layout.fields.length) throw new Error("the status block is not the hello's");
  const status = { state: strings.state, reason: strings.reason };
  const metrics = {};
  const flags = new Set(layout.booleans);
  layout.fields.forEach((name, i) => {
    const x = block[i];
    let value = Number.isFinite(x) ? x : null;
    if (value !== null && flags.has(name)) value = value !== 0;
    if (name.startsWith("metrics.")) metrics[name.slice(8)] = value;
    else status[name] = value;
  });
  status.metrics = metrics.samples ? metrics : { samples: 0 };
  return status;
}

/**
 * Decode a binary batch frame (layout: docs/api.md, "Binary frames").
 * @param {ArrayBuffer} buf
 * @param {string[]} names  every column of the log, in layout order (hello's `all_columns`)
 * @param {{fields: string[], booleans: string[]}} [statusLayout]  hello's `status_block`
 *   (needed for a frame with a status block: a stream batch's)
 */
export function decodeBinary(buf, names, statusLayout) {
  const v = new DataView(buf);
  const H = HEADER;
  if (v.getUint32(H.magic.at, true) !== MAGIC) throw new Error("not a stream batch frame");
  const headerBytes = v.getUint16(H.header_bytes.at, true);
  const size = v.getUint8(H.value_bytes.at);
  const u64 = (at) => v.getUint32(at, true) + v.getUint32(at + 4, true) * 2 ** 32;
  const n = v.getUint32(H.n_rows.at, true);
  const nCols = v.getUint16(H.n_cols.at, true);
  const nStatus = v.getUint16(H.n_status.at, true);
  const metaBytes = v.getUint32(H.meta_bytes.at, true);
  const Arr = size === 8 ? Float64Array : Float32Array;
  const cols = {};
  let at = headerBytes;
  for (let i = 0; i < nCols; i++) {
    const id = v.getUint16(H.column_ids.at + 2 * i, true);
    cols[names[id] ?? `#${id}`] = new Arr(buf, at, n);
    at += n * size;
  }
  const meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, at, metaBytes)));
  let status;
  if (nStatus) {
    if (!statusLayout) throw new Error("a status block, and no hello's status_block to read it");
    status = statusFromBlock(new Float64Array(buf, headerBytes - 8 * nStatus, nStatus), statusLayout, meta);
  }
  return {
    type: "batch",
    seq: v.getUint32(H.seq.at, true),
    first_step: u64(H.first_step.at),
    steps: u64(H.steps.at),
    missed: u64(H.missed.at),
    stride: v.getUint32(H.stride.at, true),
    n,
    cols,
    events: meta.events || [],
    status,
  };
}

/** A JSON batch in the same shape as a decoded binary one (null -> NaN). */
function fromJson(msg, columns) {
  const n = msg.rows.length;
  const cols = {};
  columns.forEach((name, j) => {
    const a = new Float64Array(n);
    for (let i = 0; i < n; i++) {
      const x = msg.rows[i][j];
      a[i] = x === null ? NaN : x;
    }
    cols[name] = a;
  });
  return { ...msg, steps: msg.steps ?? n, stride: msg.stride ?? 1, n, cols };
}

export class Stream {
  /**
   * @param {string} session
   * @param {{onHello, onBatch, onReset, onState, onGone}} handlers
   * @param {{columns?: string[], maxRate?: number, format?: "binary"|"json"}} view
   */
  constructor(session, handlers, view = {}) {
    this.session = session;
    this.h = handlers;
    this.view = { format: "binary", ...view };
    this.ws = null;
    this.delay = 250;
    this.closed = false;
    this.columns = [];
    this.allColumns = [];
    this.statusLayout = null;
    this.seq = -1;
    this.missed = 0;
    this.batches = 0;
    this.rows = 0;
    this.bytes = 0;
    this.frames = { binary: 0, text: 0 };
    this.connect();
  }

  url() {
    const q = new URLSearchParams();
    if (this.view.format === "binary") q.set("format", "binary");
    if (this.view.columns) q.set("columns", this.view.columns.join(","));
    if (this.view.maxRate) q.set("max_rate", String(this.view.maxRate));
    const qs = q.toString();
    return wsUrl(sessionPath(this.session, "/stream") + (qs ? `?${qs}` : ""));
  }

  connect() {
    if (this.closed) return;
    const ws = new WebSocket(this.url());
    ws.binaryType = "arraybuffer";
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
        this.h.onGone?.(this.closedReason || ev.reason || "the session is gone", ev.code);
      }
      if (this.closed) return;
      setTimeout(() => this.connect(), this.delay);
      this.delay = Math.min(5000, this.delay * 2);
    };
  }

  receive(data) {
    if (this.closed) return; // closed by the page (e.g. replaced by a stream of other columns)
    let msg;
    try {
      if (data instanceof ArrayBuffer) {
        this.frames.binary++;
        this.bytes += data.byteLength;
        msg = decodeBinary(data, this.allColumns, this.statusLayout);
      } else {
        this.frames.text++;
        this.bytes += data.length;
        msg = JSON.parse(data);
        if (msg.type === "batch") msg = fromJson(msg, this.columns);
      }
    } catch (err) {
      console.warn("bad stream frame:", err);
      return;
    }
    if (msg.type === "hello") {
      this.columns = msg.columns;
      this.allColumns = msg.all_columns || msg.columns;
      this.statusLayout = msg.status_block || null;
      this.h.onHello?.(msg);
    } else if (msg.type === "batch") {
      this.seq = msg.seq;
      this.batches++;
      this.rows += msg.n;
      this.missed = msg.missed;
      this.h.onBatch?.(msg);
    } else if (msg.type === "reset") {
      this.h.onReset?.(msg);
    } else if (msg.type === "fork") {
      this.h.onFork?.(msg); // the run resumed from msg.step: rows from there on are replaced
    } else if (msg.type === "closed") {
      this.closedReason = msg.reason; // the server closes next: its close code says whether to retry
    } else if (msg.type === "error") {
      console.warn("stream refused:", msg.detail);
    }
  }

  close() {
    this.closed = true;
    if (this.ws) this.ws.close();
  }
}
