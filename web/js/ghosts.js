// Ghost pendulums in the 3D view (server/view3d/ghosts.py, docs/api.md "Ghosts").
//
// Ghosts belong to the page that asked for them: each page has a random id (PAGE_ID), its 3D
// view opens at /viser/<session>/p/<PAGE_ID>/ and its ghost requests carry `page`, so the
// server draws them in this page's views only, and ends them when the page is gone (and on
// unload the page deletes them itself). They follow the live run's time (paused run, paused
// ghosts). The bar in the 3D view's header says how many ghosts the session has, from any
// page, and turns them all off.

import { api, sessionPath, token } from "./api.js";

function randomId() {
  const bytes = new Uint8Array(12);
  crypto.getRandomValues(bytes);
  return Array.from(bytes, (b) => b.toString(36).padStart(2, "0")).join("").slice(0, 20);
}

/** This page's id (a new one per page load). */
export const PAGE_ID = `p${randomId()}`;

const POLL_MS = 3000;

/** Show a compare result's runs as this page's ghosts (`null`: turn this page's compare ghosts off). */
export function compareGhosts(lab, resultId) {
  if (resultId == null) return api("DELETE", sessionPath(lab.session, `/ghosts?page=${PAGE_ID}&kind=compare`)).then(refresh);
  return api("POST", sessionPath(lab.session, "/ghosts"), { result: resultId, page: PAGE_ID }).then(refresh);
}

/** Keep stored run `runId` (the run library) as this page's reference ghost (`null`: drop it). */
export function referenceGhost(lab, runId) {
  if (runId == null) return api("DELETE", sessionPath(lab.session, `/ghosts?page=${PAGE_ID}&kind=reference`)).then(refresh);
  return api("POST", sessionPath(lab.session, "/ghosts"), { run: runId, page: PAGE_ID }).then(refresh);
}

let bar = null;
let labRef = null;

function render(status) {
  if (!bar) return;
  const sets = (status && status.ghosts) || [];
  const count = sets.reduce((n, g) => n + g.labels.length, 0);
  const others = sets.filter((g) => g.page !== PAGE_ID).length;
  bar.root.hidden = count === 0;
  bar.root.dataset.count = String(count);
  bar.text.textContent =
    `${count} ghost${count === 1 ? "" : "s"}` + (others ? ` (${others} set${others === 1 ? "" : "s"} from another page)` : "");
}

async function refresh(status) {
  if (status && status.ghosts) {
    render(status);
    return status;
  }
  if (!labRef || document.hidden || labRef.gone || labRef.stream?.ws?.readyState !== WebSocket.OPEN) return null; // (its stream says)
  try {
    const s = await api("GET", sessionPath(labRef.session, "/ghosts"));
    render(s);
    return s;
  } catch {
    return null; // the session is gone or the server is down: the page says so elsewhere
  }
}

/** Mount the ghosts bar in the 3D view's header and the page's lifetime hooks. */
export function initGhosts(lab) {
  labRef = lab;
  lab.pageId = PAGE_ID;
  // the runs drawer's "keep as reference" (web/js/runs.js) shows the run as this page's ghost too
  lab.referenceGhost = (runId) => referenceGhost(lab, runId);
  const head = document.querySelector(".viewer-card .card-head");
  if (head) {
    const text = document.createElement("span");
    text.className = "muted small";
    text.dataset.testid = "ghosts-count";
    const off = document.createElement("button");
    off.className = "small";
    off.textContent = "Ghosts off";
    off.title = "turn every ghost of this session off (any page's)";
    off.dataset.testid = "ghosts-off";
    off.addEventListener("click", () => api("DELETE", sessionPath(lab.session, "/ghosts")).then(render, () => null));
    const root = document.createElement("span");
    root.className = "ghosts-bar";
    root.dataset.testid = "ghosts-bar";
    root.hidden = true;
    root.append(text, " ", off);
    head.insertBefore(root, document.getElementById("toggle-3d"));
    bar = { root, text };
  }
  refresh();
  setInterval(refresh, POLL_MS);
  // the page is going: its ghosts go with it (the server also ends them once no 3D view of it is left)
  window.addEventListener("pagehide", () => {
    const headers = token ? { Authorization: `Bearer ${token}` } : {};
    fetch(sessionPath(lab.session, `/ghosts?page=${PAGE_ID}`), {
      method: "DELETE",
      keepalive: true,
      credentials: "same-origin",
      headers,
    }).catch(() => null);
  });
}
