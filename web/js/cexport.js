// Download C: the session's current controller as a verified C99 module
// (GET /api/sessions/{id}/export-c.zip?real=double|float). The server generates the module
// from the kernel's law functions, replays test vectors through it and answers a zip; this
// shows the verification result and saves the zip.

import { api, ApiError, sessionPath, token } from "./api.js";

/** The backend selector: `controller.backend` (kernel | c) applied with a reset. */
function initBackend(lab, status) {
  const select = document.getElementById("controller-backend");
  if (!select) return;
  select.value = lab.config["controller.backend"] ?? "kernel";
  select.addEventListener("change", async () => {
    const want = select.value;
    status.textContent = want === "c" ? "compiling the C module…" : "";
    try {
      await api("PATCH", sessionPath(lab.session, "/params"), { "controller.backend": want });
      await api("POST", sessionPath(lab.session, "/control"), { action: "reset" });
      status.textContent = want === "c" ? "the C module runs the controller (software in the loop)" : "";
    } catch (e) {
      status.textContent = `controller.backend: ${e.message}`;
      select.value = lab.config["controller.backend"] ?? "kernel";
    }
  });
}

/** Wire the "Download C" button, its precision selector and the backend selector. */
export function initCExport(lab) {
  const button = document.getElementById("export-c");
  const real = document.getElementById("export-c-real");
  const status = document.getElementById("export-c-status");
  if (!button || !real || !status) return;
  initBackend(lab, status);
  button.addEventListener("click", async () => {
    button.disabled = true;
    status.textContent = "generating and verifying…";
    try {
      const headers = token ? { Authorization: `Bearer ${token}` } : {};
      const path = sessionPath(lab.session, `/export-c.zip?real=${encodeURIComponent(real.value)}`);
      const res = await fetch(path, { headers, credentials: "same-origin" });
      if (!res.ok) {
        let detail = null;
        try {
          detail = (await res.json()).detail;
        } catch {
          /* not JSON */
        }
        throw new ApiError(res.status, detail);
      }
      const blob = await res.blob();
      const err = Number(res.headers.get("X-IWIP-Max-Rel-Error"));
      const verified = res.headers.get("X-IWIP-Verified") === "1";
      status.textContent =
        real.value === "double"
          ? `verified: largest difference from the kernel ${err.toExponential(1)} relative`
          : `float build: largest difference ${err.toExponential(1)} relative; closed loop ${verified ? "meets" : "does NOT meet"} the criteria`;
      const url = URL.createObjectURL(blob);
      const a = document.createElement("a");
      const name = /filename="([^"]+)"/.exec(res.headers.get("Content-Disposition") || "");
      a.href = url;
      a.download = name ? name[1] : "iwip-controller.zip";
      document.body.append(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (e) {
      status.textContent = `C export failed: ${e.message}`;
    } finally {
      button.disabled = false;
    }
  });
}
