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
