// Scenario inputs of the page (issue 10 item 6): the preset's variants (the paper's sweep
// points) and the import of a replay document (.json, the lab's "Config / replay JSON") or a
// preset file (.toml) into the session, validated by the server
// (POST /api/sessions/{id}/import); an error names the field it is about.

import { api, ApiError, sessionPath } from "./api.js";
import { el } from "./params.js";

/** "replay.events[0].changes.controller.astw.mu: unknown ..." from a 422 answer. */
export function describeError(err) {
  if (!(err instanceof ApiError) || !Array.isArray(err.detail)) return String(err.message || err);
  return err.detail
    .map((d) => {
      const loc = (d.loc || []).filter((p, i) => !(i === 0 && p === "body"));
      const path = loc.map((p, i) => (typeof p === "number" ? `[${p}]` : i ? `.${p}` : p)).join("");
      return path ? `${path}: ${d.msg}` : d.msg;
    })
    .join("; ");
}

/** Characters of an imported preset's label (server/auth/owned_presets.py: its stored name adds a 128-bit key). */
export const LABEL_MAX = 57;

/** The request body for an uploaded file's `name` and `text`; throws on a file it cannot be. */
export function importBody(name, text) {
  if (/\.toml$/i.test(name)) {
    const stem = name.replace(/\.toml$/i, "").replace(/[^A-Za-z0-9_.-]/g, "-").slice(0, LABEL_MAX) || "imported";
    return { preset: { name: stem, toml: text } };
  }
  let doc;
  try {
    doc = JSON.parse(text);
  } catch (e) {
    throw new Error(`${name}: not JSON (${e.message}); expected a replay document or a .toml preset`);
  }
  if (!doc || typeof doc !== "object" || Array.isArray(doc)) throw new Error(`${name}: expected a JSON object (a replay document)`);
  return { replay: doc };
}

/** Mount the variant picker and the import control in the Scenario card. */
export function initImports(lab, { control, toast }) {
  const anchor = document.getElementById("controller")?.closest("label");
  if (!anchor) return null;
  const variant = el("select", { id: "variant", "data-testid": "variant-select" });
  variant.setAttribute("aria-label", "variant of the preset");
  const variantField = el("label", { class: "field", title: "the paper's sweep over this scenario (the preset's variants)" }, "variant ", variant);
  const file = el("input", { type: "file", accept: ".json,.toml,application/json", "data-testid": "import-file", class: "import-file" });
  file.setAttribute("aria-label", "import a replay document (.json) or a preset file (.toml)");
  const overwrite = el("input", { type: "checkbox", "data-testid": "import-overwrite" });
  const msg = el("p", { class: "small import-msg", "data-testid": "import-message", role: "status" });
  const importField = el(
    "div",
    { class: "field import-field" },
    el("label", { class: "small" }, "import and run a replay (.json) or preset (.toml) ", file),
    el("label", { class: "small" }, overwrite, " replace my preset of the same name"),
    msg,
  );
  anchor.after(variantField);
  const desc = document.getElementById("reading-description");
  (desc || variantField).after(importField);

  function fill(info) {
    const p = lab.presets.find((x) => x.name === info?.preset);
    const labels = p?.variants || [];
    const opts = [new Option(labels.length ? "as the preset" : "none", "")];
    labels.forEach((label, i) => opts.push(new Option(`${i}: ${label}`, String(i))));
    variant.replaceChildren(...opts);
    variant.disabled = !labels.length;
    variant.value = info?.variant === null || info?.variant === undefined ? "" : String(info.variant);
  }
  variant.addEventListener("change", () => {
    const v = variant.value;
    const body = v === "" ? { preset: lab.info?.preset, controller: lab.config["controller.name"] } : { variant: Number(v) };
    control("reset", body);
  });

  file.addEventListener("change", async () => {
    const f = file.files?.[0];
    if (!f) return;
    msg.className = "small import-msg";
    msg.textContent = `importing ${f.name}…`;
    try {
      const body = importBody(f.name, await f.text());
      if (body.preset) body.preset.overwrite = overwrite.checked;
      const info = await api("POST", sessionPath(lab.session, "/import"), body);
      const what =
        info.imported.kind === "replay"
          ? `replay of ${info.imported.steps} steps with ${info.imported.events} changes`
          : `preset ${info.imported.label} (saved as your private preset ${info.imported.name}: only this browser lists it; give the name to share it)`;
      msg.textContent = `${f.name}: running the ${what}`;
      if (info.imported.kind === "preset") {
        lab.presets = await api("GET", "/api/presets");
        const sel = document.getElementById("preset");
        sel.replaceChildren(...lab.presets.map((p) => new Option(p.title ? `${p.name} — ${p.title}` : p.name, p.name)));
      }
      lab.applyInfo?.(info);
    } catch (err) {
      msg.className = "small import-msg error";
      // 409/413: this browser's imports are at their bound (the answer names the setting)
      const quota = err instanceof ApiError && (err.status === 409 || err.status === 413) ? "limit reached: " : "";
      msg.textContent = `${f.name}: ${quota}${describeError(err)}`;
      toast(`import refused: ${describeError(err)}`);
    } finally {
      file.value = "";
    }
  });

  lab.listeners.add((kind, payload) => {
    if (kind === "info") fill(payload);
  });
  if (lab.info) fill(lab.info);
  return { variant, file };
}
