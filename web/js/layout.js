// The page skeleton's drawer: wide tools (the wizard, the comparison, ...) open one at a time
// in the drawer column (web/css/lab.css), from buttons in the top bar.
//
// Every `<section data-tool="NAME" data-tool-title="Title">` inside #drawer is a tool: it gets
// a button `data-testid="tool-NAME"` in #tools-nav (aria-expanded, aria-controls), added also
// for tools that scripts append later. `openTool(name)` / `closeTool()` are exported and
// exposed as `window.iwipLab.openTool` / `.closeTool` for other modules and the tests. The open
// tool is remembered for the tab (sessionStorage), so a reload shows it again. A tool opened by
// its button takes the keyboard's focus; Escape inside it closes it (the focus back on the button).

const $ = (id) => document.getElementById(id);

const STORE = "iwip-tool"; // sessionStorage: the open tool survives a reload of this tab
let current = null; // the open tool's name, or null

function tools() {
  return [...$("drawer").querySelectorAll(":scope > [data-tool]")];
}

function buttonFor(panel) {
  const name = panel.dataset.tool;
  let btn = $("tools-nav").querySelector(`[data-tool-button="${CSS.escape(name)}"]`);
  if (btn) return btn;
  if (!panel.id) panel.id = `tool-${name}`;
  btn = document.createElement("button");
  btn.type = "button";
  btn.className = "small";
  btn.dataset.toolButton = name;
  btn.setAttribute("data-testid", `tool-${name}`);
  btn.setAttribute("aria-controls", panel.id);
  btn.setAttribute("aria-expanded", "false");
  btn.textContent = panel.dataset.toolTitle || name;
  btn.addEventListener("click", () => {
    if (current === name) return closeTool();
    openTool(name);
    // on a phone the drawer is below the 3D and the status: bring it into view
    $("drawer").scrollIntoView({ block: "nearest" });
    // the keyboard goes with the eyes: into the tool (Escape closes it and comes back here)
    panel.setAttribute("tabindex", "-1");
    panel.focus({ preventScroll: true });
  });
  $("tools-nav").append(btn);
  return btn;
}

function sync() {
  const panels = tools();
  for (const panel of panels) {
    const open = panel.dataset.tool === current;
    panel.hidden = !open;
    buttonFor(panel).setAttribute("aria-expanded", String(open));
  }
  // buttons whose panel went away
  for (const btn of $("tools-nav").querySelectorAll("[data-tool-button]")) {
    if (!panels.some((p) => p.dataset.tool === btn.dataset.toolButton)) btn.remove();
  }
  try {
    if (current === null) sessionStorage.removeItem(STORE);
    else sessionStorage.setItem(STORE, current);
  } catch {
    // storage refused (privacy settings): the drawer simply starts closed next time
  }
  $("drawer").hidden = current === null;
  $("drawer").dataset.tool = current ?? "";
  document.body.classList.toggle("drawer-open", current !== null);
}

/** Open the tool `name` in the drawer (closing the one open); false when there is no such tool. */
export function openTool(name) {
  if (!tools().some((p) => p.dataset.tool === name)) return false;
  current = name;
  sync();
  return true;
}

/** Close the drawer. */
export function closeTool() {
  current = null;
  sync();
}

/** Wire the drawer of the page `lab` (window.iwipLab); `?tool=NAME` (or the tool open before a
 * reload of this tab) opens that tool at load. */
export function initLayout(lab) {
  $("drawer-close").addEventListener("click", closeTool);
  // Escape inside the open tool closes it; the focus goes back to the tool's button
  $("drawer").addEventListener("keydown", (e) => {
    if (e.key !== "Escape" || current === null || e.defaultPrevented) return;
    if (e.target.matches("input, select, textarea") && e.target.closest(".param")) return; // a field's own Escape
    const btn = $("tools-nav").querySelector(`[data-tool-button="${CSS.escape(current)}"]`);
    closeTool();
    btn?.focus();
  });
  new MutationObserver(() => {
    if (current !== null && !tools().some((p) => p.dataset.tool === current)) current = null;
    sync();
  }).observe($("drawer"), { childList: true });
  let asked = new URL(window.location.href).searchParams.get("tool");
  try {
    asked ??= sessionStorage.getItem(STORE);
  } catch {
    // no storage: nothing remembered
  }
  if (!(asked && openTool(asked))) sync();
  lab.openTool = openTool;
  lab.closeTool = closeTool;
}
