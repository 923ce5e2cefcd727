// The lab's HTTP API (docs/api.md) and the session/token the page was opened with.
//
// Token: when the server requires one, the URL it prints carries it once (`/?token=...`).
// The server answers that request with the `iwip_token` cookie, which the browser then
// sends with every request of this origin: fetches, the stream's WebSocket and the 3D
// view's iframe and WebSocket. The page also keeps the token in sessionStorage and sends
// it as a Bearer header, so API calls work even where cookies are blocked, and it removes
// the token from the address bar so it is not copied into bookmarks or shared links.

const TOKEN_KEY = "iwip_token";

/** Read the token from the URL (once), remember it for this tab, strip it from the URL. */
function takeToken() {
  const url = new URL(window.location.href);
  const fromUrl = url.searchParams.get("token");
  if (fromUrl) {
    try {
      sessionStorage.setItem(TOKEN_KEY, fromUrl);
    } catch {
      /* storage unavailable: the cookie still carries the token */
    }
    url.searchParams.delete("token");
    window.history.replaceState(null, "", url.pathname + url.search + url.hash);
    return fromUrl;
  }
  try {
    return sessionStorage.getItem(TOKEN_KEY);
  } catch {
    return null;
  }
}

export const token = takeToken();

// Private sessions (docs/api.md, "Sessions and privacy"): the server's HttpOnly `iwip_owner`
// cookie says which browser this is; a session this browser created is listed and reachable
// only here. A share link `/?session=ID#share=KEY` carries the session's key in the fragment,
// which the browser never sends to the server; the page posts it to `/join` once (this browser
// becomes a member, the cookie does the rest) and removes it from the address bar.

/** A share link's key (`#share=KEY`), read once and removed from the address bar. */
function takeShareKey() {
  const params = new URLSearchParams(window.location.hash.slice(1));
  const key = params.get("share");
  if (!key) return null;
  params.delete("share");
  const rest = params.toString();
  const url = new URL(window.location.href);
  window.history.replaceState(null, "", url.pathname + url.search + (rest ? `#${rest}` : ""));
  return key;
}

export const shareKey = takeShareKey();

/** Join `session` with the share link's key, if the page was opened with one (else nothing). */
export async function joinShared(session) {
  if (!shareKey || session === "default") return null;
  return api("POST", sessionPath(session, "/join"), { key: shareKey });
}

/** The session this page shows: `?session=ID`, or the server's `default` session. */
export function sessionFromUrl() {
  const id = new URL(window.location.href).searchParams.get("session");
  return id && id.trim() ? id.trim() : "default";
}

/** An HTTP error from the API, with the server's message and the offending key if named. */
export class ApiError extends Error {
  constructor(status, detail) {
    super(ApiError.describe(status, detail));
    this.status = status;
    this.detail = detail;
  }

  static describe(status, detail) {
    if (Array.isArray(detail)) {
      return detail
        .map((d) => {
          const loc = Array.isArray(d.loc) ? d.loc[d.loc.length - 1] : "";
          return loc ? `${loc}: ${d.msg}` : String(d.msg);
        })
        .join("; ");
    }
    if (typeof detail === "string") return detail;
    return `HTTP ${status}`;
  }
}

/** JSON request to the API; resolves to the parsed answer (null for 204). */
export async function api(method, path, body) {
  const headers = { Accept: "application/json" };
  if (token) headers.Authorization = `Bearer ${token}`;
  const init = { method, headers, credentials: "same-origin" };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const res = await fetch(path, init);
  if (res.status === 204) return null;
  let data = null;
  const text = await res.text();
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = text;
    }
  }
  if (!res.ok) throw new ApiError(res.status, data && typeof data === "object" ? data.detail : data);
  return data;
}

/** Absolute ws:// or wss:// URL of an API path (the cookie, or ?token=, authenticates it). */
export function wsUrl(path) {
  const url = new URL(path, window.location.href);
  url.protocol = url.protocol === "https:" ? "wss:" : "ws:";
  if (token) url.searchParams.set("token", token);
  return url.toString();
}

/** Path of a session's resource, with its id escaped. */
export function sessionPath(id, rest = "") {
  return `/api/sessions/${encodeURIComponent(id)}${rest}`;
}
