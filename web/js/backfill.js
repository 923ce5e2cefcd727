// The plot window's past for a page that joins a session: one binary answer of the session's
// rows range (GET /api/sessions/{id}/rows, docs/api.md), decimated by the server to at most
// `maxPoints` rows of the plotted columns, in the stream's binary frame layout.
// (It replaced the CSV export of the whole window: 6 MB of text for 20 s at 1 kHz.)

import { sessionPath } from "./api.js";
import { decodeBinary } from "./stream.js";

export const BACKFILL_POINTS = 4000; // rows at most: a few per pixel of the widest plot

/**
 * Rows of `session` with t0 <= t <= t1 (s), as a batch {n, cols: {name: Float64Array}}.
 * @param {string} session
 * @param {{t0: number, t1: number, columns: string[], names: string[], maxPoints?: number}} q
 *   `names`: every column of the log in layout order (the stream hello's `all_columns`)
 */
export async function loadPast(session, { t0, t1, columns, names, maxPoints = BACKFILL_POINTS }) {
  const query = new URLSearchParams({
    t0: String(t0),
    t1: String(t1),
    columns: columns.join(","),
    max_points: String(maxPoints),
    format: "binary",
  });
  const res = await fetch(sessionPath(session, `/rows?${query}`), { credentials: "same-origin" });
  if (!res.ok) throw new Error(`HTTP ${res.status}: ${(await res.text()).slice(0, 200)}`);
  return decodeBinary(await res.arrayBuffer(), names);
}
